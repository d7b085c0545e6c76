"""Clips as animators have them: slots, switching between source and result, the clip picker,
object carriers that leave no trace between runs."""

import numpy as np
import pytest
import rigs
from helpers import evaluated_world, source_snapshot

DEG = np.pi / 180
PARAMS = {"stretch": 0.2, "turn": 20 * DEG, "orientation": 10 * DEG}


def keys_of(action):
    return source_snapshot(action)[0]


def hips_path(bpy, obj, frames):
    return evaluated_world(bpy, obj, frames, ["Hips"])[:, 0, :3, 3]


def test_switching_between_source_and_result_keeps_the_rig_animated(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    ad = obj.animation_data
    source, source_slot = ad.action, ad.action_slot.identifier
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    result = ad.action
    assert result.slots[0].identifier == source_slot
    first = keys_of(result)
    frames = [int(f) for f in result.frame_range]
    for action in (source, result, source):
        ad.action = action  # as the Action Editor's drop-down does
        assert ad.action_slot is not None and ad.action_slot.identifier == source_slot
        path = hips_path(bpy, obj, frames)
        assert np.linalg.norm(path[1] - path[0]) > 0.5  # the rig still moves
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    again = keys_of(ad.action)
    assert again.keys() == first.keys()
    for key, co in first.items():
        np.testing.assert_allclose(again[key], co, atol=1e-6)


def test_an_action_without_a_slot_is_read_through_its_only_slot(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    (only,) = obj.animation_data.action.slots
    obj.animation_data.action_slot = None
    assert obj.animation_data.action_slot is None
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    a = obj.mobility.analysis
    assert a.valid and a.clip_name == "ACCAD_Walk" and a.kind == "CYCLE"
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    assert obj.animation_data.action.slots[0].identifier == only.identifier


def test_the_picked_clip_is_analysed_not_the_assigned_one(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    other = source.copy()
    other.name = "Walk Copy"
    obj.animation_data.action = None
    obj.mobility.action = other
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.analysis.clip_name == "Walk Copy"
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    result = obj.animation_data.action
    assert (
        result.name == "Walk Copy [deformed]"
        and result["mobility_source_action"].name == "Walk Copy"
    )


def test_analyse_with_a_result_assigned_analyses_its_source(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    before = obj.mobility.analysis.cycle_start, obj.mobility.analysis.cycle_end
    bpy.ops.mobility.generate_steps(count=3, turn=30 * DEG)
    assert obj.animation_data.action.name.endswith("[steps]")
    bpy.ops.mobility.analyze_clip()
    a = obj.mobility.analysis
    assert a.clip_name == "ACCAD_Walk" and (a.cycle_start, a.cycle_end) == before


def test_object_carrier_leaves_nothing_behind_between_runs(addon, sample, bpy):
    """The object-carried source keys location only; a result keys rotation and scale too.
    After playing the result, the next run reads the source as it was."""
    obj = sample("accad_walk.blend")
    rigs.move_travel_to(bpy, obj, "OBJECT")
    source = obj.animation_data.action
    bpy.ops.mobility.analyze_clip()
    assert obj.mobility.analysis.carrier == "OBJECT"
    end = obj.mobility.analysis.forward
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    first = keys_of(obj.animation_data.action)
    assert ("rotation_euler", 2) in first and not any(
        path == "rotation_euler" for path, _ in keys_of(source)
    )
    bpy.context.scene.frame_set(int(obj.animation_data.action.frame_range[1]))  # result played
    assert abs(obj.rotation_euler[2]) > 10 * DEG  # the result's turn is left on the object
    for assign_source in (False, True):
        if assign_source:
            obj.animation_data.action = source
        bpy.ops.mobility.analyze_clip()
        assert obj.mobility.analysis.forward == pytest.approx(end, abs=1e-6)
        assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
        again = keys_of(obj.animation_data.action)
        assert again.keys() == first.keys()
        for key, co in first.items():
            np.testing.assert_allclose(again[key], co, atol=1e-5, err_msg=str(key))


def _hang_feet(bpy, obj, helper: bool):
    """The feet re-hung, as a glTF robot's: from the hips, or (`helper`) from a socket
    bone under each shin; their keys rewritten so that they move exactly as before."""
    action = obj.animation_data.action
    frames = np.arange(round(action.frame_range[0]), round(action.frame_range[1]) + 1)
    feet = ["LeftFoot", "RightFoot"]
    world = evaluated_world(bpy, obj, frames, feet)
    bpy.ops.object.mode_set(mode="EDIT")
    edit = obj.data.edit_bones
    for side, foot in zip(("Left", "Right"), feet, strict=True):
        parent = edit["Hips"]
        if helper:
            parent = edit.new(side + "LegSocket")
            parent.head, parent.tail = edit[foot].head, edit[foot].head + edit[foot].z_axis * 0.05
            parent.parent, parent.use_deform = edit[side + "Leg"], False
        edit[foot].use_connect = False
        edit[foot].parent = parent
    bpy.ops.object.mode_set(mode="OBJECT")
    from mathutils import Matrix

    inverse = np.linalg.inv(np.array(obj.matrix_world))
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        for b, foot in enumerate(feet):
            pb = obj.pose.bones[foot]
            pb.matrix = Matrix((inverse @ world[k, b]).tolist())
            bpy.context.view_layer.update()
            pb.keyframe_insert("location", frame=f, group=foot)
            pb.keyframe_insert(_rotation_path(pb), frame=f, group=foot)
    return frames


def _rotation_path(pb):
    return {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
        pb.rotation_mode, "rotation_euler"
    )


@pytest.mark.parametrize("helper", [False, True], ids=["from_the_hips", "from_a_socket"])
def test_feet_hanging_from_another_bone_work_as_they_are(addon, sample, bpy, helper):
    obj = sample("accad_walk.blend")
    feet = ["LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"]
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    result = obj.animation_data.action
    span = np.arange(round(result.frame_range[0]), round(result.frame_range[1]) + 1)
    expected = evaluated_world(bpy, obj, span, feet)  # the rig with its feet on its shins
    obj = sample("accad_walk.blend")
    _hang_feet(bpy, obj, helper)
    assert obj.data.bones["LeftFoot"].parent.name != "LeftLeg"
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.bone_map.foot_l == "LeftFoot"
    assert obj.mobility.bone_map.toe_l == "LeftToeBase"
    assert bpy.ops.mobility.deform_clip(**PARAMS) == {"FINISHED"}
    got = evaluated_world(bpy, obj, span, feet)
    np.testing.assert_allclose(got[..., :3, 3], expected[..., :3, 3], atol=1e-3)
    np.testing.assert_allclose(got[..., :3, :3], expected[..., :3, :3], atol=2e-3)
    # Steps write every bone: the foot through its real parent.
    assert bpy.ops.mobility.generate_steps(count=2, turn=10 * DEG) == {"FINISHED"}
    steps = obj.animation_data.action
    span = np.arange(round(steps.frame_range[0]), round(steps.frame_range[1]) + 1)
    world = evaluated_world(bpy, obj, span, ["LeftLeg", "LeftFoot"])
    shin_tail = world[:, 0, :3, 3] + world[:, 0, :3, 1] * obj.data.bones["LeftLeg"].length
    np.testing.assert_allclose(world[:, 1, :3, 3], shin_tail, atol=2e-3)  # still attached


def test_a_broken_leg_chain_is_refused_with_advice_that_works(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    obj.mobility.bone_map.toe_l = "RightToeBase"
    with pytest.raises(RuntimeError, match=r"RightToeBase is not below LeftFoot.*Bone Map"):
        bpy.ops.mobility.analyze_clip()
    assert not obj.mobility.analysis.valid
    obj.mobility.bone_map.toe_l = "LeftToeBase"  # as the message says
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
