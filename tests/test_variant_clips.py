"""Clips as animators have them (scripts/make_clip_variants.py: in place, one loop, scaled,
laid-out rest, FBX and glTF round trips, Mixamo-style): each analyses without help, finds the
contacts and cycle of its original, and deforms with planted feet, on Blender's own pose."""

import numpy as np
import pytest
from helpers import SAMPLES, contact_intervals, evaluated_world, submodule

SAMPLE_NAMES = ("accad_walk", "cmu_walk", "accad_sidestep_right")
KINDS = (
    "in_place",
    "one_loop",
    "scale_0.01",
    "scale_100",
    "obj_scale_0.01",
    "cm_obj_scale_0.01",
    "laid_out",
    "fbx",
    "gltf",
    "in_place_mixamo_fbx",
    "yup_cm_mixamo",
    "in_place_yup_cm_mixamo",
    "yup_cm_mixamo_fbx",
)
DEG = np.pi / 180
_ORIGINALS = {}


def analysed(bpy, path, name=None):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = (
        bpy.data.objects[name]
        if name
        else next(o for o in bpy.data.objects if o.type == "ARMATURE")
    )
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    return obj


def contact_masks(a, frames):
    """Side -> (N,) contact mask over the clip's frames, from the stored analysis strings."""
    out = {}
    for side in "lr":
        mask = np.zeros(len(frames), dtype=bool)
        text = getattr(a, "contacts_" + side)
        for part in filter(None, text.split(", ")):
            start, end = (int(v) - int(frames[0]) for v in part.split("-"))
            if start <= end:
                mask[start : end + 1] = True
            else:  # wraps around the clip's ends
                mask[start:] = mask[: end + 1] = True
        out[side] = mask
    return out


def original(bpy, sample):
    if sample not in _ORIGINALS:
        obj = analysed(bpy, SAMPLES / (sample + ".blend"))
        a = obj.mobility.analysis
        frames = np.arange(a.frame_start, a.frame_end + 1)
        _ORIGINALS[sample] = {
            "frames": frames,
            "masks": contact_masks(a, frames),
            "kind": a.kind,
            "cycle_s": (a.cycle_end - a.cycle_start) / a.fps,
            "fps": a.fps,
            "leg": a.leg_length,
        }
    return _ORIGINALS[sample]


def mask_disagreement(source, mask, frames, frame_map):
    """Frames (in source frames) where the variant's contact state differs from the source's,
    further than 2 frames at 30 fps (8 at 120 fps) from the source's contact transitions."""
    reach = 2 * max(1.0, source["fps"] / 30) + 0.5
    src_frames = (frames - frame_map["offset"]) / frame_map["scale"]
    index = np.round(src_frames - source["frames"][0]).astype(int)
    inside = (index >= 0) & (index < len(source["frames"]))
    bad = []
    for side in "lr":
        ref = source["masks"][side]
        edges = np.flatnonzero(np.diff(ref.astype(int))) + 0.5
        for k in np.flatnonzero(inside):
            if mask[side][k] != ref[index[k]] and (
                not len(edges) or np.abs(edges - index[k]).min() > reach
            ):
                bad.append((side, float(src_frames[k])))
    return bad


