"""Open Door (paper, Figure 8) on Blender's evaluated pose: the sample scene and variants made
here (the doorway moved and turned, a door hinged on the other jamb, a box on the way). The
body's capsules (the add-on's layout on Blender's bones) are tested against Blender's own
evaluated meshes frame by frame, the hand against the handle's evaluated position."""

import numpy as np
import pytest
from helpers import (
    assert_unchanged,
    chain_measures,
    evaluated_world,
    source_snapshot,
    submodule,
    use_action,
)

DEG = np.pi / 180
TOLERANCE = 0.01  # m a capsule may enter a mesh (the 1 cm)
TURN = 30.0  # degrees the doorway is turned in the "moved" variant
HAND_GAP = 0.006  # m: the palm off the handle, or off the leaf's face less its 1 cm, held


def open_door_scene(sample, bpy):
    obj = sample("door.blend")
    bpy.ops.mobility.analyze_clip()
    return obj


def move_doorway(bpy, matrix):
    """The wall, the door (its handle follows) and the goal moved rigidly by `matrix`."""
    from mathutils import Matrix

    m = Matrix(matrix.tolist())
    for name in ("Wall", "Door", "Goal"):
        o = bpy.data.objects[name]
        o.matrix_world = m @ o.matrix_world
    bpy.context.view_layer.update()


def doorway_centre(bpy):
    wall = np.array(bpy.data.objects["Wall"].matrix_world)
    return wall[:3, 3]


BOX_QUADS = ((0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5))


