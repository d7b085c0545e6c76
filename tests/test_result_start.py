"""Where results start (issue 27): a walk starts on the source clip's first frame where the
character stands on Blender's own pose of that frame, and the scene's range shows all of it;
Deform keeps the cycle where the clip has it and says so. Plan to Target and the S-curve walked
from the feet are checked in test_plan.py and test_follow.py."""

import numpy as np
from helpers import pose_placement, submodule

DEG = np.pi / 180


def stands(bpy, addon, obj, frame):
    """(x, y, facing) in the world of Blender's pose at `frame`: the hips on the floor, facing
    from the thigh heads."""
    return pose_placement(bpy, addon, obj, frame, np.eye(4))


def assert_same_placement(a, b, where):
    gap = np.hypot(*(a[:2] - b[:2]))
    turn = abs(np.angle(np.exp(1j * (a[2] - b[2]))))
    print("\n%s: %.1f mm, %.2f deg from the source's frame 1" % (where, 1000 * gap, turn / DEG))
    assert gap < 0.005 and turn < 0.5 * DEG, where


def source_stands(bpy, addon, obj):
    """The source's frame 1 on Blender's pose (the oracle), the result left assigned."""
    result = obj.animation_data.action
    obj.animation_data.action = result["mobility_source_action"]
    here = stands(bpy, addon, obj, 1)
    obj.animation_data.action = result
    return here


def test_steps_start_on_frame_1_where_the_character_stands(addon, bpy, walk):
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 230)
    assert bpy.ops.mobility.generate_steps(count=8) == {"FINISHED"}
    action = walk.animation_data.action
    first, last = (round(f) for f in action.frame_range)
    n = submodule(addon, "blender.analysis").build_controller(walk).controller.frame_count
    assert (first, last) == (1, 1 + 8 * (n - 1))
    assert_same_placement(stands(bpy, addon, walk, 1), source_stands(bpy, addon, walk), "steps")
    assert (scene.frame_start, scene.frame_end) == (1, last)  # the whole walk shows


def test_the_scene_range_is_never_shrunk(addon, bpy, walk):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, 900  # 0: the least Blender allows
    assert bpy.ops.mobility.generate_steps(count=2) == {"FINISHED"}
    assert (scene.frame_start, scene.frame_end) == (0, 900)


def test_a_key_script_steer_starts_on_frame_1_where_the_character_stands(addon, bpy, walk):
    steer = submodule(addon, "blender.steer")
    result = steer.steer_headless(walk, [(10, "LEFT"), (40, "UP")], 120)
    assert walk.animation_data.action == result.action
    assert tuple(round(f) for f in result.action.frame_range) == (1, 120)
    assert_same_placement(stands(bpy, addon, walk, 1), source_stands(bpy, addon, walk), "steer")
    assert bpy.context.scene.frame_end == 230  # 120 frames fit in the scene's 1-230


def test_a_curve_anywhere_is_walked_from_its_first_point_facing_along_it(addon, bpy, walk):
    """A straight curve away from the character, heading 120 degrees from it: the walk starts
    on frame 1 on its first point, facing along it, and walks on it."""
    start, heading = np.array([2.0, -3.0]), 120 * DEG  # world
    direction = np.array([-np.sin(heading), np.cos(heading)])
    data = bpy.data.curves.new("Away", "CURVE")
    spline = data.splines.new("POLY")
    spline.points.add(1)
    for p, xy in zip(spline.points, (start, start + 5.0 * direction)):
        p.co = (*xy, 0.0, 1.0)
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Away", data))
    assert bpy.ops.mobility.follow_curve(curve="Away") == {"FINISHED"}
    action = walk.animation_data.action
    first, last = (round(f) for f in action.frame_range)
    assert first == 1
    here = stands(bpy, addon, walk, 1)
    print("\ncurve start: %.1f mm, %.2f deg" % (
        1000 * np.hypot(*(here[:2] - start)), np.degrees(here[2] - heading)))  # fmt: skip
    assert np.hypot(*(here[:2] - start)) < 0.01
    # it travels along the curve: facing along it but for the capture's own crab (5 degrees)
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    steps = submodule(addon, "core.stepsets").step_set(controller)
    travel = submodule(addon, "core.follow").Gait.of(steps).travel
    assert abs(np.angle(np.exp(1j * (here[2] - heading + travel)))) < 0.5 * DEG
    end = stands(bpy, addon, walk, last)
    along = (end[:2] - start) @ direction
    assert along > 4.0 and abs(np.cross(direction, end[:2] - start)) < 0.1


def test_deform_keeps_the_cycle_where_the_clip_has_it_and_says_so(addon, bpy, walk):
    deform = submodule(addon, "blender.deform")
    done = deform.deform_object(walk, deform.DeformSettings(stretch=0.2))
    assert done.frames == (189, 226)
    assert "on frames 189-226, where the clip has its cycle" in done.describe()
    assert tuple(round(f) for f in done.action.frame_range) == (189, 226)
