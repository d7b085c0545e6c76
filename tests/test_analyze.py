"""mobility.analyze_clip on the samples and on synthetic rigs of every naming family."""

import numpy as np
import pytest
import rigs
from helpers import SAMPLE_BLENDS, evaluated_placement, evaluated_world, submodule


def fcurve_snapshot(addon, obj):
    compat = submodule(addon, "blender.compat")
    action, slot = compat.assigned_action(obj)
    snap = {}
    for fc in compat.fcurves(action, slot):
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        snap[(fc.data_path, fc.array_index)] = co
    return action.name, snap, [(m.name, m.frame) for m in action.pose_markers]


def assert_same_action(before, after, markers=True):
    assert before[0] == after[0]
    if markers:
        assert before[2] == after[2]
    assert before[1].keys() == after[1].keys()
    for key, co in before[1].items():
        np.testing.assert_array_equal(co, after[1][key])


LEGS = ("thigh", "shin", "foot", "toe")


def assert_matches_blender(bpy, obj, names):
    """The analysis's take summary against Blender's own evaluated pose of the rig as it is:
    end placement of the last frame in the first's ground frame, and the hips' floor path."""
    a = obj.mobility.analysis
    placement = evaluated_placement(bpy, obj, a.frame_start, a.frame_end, names)
    np.testing.assert_allclose((a.right, a.forward, a.yaw_change), placement, atol=1e-4)
    frames = np.arange(a.frame_start, a.frame_end + 1)
    hips = evaluated_world(bpy, obj, frames, [names["hips"]])[:, 0, :2, 3]
    path = np.linalg.norm(np.diff(hips, axis=0), axis=-1).sum()
    assert a.path_length == pytest.approx(path, abs=1e-4)


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_analyze_maps_legs_of_every_sample(addon, sample, bpy, blend):
    obj = sample(blend)
    before = fcurve_snapshot(addon, obj)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    bm = obj.mobility.bone_map
    if blend == "retarget_walk.blend":
        expected = {"hips": "hips", "thigh_l": "thigh.L", "shin_r": "shin.R", "toe_l": "toe.L"}
    else:
        expected = {
            "hips": "Hips",
            "thigh_l": "LeftUpLeg",
            "shin_r": "RightLeg",
            "foot_l": "LeftFoot",
            "toe_r": "RightToeBase",
            "head": "Head",
        }
    assert {r: getattr(bm, r) for r in expected} == expected
    a = obj.mobility.analysis
    assert a.valid and a.carrier == "HIPS" and a.clip_name == obj.animation_data.action.name
    assert a.path_length > 3.0  # every take travels several metres
    # analysis adds contact markers and the cycle range, and touches no key
    assert_same_action(before, fcurve_snapshot(addon, obj), markers=False)


