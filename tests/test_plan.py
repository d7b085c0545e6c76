"""Plan to Target on Blender's evaluated pose: the fewest dark-blue steps land on the target,
with the feet planted across every join."""

import numpy as np
import pytest
from helpers import chain_measures, pose_placement, submodule

DEG = np.pi / 180


def pose_ground(bpy, addon, obj, frame):
    """(4, 4) the ground frame of Blender's pose at `frame` (world)."""
    x, y, facing = pose_placement(bpy, addon, obj, frame, np.eye(4))
    trajectory = submodule(addon, "core.trajectory")
    return trajectory.ground_matrices(np.array([x, y]), np.array(facing))


@pytest.mark.parametrize("goal", [(-2.0, 4.0, np.pi), (0.5, 3.5, -40 * DEG)])
def test_plan_to_a_target_lands_on_it_in_dark_blue_steps(addon, sample, bpy, goal):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    # the plan starts where the character stands on the clip's first frame (Blender's pose)
    start = pose_ground(bpy, addon, obj, 1)
    target = bpy.data.objects.new("Goal", None)
    bpy.context.scene.collection.objects.link(target)
    x, y, facing = goal  # from there: x right, y forward
    world = start @ np.array([x, y, 0.0, 1.0])
    target.location = (world[0], world[1], 0.0)
    target.rotation_euler = (0.0, 0.0, np.arctan2(start[1, 0], start[0, 0]) + facing)
    bpy.context.view_layer.update()
    assert bpy.ops.mobility.plan_to_target(target="Goal") == {"FINISHED"}
    action = obj.animation_data.action
    assert action.name == "ACCAD_Walk [plan]"
    steps = action["mobility_plan"]
    assert 1 <= len(steps) <= 8
    # Every step is fully valid by the quality model (what the maps paint dark blue).
    model = submodule(addon, "core.sampling").QualityModel(controller)
    closure = (
        submodule(addon, "core.stream")
        .CyclePlan.of(controller, submodule(addon, "core.stream").ChainSettings())
        .closure
    )
    params = np.array([[s["stretch"], s["turn"] + closure, s["orientation"]] for s in steps])
    classes = model.evaluate(*params.T).classes
    assert (classes == submodule(addon, "core.quality").VALID).all()
    # Lands on the target (Blender's pose of the last frame).
    first, last = (round(f) for f in action.frame_range)
    assert first == 1 and bpy.context.scene.frame_end >= last
    assert np.abs(pose_placement(bpy, addon, obj, 1, start)).max() < 1e-3
    end = pose_placement(bpy, addon, obj, last, start)
    assert np.hypot(*(end[:2] - np.array(goal[:2]))) < 0.01
    assert abs(np.angle(np.exp(1j * (end[2] - goal[2])))) < 1 * DEG
    # Feet planted across every join.
    slide, *_ = chain_measures(bpy, addon, obj, action, np.arange(first, last + 1))
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)


def test_an_unreachable_plan_is_refused(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    plan = submodule(addon, "blender.plan")
    clip = submodule(addon, "core.clip")
    with pytest.raises(clip.MobilityError, match="no plan of at most"):
        plan.plan_to_placement(obj, (0.0, 500.0, 0.0))
    assert obj.animation_data.action.name == "ACCAD_Walk"


def test_a_plan_checked_after_another_goes_on_from_its_chain(addon, sample, bpy):
    """The join check chains a plan as the bake does; a plan whose first steps are those of a
    plan checked before goes on from that plan's chain (its first cycles' frames the same
    objects), and its frames are the ones a fresh chain of it gives, exactly."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    planner = submodule(addon, "core.planner")
    name = controller.analysis.clip.name
    first = [(0.1, 0.2, 0.0), (0.0, -0.1, 0.05), (-0.05, 0.0, 0.0)]
    a = [planner.PlannedStep(name, p, (0.0, 0.0, 0.0)) for p in [*first, (0.0, 0.3, 0.0)]]
    b = [planner.PlannedStep(name, p, (0.0, 0.0, 0.0)) for p in [*first, (0.1, -0.3, 0.1)]]
    plan = submodule(addon, "blender.plan")
    check = plan.JoinCheck(controller, [], [name])
    assert check(a) is None
    before = check.accepted[1]
    assert check(b) is None
    resumed = check.accepted[1]
    fresh = plan.JoinCheck(controller, [], [name])
    assert fresh(b) is None
    whole = fresh.accepted[1]
    n = controller.frame_count - 1
    assert len(resumed) == len(whole) == 4 * n + 1
    # the first two cycles come from plan a's chain (the third ends where b's fourth begins)
    assert all(x is y for x, y in zip(resumed[: 2 * n + 1], before))
    for x, y in zip(resumed, whole):
        assert np.array_equal(x.world, y.world) and np.array_equal(x.shortfall, y.shortfall)
        assert np.array_equal(x.object_matrix, y.object_matrix)


@pytest.mark.parametrize("settings", [{}, {"lean": 0.7, "lock_plants": True}])
def test_frames_made_in_one_go_are_the_frames_given_one_by_one(addon, sample, bpy, settings):
    """``StreamingController.steps`` (a cycle's frames whose legs are solved, made at once) gives
    the frames ``step`` gives one at a time, bit for bit, banked into the turn or not."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    stream = submodule(addon, "core.stream")
    chain = stream.ChainSettings(**settings)
    made, given = (stream.StreamingController(controller, chain) for _ in range(2))
    n = controller.frame_count - 1
    for s in (made, given):
        s.reset()
        s.set_parameters(0.1, 0.3, 0.1, at_once=True)
    frames = [made.step()] + made.steps(3 * n)  # on into the next cycles (no ease: at once)
    made.set_parameters(-0.1, -0.2, 0.0)  # eased in: frame by frame
    frames += made.steps(n)
    ones = [given.step() for _ in range(3 * n + 1)]
    given.set_parameters(-0.1, -0.2, 0.0)
    ones += [given.step() for _ in range(n)]
    for x, y in zip(frames, ones, strict=True):
        assert np.array_equal(x.world, y.world) and np.array_equal(x.ground, y.ground)
        assert np.array_equal(x.shortfall, y.shortfall) and (x.cycle, x.frame) == (y.cycle, y.frame)