def add_box(bpy, name, size, matrix):
    """A closed box mesh object (outward faces), its base centred on its origin."""
    from mathutils import Matrix

    x, y, z = size[0] / 2, size[1] / 2, size[2]
    corners = [(a, b, c) for c in (0.0, z) for b in (-y, y) for a in (-x, x)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(corners, [], BOX_QUADS)
    box = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(box)
    box.matrix_world = Matrix(np.asarray(matrix).tolist())
    return box


def variant(addon, bpy, obj, name):
    from mathutils import Matrix, Vector

    wall = np.array(bpy.data.objects["Wall"].matrix_world)
    centre = wall[:3, 3]
    if name == "moved":  # 1 m further away and turned 30 degrees about the doorway
        turn = (
            Matrix.Translation(Vector(centre) + Vector(wall[:3, 1]))
            @ Matrix.Rotation(TURN * DEG, 4, "Z")
            @ Matrix.Translation(-Vector(centre))
        )
        move_doorway(bpy, np.array(turn))
    elif name == "other_way":  # hinged on the right jamb, the handle on its approach face
        door = bpy.data.objects["Door"]
        width = door.dimensions.x
        hinge = Matrix(wall.tolist()) @ Matrix.Translation((0.5, 0.06, 0.0))
        door.matrix_world = hinge @ Matrix.Rotation(np.pi, 4, "Z")
        handle = bpy.data.objects["Handle"]
        handle.location = (width - 0.07, 0.06, handle.location.z)
    elif name == "obstacle":  # the goal 2 m further and a post on the straight way to it
        goal = bpy.data.objects["Goal"]
        goal.matrix_world = Matrix.Translation(2.0 * Vector(wall[:3, 1])) @ goal.matrix_world
        at = np.eye(4)
        at[:2, 3] = 0.5 * (centre + np.array(goal.matrix_world.translation))[:2]
        add_box(bpy, "Box", (0.3, 0.3, 0.9), at)
    bpy.context.view_layer.update()


def mesh_trees(bpy, names):
    """BVH trees of the meshes as they are now, in world space (the test meshes have no
    modifiers, so their data is what Blender evaluates)."""
    from mathutils.bvhtree import BVHTree

    trees = {}
    for name in names:
        obj = bpy.data.objects[name]
        m = np.array(obj.matrix_world)
        verts = [tuple(m[:3, :3] @ np.array(v.co) + m[:3, 3]) for v in obj.data.vertices]
        trees[name] = BVHTree.FromPolygons(verts, [list(p.vertices) for p in obj.data.polygons])
    return trees


def depth(tree, centres, radii):
    """How deep spheres enter a closed mesh: radius minus the signed distance to the surface
    (negative inside: the nearest point lies along the face's inward normal)."""
    from mathutils import Vector

    worst = np.zeros(len(centres))
    for k, (p, r) in enumerate(zip(centres, radii)):
        location, normal, _, distance = tree.find_nearest(Vector(p))
        inside = (Vector(p) - location).dot(normal) < -0.5 * distance
        worst[k] = r - (-distance if inside else distance)
    return np.maximum(worst, 0.0)


def plan_and_measure(addon, bpy, obj, obstacles, seed=None):
    """The operator's plan (the planner's, of `seed`, if given) measured on Blender's pose."""
    source = obj.animation_data.action
    before = source_snapshot(source)
    if seed is None:
        result = bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal")
        assert result == {"FINISHED"}
    else:
        objects = [bpy.data.objects[n] for n in ("Door", "Handle", "Goal")]
        submodule(addon, "blender.door").plan_door(obj, *objects, seed=seed)
    action = obj.animation_data.action
    assert action.name == source.name + " [door]"
    door = bpy.data.objects["Door"]
    assert door.animation_data.action.name == "Door [door]"
    assert_unchanged(before, source)
    info = action["mobility_door"]
    first, last = (round(f) for f in action.frame_range)
    frames = np.arange(first, last + 1)
    names = [b.name for b in obj.data.bones]
    world = evaluated_world(bpy, obj, frames, names)
    built = submodule(addon, "blender.analysis").build_controller(obj)
    controller = built.controller
    capsules = submodule(addon, "core.body").body_capsules(
        controller.clip.skeleton, controller.analysis.bone_map, controller.analysis.size_factor
    )
    centres, radii, owner = capsules.spheres(world)
    side = info["hand"]
    holding = np.isin(owner, [capsules.index(n + "_" + side) for n in ("forearm", "hand")])
    reaching = set(range(info["reaching"][0], info["reaching"][1] + 1))
    handle = bpy.data.objects["Handle"]
    hand = names.index(controller.analysis.bone_map["hand_" + side])
    worst = dict.fromkeys(obstacles + ["Door"], 0.0)
    hand_gap = 0.0
    # let go on the handle or on the leaf's face, not on the palm's way from one to the other
    assert not info["on_handle"] < info["held"][1] < info["on_handle"] + 5, "let go in the air"
    swings = []
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        trees = mesh_trees(bpy, obstacles + ["Door"])
        swings.append(door.rotation_euler.z)
        for name, tree in trees.items():
            keep = ~holding if name == "Door" and f in reaching else np.ones(len(radii), bool)
            worst[name] = max(worst[name], depth(tree, centres[k][keep], radii[keep]).max())
        axis = world[k, hand, :3, 1] / np.linalg.norm(world[k, hand, :3, 1])
        palm = world[k, hand, :3, 3] + info["grip_m"] * axis
        if info["held"][0] <= f <= info["on_handle"]:
            hand_gap = max(
                hand_gap, np.linalg.norm(palm - np.array(handle.matrix_world.translation))
            )
        elif info["on_handle"] + 5 <= f <= info["held"][1]:  # on the leaf's face (moved onto
            # it over 0.15 s): the palm's centre a centimetre off it
            from mathutils import Vector

            _, _, _, off = trees["Door"].find_nearest(Vector(palm))
            hand_gap = max(hand_gap, abs(off - 0.01 * controller.analysis.size_factor))
    goal = np.array(bpy.data.objects["Goal"].matrix_world.translation)[:2]
    hips = world[-1, names.index(controller.analysis.bone_map["hips"]), :2, 3]
    slide, *_ = chain_measures(bpy, addon, obj, action, frames)
    swings = np.array(swings)
    # released, the door only slows (never faster by 10 deg/s from one frame to the next) and,
    # once at rest, stays at rest
    speed = np.abs(np.diff(swings[info["held"][1] - frames[0] :])) * controller.clip.fps
    assert np.diff(speed).max(initial=0.0) <= 10 * DEG, "the released door speeds up"
    assert not np.any((speed[:-1] < 1e-6) & (speed[1:] > 1e-6)), "the door starts again"
    # the report's elbow is the pose's (the pushing arm's, frame to frame)
    a, b, c = (world[:, names.index(controller.analysis.bone_map[r + "_" + side]), :3, 3]
               for r in ("upper_arm", "forearm", "hand"))  # fmt: skip
    u, v = b - a, c - b
    cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    rates = np.abs(np.diff(np.arccos(np.clip(cos, -1, 1)))) * controller.clip.fps
    reach = np.isin(frames[1:], list(reaching)) | np.isin(frames[:-1], list(reaching))
    elbow = rates[reach].max()  # while the arm reaches for the door, pushes it and lets go
    assert abs(np.degrees(elbow) - info["elbow_deg_s"]) < 0.05 * info["elbow_deg_s"] + 5
    # no faster than 1.5 times the capture's fastest elbow (either arm, the source clip's frames)
    use_action(obj, source)
    src = evaluated_world(bpy, obj, controller.clip.frames, names)
    use_action(obj, action)
    captured = 0.0
    for s in ("l", "r"):
        a, b, c = (src[:, names.index(controller.analysis.bone_map[r + "_" + s]), :3, 3]
                   for r in ("upper_arm", "forearm", "hand"))  # fmt: skip
        u, v = b - a, c - b
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        fastest = np.abs(np.diff(np.arccos(np.clip(cos, -1, 1)))).max() * controller.clip.fps
        captured = max(captured, fastest)
    assert elbow <= 1.5 * captured + 1e-6, "the elbow turns %.0f deg/s (the capture: %.0f)" % (
        np.degrees(elbow),
        np.degrees(captured),
    )
    return worst, hand_gap, np.hypot(*(hips - goal)), slide, swings


@pytest.mark.parametrize("name", ["sample", "moved", "other_way"])
def test_the_face_the_palm_pushes_is_the_leaf_s_own(addon, sample, bpy, name):
    """The face the planner has the palm push (`Doorway.face`, from the start frame back in
    the world) lies on the door mesh's face toward the walker, on Blender's mesh: the sample's
    hinge sits on the leaf's back face, which slants the line from it to the free edge's middle
    by 1.2 degrees from the faces (taken for the face, it put the palm 1.7 cm off the leaf)."""
    from mathutils import Vector

    obj = open_door_scene(sample, bpy)
    variant(addon, bpy, obj, name)
    start = submodule(addon, "blender.analysis").build_controller(obj).controller.first_ground
    to_start = np.linalg.inv(start)
    door, handle = bpy.data.objects["Door"], bpy.data.objects["Handle"]
    goal = (to_start @ np.array([*bpy.data.objects["Goal"].matrix_world.translation, 1.0]))[:2]
    d = submodule(addon, "blender.door")._door_in_start_frame(door, handle, goal, to_start)
    tree = mesh_trees(bpy, ["Door"])["Door"]
    walker = start[:3, :2] @ -d.through
    for t in np.linspace(0.1, 0.9, 9):
        on = d.face[0] + t * (d.face[1] - d.face[0])
        point = start @ np.array([*on, d.handle[2], 1.0])
        _, normal, _, off = tree.find_nearest(Vector(point[:3]))
        assert off < 1e-5, "the face is %.1f mm off the leaf" % (1000 * off)
        assert np.dot(normal, walker) > 0.999, "not the face toward the walker"


def hips_speeds(bpy, addon, obj):
    """On Blender's pose: the hips' horizontal speed (m/s) averaged over each cycle of the
    door's walk, the cycle the hand takes the handle in, and the capture's own (the source
    clip's cycle frames)."""
    action = obj.animation_data.action
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    hips = controller.analysis.bone_map["hips"]
    first, last = (round(f) for f in action.frame_range)
    walked = evaluated_world(bpy, obj, np.arange(first, last + 1), [hips])[:, 0, :2, 3]
    use_action(obj, action["mobility_source_action"])
    captured = evaluated_world(bpy, obj, controller.clip.frames, [hips])[:, 0, :2, 3]
    use_action(obj, action)
    fps, n = controller.clip.fps, controller.frame_count - 1  # frames a cycle
    speed = np.hypot(*np.diff(walked, axis=0).T) * fps
    cycles = np.array([speed[k : k + n].mean() for k in range(0, len(speed), n)])
    own = np.hypot(*np.diff(captured, axis=0).T).mean() * fps
    return cycles, (action["mobility_door"]["held"][0] - first) // n, own


@pytest.mark.parametrize("name", ["sample", "moved"])
def test_the_walk_slows_for_the_door_and_resumes_beyond_it(addon, sample, bpy, name):
    """The cycle the hand takes the handle in and the one before it walk the hips at least 15%
    slower than the capture's own walk (the shortest dark-blue strides), and the walk picks up
    again past the door (on main: 1.06 m/s the cycle before the grab, the capture's 1.08)."""
    obj = open_door_scene(sample, bpy)
    variant(addon, bpy, obj, name)
    assert bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal") == {"FINISHED"}
    cycles, grab, own = hips_speeds(bpy, addon, obj)
    approach = cycles[max(grab - 1, 0) : grab + 1]
    print("\nthe hips per cycle %s m/s (the grab in cycle %d; the capture's %.2f m/s)"
          % (np.round(cycles, 2).tolist(), grab, own))  # fmt: skip
    assert grab >= 1 and approach.max() <= 0.85 * own, (
        "the walk nears the door at %.2f m/s (the capture: %.2f)" % (approach.max(), own)
    )
    assert cycles[-1] >= approach.max() + 0.05, "the walk does not pick up past the door"
    # the report's strides: the approach's shorter than the coverage grid's shortest dark-blue
    # forward sample on this walk (1.16 m), the last one longer
    strides = np.array(obj.animation_data.action["mobility_door"]["strides_m"])
    assert len(strides) == len(cycles) and strides[max(grab - 1, 0) : grab + 1].max() < 1.16
    assert strides[-1] > strides[max(grab - 1, 0) : grab + 1].max() + 0.05


@pytest.mark.parametrize(
    "name, seed",
    # (moved, seed 8: the palm pushes the leaf's face, once 1.7 cm off it, the face taken
    # parallel to the line from the hinge on the leaf's back face to its free edge's middle)
    [("sample", None), ("moved", None), ("moved", 8), ("other_way", None), ("obstacle", None)],
)
def test_the_walker_opens_the_door_and_walks_through(addon, sample, bpy, name, seed):
    obj = open_door_scene(sample, bpy)
    variant(addon, bpy, obj, name)
    obstacles = ["Wall"] + (["Box"] if name == "obstacle" else [])
    worst, hand_gap, goal_miss, slide, swings = plan_and_measure(addon, bpy, obj, obstacles, seed)
    for mesh, d in worst.items():
        assert d <= TOLERANCE + 1e-4, "a capsule enters '%s' by %.1f cm" % (mesh, 100 * d)
    assert hand_gap < HAND_GAP, "the palm is %.1f cm off the door while holding it" % (
        100 * hand_gap
    )
    assert goal_miss < 0.05, "the walk ends %.1f cm from the goal" % (100 * goal_miss)
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)
    opened = np.abs(swings - swings[0]).max()
    assert opened > 60 * DEG, "the door opens only %.0f deg" % np.degrees(opened)
    action = obj.animation_data.action
    if seed is not None:  # (the palm measured above on the leaf's face too)
        on_handle, release = (
            action["mobility_door"]["on_handle"],
            action["mobility_door"]["held"][1],
        )
        assert on_handle + 5 < release, "the palm never pushes the leaf"
    if name in ("sample", "moved"):  # the hand pushes the door (once a token touch: 0.1 s)
        grab, release = (f - round(action.frame_range[0]) for f in action["mobility_door"]["held"])
        fps = submodule(addon, "blender.analysis").build_controller(obj).controller.clip.fps
        held, pushed = (release - grab) / fps, abs(swings[release] - swings[grab])
        print("\nthe hand on the door %.2f s, the door swinging %.1f deg under it"
              % (held, np.degrees(pushed)))  # fmt: skip
        assert held >= 0.4 and pushed >= 20 * DEG, "a token touch: %.2f s, %.1f deg" % (
            held,
            np.degrees(pushed),
        )


