"""Control rigs: a generated Rigify human and a hand-made IK rig, the ACCAD walk retargeted
onto their controls as users do it (constraints, Bake Action with Visual Keying). Analysis
reads what their deform bones do; every result is keyed on their controls, and Blender's pose
of it matches the FK route's (the same motion as plain FK keys on the deform skeleton)."""

from __future__ import annotations

import numpy as np
import pytest
import rigs
from helpers import (
    SAMPLES,
    assert_unchanged,
    contact_intervals,
    core,
    evaluated_world,
    pose_placement,
    source_snapshot,
    submodule,
)

DEG = np.pi / 180
WALK = SAMPLES / "accad_walk.blend"


def _keyed_bones(action) -> set:
    return {
        fc.data_path.split('"')[1]
        for fc in action.layers[0].strips[0].channelbags[0].fcurves
        if fc.data_path.startswith("pose.bones")
    }


def _curves(action) -> dict:
    out = {}
    for fc in action.layers[0].strips[0].channelbags[0].fcurves:
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        out[(fc.data_path, fc.array_index)] = co
    return out


@pytest.fixture(scope="module")
def rigify_blend(addon, tmp_path_factory):
    """A Rigify human with the walk on its controls, generated once and saved."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    rig = rigs.make_rigify(bpy)
    rigs.retarget_walk(bpy, rig, WALK, rigs.RIGIFY_TARGETS, ("DEF-thigh.L", "DEF-thigh.R"))
    path = tmp_path_factory.mktemp("rigify") / "rigify_walk.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


@pytest.fixture(scope="module")
def ik_blend(addon, tmp_path_factory):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    rig = rigs.make_ik_rig(bpy, WALK)
    rigs.retarget_walk(bpy, rig, WALK, rigs.IK_RIG_TARGETS, ("LeftUpLeg", "RightUpLeg"))
    path = tmp_path_factory.mktemp("ik_rig") / "ik_walk.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def _open(bpy, path, name):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects[name]
    bpy.context.view_layer.objects.active = obj
    return obj


def _legs(obj):
    m = obj.mobility.bone_map
    return [getattr(m, "%s_%s" % (r, s)) for s in "lr" for r in ("thigh", "shin", "foot", "toe")]


def _against_fk(bpy, obj, action, twin_action, names):
    """(metres, degrees, degrees): the farthest Blender's pose of the control result lies from
    the FK route's (the deform twin's) over the bones `names` and the result's frames: in
    position, in the bones' directions and in their whole rotations (twist included)."""
    first, last = (round(f) for f in action.frame_range)
    frames = np.arange(first, last + 1)
    obj.animation_data.action = action
    got = evaluated_world(bpy, obj, frames, names)
    twin = bpy.data.objects[obj.name + " deform"]
    twin.animation_data.action = twin_action
    fk = evaluated_world(bpy, twin, frames, names)
    distance = np.linalg.norm(got[..., :3, 3] - fk[..., :3, 3], axis=-1).max()
    r = [m[..., :3, :3] / np.linalg.norm(m[..., :3, :3], axis=-2)[..., None, :] for m in (got, fk)]
    direction = np.einsum("...i,...i->...", r[0][..., :, 1], r[1][..., :, 1])
    whole = (np.trace(np.swapaxes(r[0], -1, -2) @ r[1], axis1=-2, axis2=-1) - 1) / 2
    return distance, *(np.degrees(np.arccos(np.clip(c, -1, 1)).max()) for c in (direction, whole))


def _excess_drift(bpy, obj, action, twin_action):
    """Metres: how much farther a planted ball (the toe's head, during the result's contacts)
    slides from where it landed on Blender's pose of the control result than on the FK
    route's, at worst."""
    first = round(action.frame_range[0])
    twin = bpy.data.objects[obj.name + " deform"]
    worst = 0.0
    for side, found in contact_intervals(action, first).items():
        toe = getattr(obj.mobility.bone_map, "toe_" + side)
        for a, b in found:
            frames = np.arange(a, b + 1) + first
            drift = []
            for armature, played in ((obj, action), (twin, twin_action)):
                armature.animation_data.action = played
                ball = evaluated_world(bpy, armature, frames, [toe])[:, 0, :2, 3]
                drift.append(np.linalg.norm(ball - ball[0], axis=-1).max())
            worst = max(worst, drift[0] - drift[1])
    return worst


