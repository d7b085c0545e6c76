"""The clip variants of scripts/make_clip_variants.py are what they claim, checked against the
sample clips they were made from (not against the add-on)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import SAMPLES, evaluated_world

SAMPLE_NAMES = ("accad_walk", "cmu_walk", "accad_sidestep_right")
JOINTS = ("Hips", "LeftUpLeg", "RightUpLeg", "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")
FEET = ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")


def armature(bpy, path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def heads(bpy, path, frames, names=None):
    """(F, B, 3) evaluated world head positions; all bones by default."""
    obj = armature(bpy, path)
    names = names or [b.name for b in obj.data.bones]
    return evaluated_world(bpy, obj, frames, list(names))[..., :3, 3]


def source_range(bpy, sample):
    armature(bpy, SAMPLES / (sample + ".blend"))
    scene = bpy.context.scene
    return np.arange(scene.frame_start, scene.frame_end + 1)


def hips_first(obj):
    """JOINTS, then every other bone."""
    return list(JOINTS) + [b.name for b in obj.data.bones if b.name not in JOINTS]


def facing_frame(points):
    """(F, B, 3) positions relative to the hips (joint 0), turned so the thighs lie along x."""
    rel = points - points[:, :1]
    across = points[:, 2, :2] - points[:, 1, :2]
    yaw = np.arctan2(across[:, 1], across[:, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    x = c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1]
    y = s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
    return np.stack([x, y, rel[..., 2]], axis=-1)


@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_in_place_removes_the_travel_and_keeps_the_rest(bpy, variants, sample):
    out, manifest = variants
    entry = manifest[sample + "__in_place"]
    frames = source_range(bpy, sample)
    src = heads(bpy, SAMPLES / (sample + ".blend"), frames)
    var = heads(bpy, out / entry["file"], frames)
    names = [b.name for b in bpy.data.objects[entry["armature"]].data.bones]
    hips = names.index("Hips")
    assert np.linalg.norm(src[-1, hips, :2] - src[0, hips, :2]) > 3.0
    # The hips stay over the origin; only the sway is left.
    assert np.linalg.norm(var[-1, hips, :2] - var[0, hips, :2]) < 0.05
    assert np.linalg.norm(var[:, hips, :2].mean(axis=0)) < 0.05
    assert np.linalg.norm(var[:, hips, :2], axis=-1).max() < 0.15
    # Every joint moved by the same horizontal travel: feet = original minus the travel.
    travel = src[:, hips] - var[:, hips]
    np.testing.assert_allclose(src - var, np.broadcast_to(travel[:, None], src.shape), atol=1e-4)
    np.testing.assert_allclose(travel[:, 2], 0.0, atol=1e-5)
    # The travel is the root motion, not the sway: smooth, at most 2 mm off a straight step.
    assert np.abs(np.diff(travel[:, :2], 2, axis=0)).max() < 2e-3
    # Where the original plants a foot, the in-place foot slides backwards.
    fps = bpy.context.scene.render.fps
    direction = travel[-1, :2] - travel[0, :2]
    direction /= np.linalg.norm(direction)
    for toe in (names.index("LeftToeBase"), names.index("RightToeBase")):
        planted = np.linalg.norm(np.gradient(src[:, toe, :2], axis=0), axis=-1) * fps < 0.1
        slide = np.gradient(var[:, toe, :2], axis=0)[planted] @ direction * fps
        assert planted.sum() > 10 and slide.mean() < -0.5
    assert entry["expected_carrier"] == "HIPS" and entry["expected_carrier_bone"] == "Hips"


@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_one_loop_is_one_cycle_from_frame_1(bpy, variants, sample):
    out, manifest = variants
    entry = manifest[sample + "__one_loop"]
    obj = armature(bpy, out / entry["file"])
    first, last = obj.animation_data.action.frame_range
    assert (first, bpy.context.scene.frame_start) == (1, 1)
    assert bpy.context.scene.frame_end == last
    frames = np.arange(1, int(last) + 1)
    var = heads(bpy, out / entry["file"], frames, JOINTS)
    # The same motion, only trimmed and renumbered.
    offset = entry["frame_map"]["offset"]
    src = heads(bpy, SAMPLES / (sample + ".blend"), frames - offset, JOINTS)
    np.testing.assert_allclose(var, src, atol=1e-5)
    # The last pose repeats the first, relative to the hips. The real sidestep is not steady:
    # no two frames a period apart in the take repeat within 3 cm over all joints (best 4.4).
    obj = armature(bpy, out / entry["file"])
    local = facing_frame(heads(bpy, out / entry["file"], [1, last], hips_first(obj)))
    mismatch = np.linalg.norm(local[-1] - local[0], axis=-1)
    assert mismatch[: len(JOINTS)].max() < (0.04 if "sidestep" in sample else 0.03)
    assert mismatch.max() < (0.05 if "sidestep" in sample else 0.03)
    # A foot is planted at frame 1 and was already before it (the contact is under way).
    before = heads(bpy, SAMPLES / (sample + ".blend"), [frames[0] - offset - 3], JOINTS)[0]
    toes = [JOINTS.index(n) for n in ("LeftToeBase", "RightToeBase")]
    floor = var[:, toes, 2].min(axis=0)
    planted = [
        t
        for k, t in enumerate(toes)
        if var[0, t, 2] - floor[k] < 0.03 and np.linalg.norm(var[0, t] - before[t]) < 0.02
    ]
    assert planted


@pytest.mark.parametrize(
    "variant", ("scale_0.01", "scale_100", "obj_scale_0.01", "cm_obj_scale_0.01")
)
@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_scaled_rigs_move_the_same_times_the_factor(bpy, variants, sample, variant):
    out, manifest = variants
    entry = manifest[sample + "__" + variant]
    factor = entry["world_scale"]
    frames = source_range(bpy, sample)[::23]
    src = heads(bpy, SAMPLES / (sample + ".blend"), frames)
    lengths = np.array([b.length for b in bpy.data.objects[entry["armature"]].data.bones])
    var = heads(bpy, out / entry["file"], frames)
    obj = bpy.data.objects[entry["armature"]]  # now the variant's
    data_scale = np.array([b.length for b in obj.data.bones]) / lengths
    np.testing.assert_allclose(var, src * factor, atol=1e-4 * factor)
    object_scale = {"scale_0.01": 1, "scale_100": 1, "obj_scale_0.01": 0.01}.get(variant, 0.01)
    np.testing.assert_allclose(obj.scale, object_scale, rtol=1e-6)
    np.testing.assert_allclose(data_scale, factor / object_scale, rtol=1e-5)


@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_laid_out_rest_moves_the_same(bpy, variants, sample):
    out, manifest = variants
    entry = manifest[sample + "__laid_out"]
    frames = source_range(bpy, sample)
    src_obj = armature(bpy, SAMPLES / (sample + ".blend"))
    src_dirs = np.array([np.array(b.vector.normalized()) for b in src_obj.data.bones])
    src_heads = np.array([np.array(b.head_local) for b in src_obj.data.bones])
    src = heads(bpy, SAMPLES / (sample + ".blend"), frames)
    obj = armature(bpy, out / entry["file"])
    rest = np.array([np.array(b.matrix_local) for b in obj.data.bones])
    assert np.abs(src_dirs - [0, 1, 0]).max() > 0.5  # the original rest is not laid out
    # Every bone along +Y with zero roll (identity rest rotation), heads where they were.
    np.testing.assert_allclose(rest[:, :3, :3], np.tile(np.eye(3), (len(rest), 1, 1)), atol=1e-6)
    np.testing.assert_allclose(rest[:, :3, 3], src_heads, atol=1e-6)
    var = heads(bpy, out / entry["file"], frames)
    np.testing.assert_allclose(var, src, atol=1e-4)


def assert_fbx_import_object(obj, entry):
    """The armature object as Blender's FBX importer gives a Y-up cm file: Rx(90 deg), x 0.01."""
    np.testing.assert_allclose(obj.rotation_euler, (np.pi / 2, 0, 0), atol=1e-6)
    np.testing.assert_allclose(obj.scale, 0.01, rtol=1e-6)
    np.testing.assert_allclose(obj.location, 0.0, atol=1e-6)
    np.testing.assert_allclose(np.array(obj.matrix_world), entry["object_matrix"], atol=1e-6)
    assert entry["world_scale"] == 1.0
    assert entry["expected_carrier"] == "HIPS"
    assert entry["expected_carrier_bone"] == "mixamorig:Hips"