def test_forward_walk_numbers(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    a = obj.mobility.analysis
    # SOURCES.md: 8.07 m forward, yaw 0, 230 frames at 30 fps; the start facing here is the
    # pelvis's own at frame 1, which swings a few degrees, hence the lateral tolerance.
    assert (a.frame_start, a.frame_end, a.fps) == (1, 230, 30)
    assert a.forward == pytest.approx(8.07, abs=0.05)
    assert abs(a.right) < 0.8 and abs(np.degrees(a.yaw_change)) < 3
    assert a.path_length == pytest.approx(8.1, abs=0.1)


def test_retargeted_rig_analysis_matches_its_source(addon, sample, bpy):
    results = []
    for blend in ("accad_walk.blend", "retarget_walk.blend"):
        obj = sample(blend)
        bpy.ops.mobility.analyze_clip()
        a = obj.mobility.analysis
        results.append((a.path_length, a.forward, a.right, a.yaw_change))
    np.testing.assert_allclose(results[0], results[1], atol=1e-4)


@pytest.mark.parametrize("family", sorted(rigs.FAMILIES))
def test_naming_families_are_mapped(addon, sample, bpy, family):
    obj = sample("accad_walk.blend")
    names = rigs.family_names(rigs.FAMILIES[family])
    rigs.rename_bones(obj, names)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    bm = obj.mobility.bone_map
    assert {role: getattr(bm, role) for role in names} == names
    assert_matches_blender(bpy, obj, names)


def test_unrelated_names_fail_clearly_and_change_nothing(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    rigs.rename_bones(obj, rigs.family_names(rigs.UNRELATED))
    before = fcurve_snapshot(addon, obj)
    with pytest.raises(RuntimeError, match="Cannot map the legs of 'ACCAD_Walk'") as err:
        bpy.ops.mobility.analyze_clip()
    assert "missing roles: hips, thigh_l, shin_l, foot_l, thigh_r" in str(err.value)
    assert "Bone Map" in str(err.value)
    assert not obj.mobility.analysis.valid
    assert obj.mobility.bone_map.as_dict() == {}
    assert_same_action(before, fcurve_snapshot(addon, obj))
    assert not obj.animation_data.action.use_frame_range


def test_user_map_rescues_unrelated_names(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    names = rigs.family_names(rigs.UNRELATED)
    rigs.rename_bones(obj, names)
    obj.mobility.bone_map.assign(names)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.analysis.valid


def test_swapped_sides_are_refused(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    names = rigs.family_names(rigs.FAMILIES["dot_lr"])
    swapped = {
        r: n.replace(".L", ".X").replace(".R", ".L").replace(".X", ".R") for r, n in names.items()
    }
    rigs.rename_bones(obj, swapped)
    with pytest.raises(RuntimeError, match="left and right look swapped"):
        bpy.ops.mobility.analyze_clip()


ROLE_BONES = ("Hips", "LeftUpLeg", "RightUpLeg")


@pytest.mark.parametrize("carrier", ["HIPS", "ROOT_BONE", "OBJECT"])
def test_carrier_is_detected(addon, sample, bpy, carrier):
    obj = sample("accad_walk.blend")
    if carrier != "HIPS":
        rigs.move_travel_to(bpy, obj, carrier)
    bpy.ops.mobility.analyze_clip()
    a = obj.mobility.analysis
    assert a.carrier == carrier
    assert a.carrier_bone == {"HIPS": "Hips", "ROOT_BONE": "root", "OBJECT": ""}[carrier]
    # the world motion, as Blender evaluates it, whatever carries it
    assert_matches_blender(bpy, obj, dict(zip(("hips", "thigh_l", "thigh_r"), ROLE_BONES)))


def test_bad_input_messages(addon, sample, bpy):
    mesh = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    bpy.context.scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    with pytest.raises(RuntimeError, match="Select an armature"):
        bpy.ops.mobility.analyze_clip()
    obj = sample("accad_walk.blend")
    obj.animation_data.action = None
    with pytest.raises(RuntimeError, match="no action assigned"):
        bpy.ops.mobility.analyze_clip()


def test_feet_off_the_floor_fail_clearly(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    obj.location.z = 1.5  # the whole walk a metre and a half in the air
    with pytest.raises(RuntimeError, match=r"no foot contact.*above the floor"):
        bpy.ops.mobility.analyze_clip()
    assert not obj.mobility.analysis.valid
    assert not obj.animation_data.action.pose_markers


def test_non_finite_keys_are_refused(addon, sample, bpy):
    analysis = submodule(addon, "blender.analysis")
    clip_mod = submodule(addon, "core.clip")
    obj = sample("accad_walk.blend")
    compat = submodule(addon, "blender.compat")
    fc = compat.fcurves(*compat.assigned_action(obj))[0]
    fc.keyframe_points[3].co.y = float("nan")
    with pytest.raises(clip_mod.MobilityError, match="non-finite"):
        analysis.analyze_object(obj)
    assert not obj.mobility.analysis.valid


def test_bone_map_preset_round_trip(addon, sample, bpy, tmp_path):
    obj = sample("accad_walk.blend")
    names = rigs.family_names(rigs.UNRELATED)
    rigs.rename_bones(obj, names)
    obj.mobility.bone_map.assign(names)
    preset = tmp_path / "map.json"
    bpy.ops.mobility.save_bone_map(filepath=str(preset))
    obj.mobility.bone_map.assign({})
    bpy.ops.mobility.load_bone_map(filepath=str(preset))
    assert obj.mobility.bone_map.as_dict() == names
    obj = sample("cmu_walk.blend")
    with pytest.raises(RuntimeError, match="does not have: bone_a"):
        bpy.ops.mobility.load_bone_map(filepath=str(preset))