def _run_both(bpy, obj, operator, **kwargs):
    """The operator's result on the controls, then on the deform skeleton (the FK route)."""
    assert operator(**kwargs) == {"FINISHED"}
    on_controls = obj.animation_data.action
    obj.mobility.write_deform = True
    assert operator(**kwargs) == {"FINISHED"}
    obj.mobility.write_deform = False
    twin = bpy.data.objects[obj.name + " deform"]
    return on_controls, twin.animation_data.action


TWEAKS = {"%s_tweak.%s" % (b, s) for b in ("thigh", "shin", "foot") for s in "LR"}


def _assert_rigify_legs(bpy, obj, result, fk, source_controls):
    """Every deform leg bone (thigh, shin, foot, toe) where the FK route puts it within 1 mm
    and turned as it within 1 degree (twist included), on the rig as generated (IK Stretch
    0.1 on its chains); keyed on the source's controls plus, where Rigify's own twist of a
    bone differs from the plan's, that bone's tweak control (rotation only)."""
    distance, _, angle = _against_fk(bpy, obj, result, fk, _legs(obj))
    assert distance < 1e-3 and angle < 1.0, "%.2f mm, %.2f deg" % (1000 * distance, angle)
    keyed = _keyed_bones(result)
    assert source_controls <= keyed <= source_controls | TWEAKS
    for name in keyed - source_controls:
        paths = {p for p, _ in _curves(result) if p.startswith('pose.bones["%s"]' % name)}
        assert all(p.split(".")[-1].startswith("rotation_") for p in paths), paths