@pytest.mark.parametrize("variant", ("yup_cm_mixamo", "in_place_yup_cm_mixamo"))
@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_yup_cm_mixamo_is_an_fbx_import_moving_the_same(bpy, variants, sample, variant):
    out, manifest = variants
    entry = manifest[sample + "__" + variant]
    source = SAMPLES / (sample + ".blend")
    if variant.startswith("in_place"):
        source = out / manifest[sample + "__in_place"]["file"]
    frames = source_range(bpy, sample)
    src_obj = armature(bpy, source)
    names = [b.name for b in src_obj.data.bones]
    src_rest = np.array([np.array(b.matrix_local) for b in src_obj.data.bones])
    src = heads(bpy, source, frames)
    obj = armature(bpy, out / entry["file"])
    assert [b.name for b in obj.data.bones] == ["mixamorig:" + n for n in names]
    assert_fbx_import_object(obj, entry)
    # The rest in cm in a Y-up armature space: armature = 100 Rx(-90) world (source: identity).
    rest = np.array([np.array(b.matrix_local) for b in obj.data.bones])
    to_yup = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    np.testing.assert_allclose(rest[:, :3, 3], 100 * src_rest[:, :3, 3] @ to_yup.T, atol=1e-3)
    np.testing.assert_allclose(rest[:, :3, :3], to_yup @ src_rest[:, :3, :3], atol=1e-5)
    var = heads(bpy, out / entry["file"], frames)
    hips = bpy.data.objects[entry["armature"]].pose.bones["mixamorig:Hips"]
    assert hips.head.y > 50  # posed (last frame), the hips are up the armature's Y, in cm
    np.testing.assert_allclose(var, src, atol=1e-4)