def plant_drift(src, out, ankle, ball, held):
    """Worst horizontal slide of a planted ball beyond the source's own: the deformed ball must
    move as the source ball did, turned by the foot's change of yaw."""

    def yaw(p, i):
        d = p[i, ball, :2] - p[i, ankle, :2]
        return np.arctan2(d[1], d[0])

    r = held[0]
    turn = yaw(out, r) - yaw(src, r)
    c, s = np.cos(turn), np.sin(turn)
    d = src[held, ball, :2] - src[r, ball, :2]
    expected = out[r, ball, :2] + d @ np.array([[c, s], [-s, c]])
    return float(np.linalg.norm(out[held, ball, :2] - expected, axis=-1).max())


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_variant_analyses_like_its_original_and_deforms_with_planted_feet(
    addon, bpy, variants, sample, kind
):
    folder, manifest = variants
    entry = manifest["%s__%s" % (sample, kind)]
    source = original(bpy, sample)
    obj = analysed(bpy, folder / entry["file"], entry["armature"])
    a = obj.mobility.analysis
    frames = np.arange(a.frame_start, a.frame_end + 1)
    size = a.leg_length / source["leg"]
    assert size == pytest.approx(entry["world_scale"], rel=0.02)

    # The same contacts (within 2 frames) and the same kind and length of cycle.
    bad = mask_disagreement(source, contact_masks(a, frames), frames, entry["frame_map"])
    assert not bad, bad[:5]
    if kind == "one_loop":  # one gait cycle whose last frame repeats the first: all of it
        assert a.kind == "CYCLE" and (a.cycle_start, a.cycle_end) == (a.frame_start, a.frame_end)
    else:
        assert a.kind == source["kind"]
        cycle_s = (a.cycle_end - a.cycle_start) / a.fps
        assert cycle_s == pytest.approx(source["cycle_s"], abs=2.5 / source["fps"] + 1 / a.fps)
    if kind.startswith("in_place"):
        assert a.in_place_speed > 0.5 * size

    # Deform (stretch +15 % of the path, turn 20, orientation 10) with Fix Feet: plants hold.
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    stretch = 0.15 * controller.path_length
    assert bpy.ops.mobility.deform_clip(stretch=stretch, turn=20 * DEG, orientation=10 * DEG)
    result = obj.animation_data.action
    first, last = (int(f) for f in result.frame_range)
    m = obj.mobility.bone_map
    names = [m.foot_l, m.toe_l or m.foot_l, m.foot_r, m.toe_r or m.foot_r, m.hips]
    out = evaluated_world(bpy, obj, np.arange(first, last + 1), names)[..., :3, 3]
    sk = controller.clip.skeleton
    src = controller.world[:, [sk.index(n) for n in names]][..., :3, 3]  # with inferred travel
    worst = 0.0
    for k, side in enumerate("lr"):
        shortfall = np.asarray(result["mobility_shortfall_" + side])
        for start, end in contact_intervals(result, first)[side]:
            held = [i for i in range(start, end + 1) if shortfall[i] < 1e-3 * size]
            if len(held) > 1:
                worst = max(worst, plant_drift(src, out, 2 * k, 2 * k + 1, held))
    assert worst < 0.01 * size, "a plant slides %.1f mm" % (1000 * worst / size)
    hips = out[:, 4, :2]
    travelled = np.linalg.norm(np.diff(hips, axis=0), axis=-1).sum()
    assert travelled > 0.9 * (controller.path_length + stretch)  # the result travels


@pytest.mark.parametrize("sample", SAMPLE_NAMES)
def test_in_place_root_motion_travels_like_the_original(addon, bpy, variants, sample):
    """Add Root Motion bakes an in-place clip's travel: its hips cover the original's path over
    the cycle within 5 %, and the planted feet hold."""
    folder, manifest = variants
    src = analysed(bpy, SAMPLES / (sample + ".blend"))
    a = src.mobility.analysis
    cycle = np.arange(a.cycle_start, a.cycle_end + 1)
    path = np.linalg.norm(
        np.diff(
            evaluated_world(bpy, src, cycle, [src.mobility.bone_map.hips])[:, 0, :2, 3], axis=0
        ),
        axis=-1,
    ).sum()
    entry = manifest["%s__in_place" % sample]
    obj = analysed(bpy, folder / entry["file"], entry["armature"])
    assert bpy.ops.mobility.add_root_motion() == {"FINISHED"}
    result = obj.animation_data.action
    assert result.name.endswith("[root motion]")
    pose = evaluated_world(bpy, obj, cycle, [obj.mobility.bone_map.hips])
    travel = np.linalg.norm(np.diff(pose[:, 0, :2, 3], axis=0), axis=-1).sum()
    assert travel == pytest.approx(path, rel=0.05)