def swap_walker(addon, bpy, name):
    """The sample scene with the armature of sample `name` (its meshes with it) in place of
    the ACCAD walker, set down where the ACCAD walker stands on its clip's first frame (where
    the walk starts), facing as it does."""
    from helpers import SAMPLES
    from mathutils import Matrix

    analysis = submodule(addon, "blender.analysis")

    def cycle_start(obj):  # the world ground frame where the walk starts
        return analysis.build_controller(obj).controller.first_ground

    accad = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    start = cycle_start(accad)
    with bpy.data.libraries.load(str(SAMPLES / name), link=False) as (source, loaded):
        loaded.objects = list(source.objects)
    for o in loaded.objects:
        bpy.context.scene.collection.objects.link(o)
    for o in [accad, *accad.children_recursive]:
        bpy.data.objects.remove(o)
    obj = next(o for o in loaded.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    bpy.ops.mobility.analyze_clip()
    move = start @ np.linalg.inv(cycle_start(obj))
    obj.matrix_world = Matrix(move.tolist()) @ obj.matrix_world
    bpy.context.view_layer.update()
    bpy.ops.mobility.analyze_clip()
    return obj


@pytest.mark.parametrize("name", ["cmu_walk.blend", "retarget_walk.blend"])
def test_other_characters_open_the_door_too(addon, sample, bpy, name):
    """Walkers of other proportions and gaits (the CMU capture; the ACCAD walk retargeted to
    a rig of other bone lengths and names) through the same door, on Blender's pose."""
    open_door_scene(sample, bpy)
    obj = swap_walker(addon, bpy, name)
    worst, hand_gap, goal_miss, slide, swings = plan_and_measure(addon, bpy, obj, ["Wall"])
    for mesh, d in worst.items():
        assert d <= TOLERANCE + 1e-4, "a capsule enters '%s' by %.1f cm" % (mesh, 100 * d)
    assert hand_gap < HAND_GAP and goal_miss < 0.05 and slide < 0.01
    assert np.abs(swings - swings[0]).max() > 60 * DEG


def test_the_scene_scaled_100_times_plans_the_same_walk_scaled(addon, sample, bpy):
    """A centimetre scene (everything 100 times larger, as an FBX import may give): the same
    tries, cycles (stretch in scene units) and hold, and the baked walk is the sample's scaled."""
    from mathutils import Matrix

    plans = []
    for scale in (1.0, 100.0):
        obj = open_door_scene(sample, bpy)
        for o in bpy.data.objects:
            if o.parent is None:
                o.matrix_world = Matrix.Scale(scale, 4) @ o.matrix_world
        bpy.context.view_layer.update()
        bpy.ops.mobility.analyze_clip()
        objects = [bpy.data.objects[n] for n in ("Door", "Handle", "Goal")]
        result = submodule(addon, "blender.door").plan_door(obj, *objects)
        names = [b.name for b in obj.data.bones]
        first, last = (round(f) for f in result.action.frame_range)
        hips = names.index("Hips")
        world = evaluated_world(bpy, obj, np.arange(first, last + 1), names)[:, hips, :3, 3]
        plans.append((result, world / scale))
    (one, hips_one), (big, hips_big) = plans
    assert big.tries == one.tries and big.plan.hold.held == one.plan.hold.held
    got, want = np.array(big.plan.schedule), np.array(one.plan.schedule)
    np.testing.assert_allclose(got[:, 0] / 100, want[:, 0], atol=1e-6)
    np.testing.assert_allclose(got[:, 1:], want[:, 1:], atol=1e-5)  # radians
    np.testing.assert_allclose(hips_big, hips_one, atol=1e-4)
    np.testing.assert_allclose(big.plan.hold.swing, one.plan.hold.swing, atol=1e-4)


@pytest.mark.parametrize(
    "scale, reason",
    [(100.0, r"'Door' is 0.98 m wide, narrower than 'ACCAD_Walk' \(6\d\.\d\d m across\)"),
     (0.01, r"the handle is 1.20 m above the floor, out of the reach of 'ACCAD_Walk'")],
)  # fmt: skip
def test_a_character_at_another_scale_than_the_scene_is_refused(addon, sample, bpy, scale, reason):
    """The character alone scaled (a centimetre rig in a metre scene, or the other way): the
    planner says what does not fit instead of trying 1500 paths."""
    from mathutils import Matrix

    obj = open_door_scene(sample, bpy)
    obj.matrix_world = Matrix.Scale(scale, 4) @ obj.matrix_world
    bpy.context.view_layer.update()
    bpy.ops.mobility.analyze_clip()
    actions = {a.name for a in bpy.data.actions}
    with pytest.raises(RuntimeError, match=reason):
        bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal")
    assert {a.name for a in bpy.data.actions} == actions


def test_a_goal_on_the_walker_s_side_of_the_door_is_refused(addon, sample, bpy):
    from mathutils import Matrix

    obj = open_door_scene(sample, bpy)
    goal = bpy.data.objects["Goal"]
    wall = np.array(bpy.data.objects["Wall"].matrix_world)
    back = Matrix.Translation((-5.0 * wall[:3, 1]).tolist())
    goal.matrix_world = back @ goal.matrix_world  # 5 m back through the wall: before it
    bpy.context.view_layer.update()
    actions = {a.name for a in bpy.data.actions}
    with pytest.raises(RuntimeError, match="'Goal' is on the same side of 'Door' as 'ACCAD_Walk'"):
        bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal")
    assert {a.name for a in bpy.data.actions} == actions
    assert obj.animation_data.action.name == "ACCAD_Walk"


def test_a_doorway_narrower_than_the_body_is_refused_and_nothing_baked(addon, sample, bpy):
    obj = open_door_scene(sample, bpy)
    # two posts narrow the opening to 30 cm around its middle
    wall = np.array(bpy.data.objects["Wall"].matrix_world)
    for x in (-0.33, 0.33):
        post = wall.copy()
        post[:3, 3] += x * wall[:3, 0]
        add_box(bpy, "Post", (0.36, 0.12, 2.1), post)
    bpy.context.view_layer.update()
    actions = {a.name for a in bpy.data.actions}
    source = obj.animation_data.action
    before = source_snapshot(source)
    with pytest.raises(RuntimeError, match=r"no feasible walk through 'Door'.*nothing was baked"):
        bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal")
    assert {a.name for a in bpy.data.actions} == actions
    assert obj.animation_data.action == source
    assert bpy.data.objects["Door"].animation_data is None
    assert_unchanged(before, source)


def test_the_cli_plans_the_door_and_saves_both_actions(addon, bpy, tmp_path):
    import json
    import subprocess
    import sys

    from helpers import ROOT, SAMPLES

    out, report = tmp_path / "door_out.blend", tmp_path / "door.json"
    command = [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "door"]
    common = ["--blend", str(SAMPLES / "door.blend"), "--handle", "Handle", "--goal", "Goal"]
    proc = subprocess.run(
        command + common + ["--door", "Door", "--save", str(out), "--json", str(report)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(report.read_text())
    assert data["action"] == "ACCAD_Walk [door]" and data["door_action"] == "Door [door]"
    assert data["hand"] in ("left", "right") and data["tries"] >= 1
    assert sum(data["rejections"].values()) == data["tries"] - 1
    assert 1 <= data["walked"] <= data["tries"]
    assert data["deepest_penetration_m"] <= TOLERANCE
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "door.blend"))
    before = source_snapshot(bpy.data.actions["ACCAD_Walk"])
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert_unchanged(before, bpy.data.actions["ACCAD_Walk"])  # the source, saved with the result
    door = bpy.data.objects["Door"]
    assert door.animation_data.action.name == "Door [door]"
    first, last = (round(f) for f in door.animation_data.action.frame_range)
    swing = []
    for f in (first, last):
        bpy.context.scene.frame_set(f)
        swing.append(door.rotation_euler.z)
    assert abs(swing[1] - swing[0]) > 60 * DEG
    missing = subprocess.run(
        command + common + ["--door", "Nope"], capture_output=True, text=True, timeout=300
    )
    assert missing.returncode != 0
    assert missing.stderr.strip().splitlines() == ["mobility: error: no door object named 'Nope'"]


def test_the_mesh_check_measures_every_sphere_as_the_tree_does(addon, sample, bpy):
    """The add-on's mesh check (which leaves far frames and spheres clear of every face
    unqueried) against a query of every sphere: spheres all over the turned doorway (in it,
    through the wall and the door, deep inside them) and a hexagonal post, the door
    closed and swung, at the same depths."""
    from mathutils import Matrix

    obj = open_door_scene(sample, bpy)
    variant(addon, bpy, obj, "moved")
    centre = doorway_centre(bpy)
    # a hexagonal post: hexagons and slanted sides (obtuse edges: the tree's inside test holds)
    ring = [(0.3 * np.cos(a), 0.3 * np.sin(a)) for a in np.arange(6) * np.pi / 3]
    corners = [(x, y, z) for z in (0.0, 1.0) for x, y in ring]
    sides = [(k, (k + 1) % 6, 6 + (k + 1) % 6, 6 + k) for k in range(6)]
    post = bpy.data.meshes.new("Post")
    post.from_pydata(corners, [], [tuple(range(5, -1, -1)), tuple(range(6, 12))] + sides)
    post_obj = bpy.data.objects.new("Post", post)
    bpy.context.scene.collection.objects.link(post_obj)
    post_obj.matrix_world = Matrix.Translation((*(centre[:2] + [1.5, -1.0]), 0.0))
    bpy.context.view_layer.update()
    door = bpy.data.objects["Door"]
    obstacles = submodule(addon, "blender.obstacles").SceneObstacles(bpy.context, obj, door)
    assert obstacles.names == ["Wall", "Post", "Door"]
    rng = np.random.default_rng(3)
    centres = centre + rng.uniform([-2.0, -2.0, -0.2], [2.5, 2.0, 2.7], (6, 2000, 3))
    radii = rng.uniform(0.02, 0.15, 2000)
    swing = np.array([0.0, 0.0, 0.0, 50.0, 50.0, -30.0]) * DEG
    got = obstacles.depths(centres, radii, swing)
    closed = door.rotation_euler.z
    for k, name in enumerate(obstacles.names):
        for f, angle in enumerate(swing):
            door.rotation_euler.z = closed + angle
            bpy.context.view_layer.update()
            want = depth(mesh_trees(bpy, [name])[name], centres[f], radii)
            np.testing.assert_allclose(got[k, f], want, atol=1e-6, err_msg=name)
    door.rotation_euler.z = closed
    assert (got[:, :, :] > radii).sum() > 100  # centres inside the meshes, beyond a radius
    assert all((got[k] > 0).sum() > 50 for k in range(3))