ROUND_TRIPS = ("fbx", "gltf", "in_place_mixamo_fbx", "yup_cm_mixamo_fbx")


@pytest.mark.parametrize("variant", ROUND_TRIPS)
@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_round_trips_keep_the_world_motion(bpy, variants, sample, variant):
    out, manifest = variants
    entry = manifest[sample + "__" + variant]
    assert (out / entry["exported"]).is_file()
    frames = source_range(bpy, sample)
    frames = frames[5 : -5 : len(frames) // 6]
    if variant == "in_place_mixamo_fbx":
        source = out / manifest[sample + "__in_place"]["file"]
        names = ["mixamorig:" + n for n in JOINTS]
    elif variant == "yup_cm_mixamo_fbx":
        source, names = SAMPLES / (sample + ".blend"), ["mixamorig:" + n for n in JOINTS]
    else:
        source, names = SAMPLES / (sample + ".blend"), list(JOINTS)
    src = heads(bpy, source, frames, JOINTS)
    rate, offset = entry["frame_map"]["scale"], entry["frame_map"]["offset"]
    var = heads(bpy, out / entry["file"], rate * frames + offset, names)
    obj = bpy.data.objects[entry["armature"]]
    np.testing.assert_allclose(np.array(obj.matrix_world), entry["object_matrix"], atol=1e-6)
    np.testing.assert_allclose(var, src, atol=0.01)
    if variant == "yup_cm_mixamo_fbx":  # the importer's own object transform, kept as it gave it
        assert_fbx_import_object(obj, entry)