@pytest.mark.parametrize("root_motion", ["OBJECT", "HIPS"])
def test_in_place_steps_travel_on_the_chosen_carrier(addon, bpy, variants, root_motion):
    folder, manifest = variants
    entry = manifest["accad_walk__in_place"]
    bpy.ops.wm.open_mainfile(filepath=str(folder / entry["file"]))
    obj = bpy.data.objects[entry["armature"]]
    bpy.context.view_layer.objects.active = obj
    obj.mobility.root_motion = root_motion
    source = obj.animation_data.action
    keyed = {fc.data_path for fc in source.layers[0].strips[0].channelbags[0].fcurves}
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.analysis.carrier == root_motion
    assert bpy.ops.mobility.generate_steps(count=4) == {"FINISHED"}
    result = obj.animation_data.action
    paths = {fc.data_path for fc in result.layers[0].strips[0].channelbags[0].fcurves}
    assert ("location" in paths) == (root_motion == "OBJECT") and "location" not in keyed
    first, last = (int(f) for f in result.frame_range)
    hips = evaluated_world(bpy, obj, np.arange(first, last + 1), [obj.mobility.bone_map.hips])
    travel = np.linalg.norm(hips[-1, 0, :2, 3] - hips[0, 0, :2, 3])
    assert travel > 4 * 1.2  # four cycles of a 1.33 m stride, give or take the capture's drift


def test_a_scaled_rig_gets_the_same_map(addon, bpy, variants):
    """Scaling the character by 0.01 or 100 scales the map and changes none of its classes."""
    folder, manifest = variants
    maps = submodule(addon, "core.maps")
    glue = submodule(addon, "blender.analysis")
    found = {}
    for name in ("accad_walk__scale_0.01", "accad_walk__scale_100"):
        entry = manifest[name]
        obj = analysed(bpy, folder / entry["file"], entry["armature"])
        found[entry["world_scale"]] = maps.planar_map(glue.build_controller(obj).controller)
    obj = analysed(bpy, SAMPLES / "accad_walk.blend")
    found[1.0] = maps.planar_map(glue.build_controller(obj).controller)
    for k in (0.01, 100.0):
        assert found[k].grid.cell == pytest.approx(k * found[1.0].grid.cell, rel=1e-6)
        np.testing.assert_array_equal(found[k].classes, found[1.0].classes)
    assert (found[1.0].classes == maps.VALID).sum() > 100


def test_legs_that_pass_close_in_the_capture_are_not_a_fault(addon, bpy, variants):
    """Issue 25: a walk whose legs pass close in the capture itself (the ACCAD walk with each
    foot 3.5 cm nearer the midline, as a narrower-stanced performer walks) has its undeformed
    cell dark blue, while a deformation that brings the legs closer still collides."""
    folder, manifest = variants
    entry = manifest["accad_walk__narrow_stance"]
    narrowed, original = entry["closest_ankles_m"][1], entry["closest_ankles_m"][0]
    assert narrowed < original - 0.05  # the ankles pass 7 cm closer than in the source
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    glue = submodule(addon, "blender.analysis")
    obj = analysed(bpy, folder / entry["file"], entry["armature"])
    controller = glue.build_controller(obj).controller
    model = submodule(addon, "core.sampling").QualityModel(controller)
    own = model.evaluate(0.0, 0.0, 0.0)
    assert float(own.clearance) < -0.01  # the capture's own capsules overlap by over 1 cm
    assert int(own.collision_frames) == 0 and int(own.classes) == quality.VALID
    cmap = maps.planar_map(controller, model=model)
    row, col, _ = cmap.grid.locate(controller.end_placement(0.0, 0.0, 0.0)[:2])
    assert cmap.classes[row, col] == quality.VALID
    colliding = cmap.covered & (cmap.metrics["collision_frames"] > 0)
    assert colliding.any()
    assert (cmap.metrics["clearance"][colliding] < 0).all()
    # judged against zero clearance, as before, every cell of this clip would collide
    assert (cmap.metrics["clearance"][cmap.covered] < 0).all()