def test_a_rigify_walk_is_read_on_its_deform_bones(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    m, a = obj.mobility.bone_map, obj.mobility.analysis
    assert (m.hips, m.thigh_l, m.shin_l, m.foot_l, m.toe_l) == (
        "DEF-spine", "DEF-thigh.L", "DEF-shin.L", "DEF-foot.L", "DEF-toe.L",
    )  # fmt: skip
    assert a.kind == "CYCLE"
    path, contacts = a.path_length, {s: getattr(a, "contacts_" + s) for s in "lr"}
    walk = _open(bpy, WALK, "ACCAD_Walk")  # the capture itself, as plain FK
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    own = walk.mobility.analysis
    assert path == pytest.approx(own.path_length, rel=0.02)
    for side in ("l", "r"):  # the same steps, within two frames
        ours = [int(x.split("-")[0]) for x in contacts[side].split(", ")]
        theirs = [int(x.split("-")[0]) for x in getattr(own, "contacts_" + side).split(", ")]
        assert len(ours) == len(theirs)
        assert np.abs(np.array(ours) - theirs).max() <= 2


def test_rigify_deform_is_keyed_on_the_controls(addon, bpy, rigify_blend, tmp_path):
    obj = _open(bpy, rigify_blend, "rig")
    assert obj.pose.bones["MCH-shin_ik.L"].ik_stretch == pytest.approx(0.1)  # as generated
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    note = submodule(addon, "blender.analysis").analyze_armature(obj).note
    assert "IK Stretch" not in note  # nothing for the user to change
    source = obj.animation_data.action
    before = source_snapshot(source)
    controls = _keyed_bones(source)
    assert controls == set(rigs.RIGIFY_TARGETS)
    params = {"stretch": 0.3, "turn": 25 * DEG}
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.deform_clip, **params)
    assert result.name == "walk [deformed]" and obj.animation_data.action == result
    _assert_rigify_legs(bpy, obj, result, fk, controls)  # no mechanism bone keyed
    assert {"thigh_tweak.L", "thigh_tweak.R"} <= _keyed_bones(result)  # Rigify's hip twist
    assert obj.pose.bones["thigh_parent.L"]["IK_FK"] == 0.0  # the legs stay in IK
    moved = _curves(result)['pose.bones["foot_ik.L"].location', 0]
    assert np.abs(moved[1::2] - _curves(source)['pose.bones["foot_ik.L"].location', 0][1::2][
        : len(moved) // 2]).max() > 0.05  # fmt: skip
    excess = _excess_drift(bpy, obj, result, fk)
    assert excess < 1e-3, "planted balls drift %.2f mm more than the FK route's" % (1000 * excess)
    assert_unchanged(before, source)
    # Saved and reopened: the source and both results are there, keys as they were.
    keys_before = _curves(result)
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    obj = _open(bpy, path, "rig")
    assert_unchanged(before, bpy.data.actions["walk"])
    reopened = _curves(bpy.data.actions["walk [deformed]"])
    assert reopened.keys() == keys_before.keys()
    for key, co in keys_before.items():
        np.testing.assert_array_equal(reopened[key], co)


def test_editing_an_ik_foot_key_moves_the_foot(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.deform_clip(turn=15 * DEG) == {"FINISHED"}
    result = obj.animation_data.action
    frame = round(result.frame_range[0]) + 5
    foot = obj.mobility.bone_map.foot_l
    before = evaluated_world(bpy, obj, [frame], [foot])[0, 0, :3, 3]
    control = obj.pose.bones["foot_ik.L"]  # its location keys move it in this frame:
    space = obj.matrix_world @ control.matrix @ control.matrix_basis.inverted()
    axis = np.array(space.to_3x3().col[2].normalized())
    fc = (
        result.layers[0]
        .strips[0]
        .channelbags[0]
        .fcurves.find('pose.bones["foot_ik.L"].location', index=2)
    )
    key = next(k for k in fc.keyframe_points if round(k.co[0]) == frame)
    key.co[1] += 0.1  # 10 cm along Z, as the animator drags the key in the Graph Editor
    fc.update()
    after = evaluated_world(bpy, obj, [frame], [foot])[0, 0, :3, 3]
    np.testing.assert_allclose(after - before, 0.1 * axis, atol=2e-3)


def test_rigify_steps_plan_and_map_on_the_controls(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    controls = _keyed_bones(source)
    result, fk = _run_both(
        bpy, obj, bpy.ops.mobility.generate_steps, count=3, stretch=0.1, turn=10 * DEG
    )
    _assert_rigify_legs(bpy, obj, result, fk, controls)
    # Plan to Target: a goal 3 m ahead, 1 m to the left, facing 30 degrees left.
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start = controller.trajectory.matrices()[0]
    goal = bpy.data.objects.new("Goal", None)
    bpy.context.scene.collection.objects.link(goal)
    at = start @ np.array([-1.0, 3.0, 0.0, 1.0])
    goal.location = (at[0], at[1], 0.0)
    goal.rotation_euler = (0.0, 0.0, controller.trajectory.theta[0] + 30 * DEG)
    bpy.context.view_layer.update()
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.plan_to_target, target="Goal")
    assert result.name == "walk [plan]"
    _assert_rigify_legs(bpy, obj, result, fk, controls)
    # A planar map of the control rig, with dark-blue cells; the undeformed cycle is valid.
    assert bpy.ops.mobility.coverage_map(kind="PLANAR") == {"FINISHED"}
    classes = np.array([a.value for a in bpy.data.objects["walk Map Planar"].data.attributes[
        "class"].data])  # fmt: skip
    quality = submodule(addon, "core.quality")
    assert (classes == quality.VALID).sum() > 50
    model = submodule(addon, "core.sampling").QualityModel(controller)
    undeformed = model.evaluate(*np.zeros((3, 1))).classes
    assert undeformed[0] == quality.VALID
    assert_unchanged(before, source)


def test_rigify_poles_carry_the_knees(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    first = obj.animation_data.action
    obj.animation_data.action = None
    for pb in obj.pose.bones:
        pb.matrix_basis.identity()
    for side in "LR":  # Pole Vector on: the knees follow the poles
        obj.pose.bones["thigh_parent." + side]["pole_vector"] = True
    rigs.retarget_walk(bpy, obj, WALK, rigs.RIGIFY_POLE_TARGETS, ("DEF-thigh.L", "DEF-thigh.R"))
    bpy.data.actions.remove(first)
    source = obj.animation_data.action
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    controls = _keyed_bones(source)
    assert {"thigh_ik_target.L", "thigh_ik_target.R"} <= controls
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.deform_clip, stretch=0.2, turn=-25 * DEG)
    path = 'pose.bones["thigh_ik_target.L"].location'
    keyed = _curves(result)[path, 0].reshape(-1, 2)
    was = source.layers[0].strips[0].channelbags[0].fcurves.find(path, index=0)
    assert np.abs(keyed[:, 1] - [was.evaluate(f) for f in keyed[:, 0]]).max() > 0.05  # anew
    _assert_rigify_legs(bpy, obj, result, fk, controls | {"thigh_ik.L", "thigh_ik.R"})


def _retarget_anew(bpy, obj, targets, **kwargs):
    """The walk retargeted onto `obj`'s controls again, from its rest pose; the first take
    removed."""
    first = obj.animation_data.action
    obj.animation_data.action = None
    for pb in obj.pose.bones:
        pb.matrix_basis.identity()
    rigs.retarget_walk(bpy, obj, WALK, targets, ("DEF-thigh.L", "DEF-thigh.R"), **kwargs)
    bpy.data.actions.remove(first)
    return obj.animation_data.action


def test_a_rigify_leg_in_fk_is_written_in_fk(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    obj.pose.bones["thigh_parent.L"]["IK_FK"] = 1.0  # the left leg in FK, the right in IK
    source = _retarget_anew(bpy, obj, rigs.RIGIFY_FK_LEFT_TARGETS)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    before = source_snapshot(source)
    controls = _keyed_bones(source)
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.deform_clip, stretch=0.2, turn=20 * DEG)
    _assert_rigify_legs(bpy, obj, result, fk, controls)
    keyed = _keyed_bones(result)
    assert {"thigh_fk.L", "shin_fk.L", "foot_fk.L"} <= keyed  # written in FK
    assert not {"foot_ik.L", "thigh_ik.L"} & keyed
    assert obj.pose.bones["thigh_parent.L"]["IK_FK"] == 1.0
    path = 'pose.bones["thigh_fk.L"].rotation_quaternion'
    keys_of = {k: co.reshape(-1, 2) for k, co in _curves(result).items() if k[0] == path}
    was = source.layers[0].strips[0].channelbags[0].fcurves
    changed = max(
        np.abs(co[:, 1] - [was.find(path, index=k).evaluate(f) for f in co[:, 0]]).max()
        for (_, k), co in keys_of.items()
    )
    assert changed > 0.02  # the FK thigh carries the new motion, not the clip's keys
    assert_unchanged(before, source)


def test_a_library_of_rigify_cycles_plans_on_the_controls(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert bpy.ops.mobility.library_add() == {"FINISHED"}  # right contact to right contact
    source = obj.animation_data.action
    source.frame_start, source.frame_end = 170, 207  # left contact to left contact
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert bpy.ops.mobility.library_add() == {"FINISHED"}
    before = source_snapshot(source)
    lib = bpy.context.scene.mobility_library
    assert [e.armature.name for e in lib.entries] == ["rig", "rig"]
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start = controller.first_ground
    goal = (1.0, 4.0, -40 * DEG)  # 4 m ahead, 1 m right, facing 40 degrees right
    target = bpy.data.objects.new("Goal", None)
    bpy.context.scene.collection.objects.link(target)
    at = start @ np.array([goal[0], goal[1], 0.0, 1.0])
    target.location = (at[0], at[1], 0.0)
    target.rotation_euler = (0.0, 0.0, controller.analysis.trajectory.theta[0] + goal[2])
    bpy.context.view_layer.update()
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.plan_to_target, target="Goal")
    assert result.name.endswith("[plan]")
    used = {s["controller"] for s in result["mobility_plan"]}
    assert used <= {e.name for e in lib.entries}
    _assert_rigify_legs(bpy, obj, result, fk, _keyed_bones(source))
    end = pose_placement(bpy, addon, obj, round(result.frame_range[1]), start)
    assert np.hypot(*(end[:2] - np.array(goal[:2]))) < 0.01
    assert abs(np.angle(np.exp(1j * (end[2] - goal[2])))) < 1 * DEG
    excess = _excess_drift(bpy, obj, result, fk)
    assert excess < 1e-3, "planted balls drift %.2f mm more than the FK route's" % (1000 * excess)
    assert_unchanged(before, source)


def test_an_in_place_walk_on_rigify_controls_travels(addon, bpy, rigify_blend):
    obj = _open(bpy, rigify_blend, "rig")
    source = _retarget_anew(bpy, obj, rigs.RIGIFY_TARGETS, in_place=True)
    torso = 'pose.bones["torso"].location'
    assert max(np.ptp(_curves(source)[torso, k][1::2]) for k in (0, 1)) < 0.3  # in place
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.analysis.in_place_speed > 0.5  # the travel inferred from the feet
    result, fk = _run_both(bpy, obj, bpy.ops.mobility.generate_steps, count=2, turn=10 * DEG)
    _assert_rigify_legs(bpy, obj, result, fk, _keyed_bones(source))
    first, last = (round(f) for f in result.frame_range)
    hips = evaluated_world(bpy, obj, [first, last], [obj.mobility.bone_map.hips])[:, 0, :2, 3]
    assert np.linalg.norm(hips[1] - hips[0]) > 2.0  # two cycles of about 1.4 m each
    excess = _excess_drift(bpy, obj, result, fk)
    assert excess < 1e-3, "planted balls drift %.2f mm more than the FK route's" % (1000 * excess)


def test_a_hand_made_ik_rig_works_the_same_way(addon, bpy, ik_blend):
    obj = _open(bpy, ik_blend, "ik_rig")
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.bone_map.foot_l == "LeftFoot"
    source = obj.animation_data.action
    before = source_snapshot(source)
    controls = _keyed_bones(source)
    assert controls == set(rigs.IK_RIG_TARGETS)
    for operator, kwargs in (
        (bpy.ops.mobility.deform_clip, {"stretch": 0.2, "turn": -20 * DEG}),
        (bpy.ops.mobility.generate_steps, {"count": 2, "turn": 15 * DEG}),
    ):
        result, fk = _run_both(bpy, obj, operator, **kwargs)
        assert _keyed_bones(result) == controls
        distance, _, angle = _against_fk(bpy, obj, result, fk, _legs(obj))
        assert distance < 1e-3 and angle < 1.0, "%.2f mm, %.2f deg" % (1000 * distance, angle)
    assert_unchanged(before, source)
    # Undo takes the new result back to the one before.
    bpy.ops.ed.undo_push(message="before deform")
    bpy.ops.mobility.deform_clip("EXEC_DEFAULT", True, turn=0.3)
    assert bpy.data.actions["walk [deformed]"]["mobility_parameters"]["turn"] == pytest.approx(0.3)
    bpy.ops.ed.undo()
    assert bpy.data.objects["ik_rig"].animation_data.action.name == "walk [steps]"
    deformed = bpy.data.actions["walk [deformed]"]["mobility_parameters"]["turn"]
    assert deformed == pytest.approx(-20 * DEG)
    assert_unchanged(before, bpy.data.actions["walk"])


def test_control_roles_are_rigify_names_or_the_users():
    bonemap = core("bonemap")
    rig = {"root", "torso", "foot_ik.L", "foot_ik.R", "thigh_parent.L", "thigh_parent.R"}
    found = bonemap.resolve_controls(rig)
    assert found["foot_ik_l"] == "foot_ik.L" and found["ik_switch_r"] == 'thigh_parent.R["IK_FK"]'
    assert "pole_l" not in found  # this rig has no thigh_ik_target.L
    mine = {"foot_ik_l": "ctrl_foot.L", "ik_switch_l": 'leg.L["ik"]', "torso": "body"}
    found = bonemap.resolve_controls({"ctrl_foot.L", "leg.L", "body"}, mine)
    assert found == mine
    assert bonemap.switch_path('leg.L["ik"]') == ("leg.L", "ik")
    assert bonemap.switch_path("leg.L") is None
    preset = {"hips": "Hips", "thigh_l": "LeftUpLeg", **mine}
    assert bonemap.bone_map_from_json(bonemap.bone_map_to_json(preset)) == preset
