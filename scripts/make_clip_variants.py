"""Make variants of sample clips as animators have them: in place, one loop, scaled, laid-out
rest, a Mixamo / Unreal FBX as Blender imports it (object Rx(90) x 0.01 over Y-up cm bones named
mixamorig:*, made directly and through Blender's FBX exporter) and FBX / glTF round trips, all
with Blender's own tools.

    .venv/bin/python scripts/make_clip_variants.py [--out DIR] [--only NAME...]

NAME is a variant (in_place, scale_100, fbx, ...), a sample (accad_walk, ...) or both joined
by "__". Writes <sample>__<variant>.blend (and the exported .fbx/.glb) plus variants.json.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from bpy_extras.anim_utils import action_get_channelbag_for_slot
from mathutils import Matrix, Vector

ROOT = Path(__file__).resolve().parent.parent
# the shared takes sit beside the checkout (or beside the worktrees' folder)
MOCAP = next(
    (p for p in (ROOT.parent / "shared" / "mocap", ROOT.parent.parent / "shared" / "mocap")
     if p.is_dir()),
    ROOT.parent / "shared" / "mocap",
)  # fmt: skip
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mobility_addon.core import bonemap, clip, contacts, cycles, trajectory  # noqa: E402

SAMPLES = ("accad_walk", "cmu_walk", "accad_sidestep_right")
HIPS = "Hips"  # these BVH rigs carry the ground trajectory on the Hips bone's location keys
MIXAMO_PREFIX = "mixamorig:"
LOOP_LEAD = (0.1, 0.6)  # of the start contact already under way at the loop's frame 1
LOOP_REACH = 3  # frames the loop end may move to match its start best
# The turn of the ACCAD turn-left take (file frames, end excluded): its gait cycle around the
# turn (10-90 % of it between file frames 101 and 139) turns about 70 degrees.
TURN_BVH = "accad_f1_b09_walk_turn_left90.bvh"
TURN_FRAMES = (80, 150)
GAME_HEIGHT = 0.2  # m, a game character of the open glTF loop
# A Mixamo / Unreal FBX (Y up, centimetres) as Blender's FBX importer gives it: the armature
# object turned 90 degrees about X and scaled 0.01, the bones in cm in the Y-up armature space.
YUP_CM_ROTATION = (math.radians(90.0), 0.0, 0.0)
YUP_CM_SCALE = 0.01
# Export settings that write the object as it is (no baked space transform, no extra scale):
# the armature node comes out as FBX files from Mixamo have it, identity in a Y-up cm file.
YUP_CM_EXPORT = {
    "apply_unit_scale": False,
    "apply_scale_options": "FBX_SCALE_NONE",
    "bake_space_transform": False,
    "axis_forward": "-Z",
    "axis_up": "Y",
}


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "variants")
    parser.add_argument("--only", nargs="*", default=[], metavar="NAME")
    parser.add_argument("--samples", type=Path, default=ROOT / "sample_blends")
    parser.add_argument("--mocap", type=Path, default=MOCAP, help="the shared BVH takes")
    return parser.parse_args(argv)


# --- Blender helpers -----------------------------------------------------------------------


def armature():
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def open_sample(samples, name):
    bpy.ops.wm.open_mainfile(filepath=str(samples / (name + ".blend")))
    obj = armature()
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def fcurves(obj):
    adt = obj.animation_data
    return action_get_channelbag_for_slot(adt.action, adt.action_slot).fcurves


def scene_frames():
    scene = bpy.context.scene
    return np.arange(scene.frame_start, scene.frame_end + 1)


def world_matrices(obj, frames, names=None):
    """Evaluated world matrices (F, B, 4, 4) of the pose bones."""
    names = names or [b.name for b in obj.data.bones]
    out = np.empty((len(frames), len(names), 4, 4))
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        mw = np.array(obj.matrix_world)
        for b, n in enumerate(names):
            out[k, b] = mw @ np.array(obj.pose.bones[n].matrix)
    return out


def set_keys(fc, values):
    """Replace the values of an F-curve's keys (one per key, in order) and refresh handles."""
    co = np.empty(2 * len(fc.keyframe_points))
    fc.keyframe_points.foreach_get("co", co)
    co[1::2] = values
    fc.keyframe_points.foreach_set("co", co)
    fc.update()


def key_values(fc):
    co = np.empty(2 * len(fc.keyframe_points))
    fc.keyframe_points.foreach_get("co", co)
    return co[0::2], co[1::2]


def hips_location_curves(obj, bone=HIPS):
    path = 'pose.bones["%s"].location' % bone
    return [fcurves(obj).find(path, index=i) for i in range(3)]


def set_mode(obj, mode):
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode=mode)


def save(path):
    path.unlink(missing_ok=True)
    bpy.context.scene.frame_set(bpy.context.scene.frame_start)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)


def describe(obj):
    """Object transform, action, slot and NLA tracks as the file holds them."""
    adt = obj.animation_data
    action = adt.action if adt else None
    return {
        "armature": obj.name,
        "object_matrix": [list(map(float, row)) for row in obj.matrix_world],
        "object_location": list(obj.location),
        "object_rotation_euler": list(obj.rotation_euler),
        "object_rotation_mode": obj.rotation_mode,
        "object_scale": list(obj.scale),
        "action": action.name if action else None,
        "slot": adt.action_slot.identifier if action and adt.action_slot else None,
        "action_frame_range": list(action.frame_range) if action else None,
        "nla_tracks": [
            {
                "track": t.name,
                "mute": t.mute,
                "strips": [
                    {
                        "strip": s.name,
                        "action": s.action.name if s.action else None,
                        "frame_start": s.frame_start,
                        "frame_end": s.frame_end,
                    }
                    for s in t.strips
                ],
            }
            for t in (adt.nla_tracks if adt else ())
        ],
        "actions_in_file": sorted(a.name for a in bpy.data.actions),
        "bones": len(obj.data.bones),
        "scene_frame_range": [bpy.context.scene.frame_start, bpy.context.scene.frame_end],
        "scene_fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base,
    }


# --- the cycle, from the add-on's core analysis ----------------------------------------------


def skeleton(obj):
    bones = list(obj.data.bones)
    index = {b.name: i for i, b in enumerate(bones)}
    return clip.Skeleton(
        names=tuple(b.name for b in bones),
        parents=np.array([index[b.parent.name] if b.parent else -1 for b in bones]),
        rest=np.array([np.array(b.matrix_local) for b in bones]),
        rotation_modes=tuple(obj.pose.bones[b.name].rotation_mode for b in bones),
        lengths=np.array([b.length for b in bones]),
    )


def gait_cycle(obj):
    """(start, end, contacts of both feet) frame indices of one steady gait cycle (core)."""
    sk = skeleton(obj)
    frames = scene_frames()
    world = world_matrices(obj, frames)
    bmap = bonemap.guess_bone_map(sk)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    first = 0
    while True:
        part = world[first:]
        traj = trajectory.extract_trajectory(
            part, sk.index(bmap["hips"]), sk.index(bmap["thigh_l"]), sk.index(bmap["thigh_r"])
        )
        found = contacts.foot_contacts(part, sk, bmap, fps)
        pose = cycles.local_pose(part, sk, bmap, traj, fps, frames[first:])
        choice = cycles.extract_cycle(found, pose)
        if choice.kind == cycles.CYCLE:
            break
        first += choice.end  # a step from rest (sidesteps): look for a cycle after it
    shifted = [(first + a, first + b) for got in found.intervals.values() for a, b in got]
    return first + choice.start, first + choice.end, shifted


def facing_local(obj, world):
    """(F, B, 3) heads relative to the hips, in the hips' facing frame (yaw removed)."""
    bmap = bonemap.guess_bone_map(skeleton(obj))
    names = [b.name for b in obj.data.bones]
    hips, left, right = (names.index(bmap[r]) for r in ("hips", "thigh_l", "thigh_r"))
    yaw = trajectory.facing_yaw(world[:, left, :3, 3], world[:, right, :3, 3])
    rel = world[:, :, :3, 3] - world[:, hips : hips + 1, :3, 3]
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    x, y = c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]
    return np.stack([x, y, rel[..., 2]], axis=-1)


# --- variants ------------------------------------------------------------------------------


def v_in_place(obj, ctx):
    """Remove the hips' ground travel (trend of the XY over one cycle) from the Hips keys."""
    frames = scene_frames()
    hips = world_matrices(obj, frames, [HIPS])[:, 0, :3, 3]
    start, end, _ = ctx["cycle"]
    window = end - start
    pad = window // 2
    padded = np.pad(hips[:, :2], ((pad, pad), (0, 0)), mode="reflect", reflect_type="odd")
    kernel = np.ones(2 * pad + 1) / (2 * pad + 1)
    trend = np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in (0, 1)], -1)
    travel = np.zeros((len(frames), 3))
    travel[:, :2] = trend
    # World travel into the Hips rest frame (object and rest matrices; no parent).
    to_local = np.linalg.inv(
        np.array(obj.matrix_world.to_3x3() @ obj.data.bones[HIPS].matrix_local.to_3x3())
    )
    curves = hips_location_curves(obj)
    key_frames = key_values(curves[0])[0]
    rows = np.searchsorted(frames, np.round(key_frames).astype(int))
    delta = travel[rows] @ to_local.T
    for i, fc in enumerate(curves):
        set_keys(fc, key_values(fc)[1] - delta[:, i])
    obj.animation_data.action.name += "_InPlace"
    path = float(np.linalg.norm(np.diff(trend, axis=0), axis=1).sum())
    return {
        "kind": "in_place",
        "removed_travel_m": path,
        "trend_window_frames": 2 * pad + 1,
        "note": "Hips XY minus its %d-frame centred moving average (ends point-reflected, so "
        "the trend meets the hips at both ends)" % (2 * pad + 1),
    }


def v_one_loop(obj, ctx):
    """Trim to one gait cycle starting inside a contact; renumber the frames from 1."""
    start, end, intervals = ctx["cycle"]
    frames = scene_frames()
    world = world_matrices(obj, frames)
    period = end - start
    local = facing_local(obj, world)
    # Starts inside a contact of either foot (LOOP_LEAD of it under way), ends one period
    # later (+- LOOP_REACH): the pair whose poses match best, worst joint, yaw removed.
    best = None
    for c0, c1 in intervals:
        for first in range(
            c0 + round(LOOP_LEAD[0] * (c1 - c0)), c0 + round(LOOP_LEAD[1] * (c1 - c0)) + 1
        ):
            for last in range(first + period - LOOP_REACH, first + period + LOOP_REACH + 1):
                if c0 > 0 and last < len(frames):
                    error = np.linalg.norm(local[last] - local[first], axis=-1).max()
                    if best is None or error < best[0]:
                        best = (error, first, last, (c0, c1))
    error, first, last, (c0, c1) = best
    f0, f1 = int(frames[first]), int(frames[last])
    shift = f0 - 1
    for fc in fcurves(obj):
        points = fc.keyframe_points
        for kp in reversed(list(points)):
            if not f0 - 1e-3 <= kp.co[0] <= f1 + 1e-3:
                points.remove(kp, fast=True)
        for attr in ("co", "handle_left", "handle_right"):
            co = np.empty(2 * len(points))
            points.foreach_get(attr, co)
            co[0::2] -= shift
            points.foreach_set(attr, co)
        fc.update()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, f1 - shift
    obj.animation_data.action.name += "_Loop"
    return {
        "kind": "one_loop",
        "source_frames": [f0, f1],
        "cycle_source_frames": [int(frames[start]), int(frames[end])],
        "start_contact_source_frames": [int(frames[c0]), int(frames[c1])],
        "end_mismatch_max_m": float(error),
    }


def scale_rig(obj, factor):
    """The skeleton itself `factor` times the size: rest bones and location keys, object scale 1."""
    obj.scale = (factor,) * 3
    bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
    # transform_apply scales the bones but not the location keys.
    for fc in fcurves(obj):
        if fc.data_path.endswith(".location"):
            set_keys(fc, key_values(fc)[1] * factor)


def v_scale_001(obj, ctx):
    scale_rig(obj, 0.01)
    return {"kind": "scaled_data", "world_scale": 0.01}


def v_scale_100(obj, ctx):
    scale_rig(obj, 100.0)
    return {"kind": "scaled_data", "world_scale": 100.0}


def v_obj_scale_001(obj, ctx):
    obj.scale = (0.01,) * 3
    return {"kind": "object_scale", "world_scale": 0.01, "note": "data in metres, object 0.01"}


def v_cm_obj_scale_001(obj, ctx):
    scale_rig(obj, 100.0)
    obj.scale = (0.01,) * 3
    return {"kind": "object_scale", "world_scale": 1.0, "note": "data in cm, object 0.01 (FBX)"}


def rekey_to_pose(obj, pose_new, what, stray=1e-5):
    """Set the location and rotation keys (one per scene frame) so the pose bones' armature-space
    matrices are pose_new (F, B, 4, 4) over the rest the armature now has; bones without
    location keys must need less than `stray` (armature units) of location."""
    names = [b.name for b in obj.data.bones]
    new_rest = np.array([np.array(b.matrix_local) for b in obj.data.bones])
    parents = [names.index(b.parent.name) if b.parent else -1 for b in obj.data.bones]
    basis = np.empty_like(pose_new)
    for b, p in enumerate(parents):
        if p < 0:
            basis[:, b] = np.linalg.inv(new_rest[b]) @ pose_new[:, b]
        else:
            offset = np.linalg.inv(new_rest[p]) @ new_rest[b]
            basis[:, b] = np.linalg.inv(offset) @ np.linalg.inv(pose_new[:, p]) @ pose_new[:, b]
    by_path = {}
    for fc in fcurves(obj):
        by_path.setdefault(fc.data_path, {})[fc.array_index] = fc
    worst_stray = 0.0
    for b, name in enumerate(names):
        pb = obj.pose.bones[name]
        key = 'pose.bones["%s"].' % name
        rot = by_path.get(key + "rotation_euler")
        loc = by_path.get(key + "location")
        if loc is None:
            worst_stray = max(worst_stray, float(np.abs(basis[:, b, :3, 3]).max()))
        else:
            for i, fc in loc.items():
                set_keys(fc, basis[:, b, i, 3])
        if rot is not None:
            eulers, prev = [], None
            for m in basis[:, b]:
                r = Matrix(m.tolist()).to_3x3().normalized()
                e = r.to_euler(pb.rotation_mode, prev) if prev else r.to_euler(pb.rotation_mode)
                eulers.append(tuple(e))
                prev = e
            eulers = np.array(eulers)
            for i, fc in rot.items():
                set_keys(fc, eulers[:, i])
    if worst_stray > stray:
        raise RuntimeError("%s: an unkeyed bone would need location %.2e" % (what, worst_stray))


def v_laid_out(obj, ctx):
    """Re-rest every bone along +Y with zero roll, heads kept; re-key so the deformation
    (pose @ rest^-1), hence every head and joint, is unchanged."""
    frames = scene_frames()
    old_rest = np.array([np.array(b.matrix_local) for b in obj.data.bones])
    mw = np.array(obj.matrix_world)
    world = world_matrices(obj, frames)
    pose_old = np.linalg.inv(mw) @ world  # armature space
    set_mode(obj, "EDIT")
    for eb in obj.data.edit_bones:
        eb.use_connect = False
    for eb in obj.data.edit_bones:
        length = eb.length
        eb.tail = eb.head + Vector((0.0, length, 0.0))
        eb.roll = 0.0
    set_mode(obj, "OBJECT")
    new_rest = np.array([np.array(b.matrix_local) for b in obj.data.bones])
    rekey_to_pose(obj, pose_old @ (np.linalg.inv(old_rest) @ new_rest), "laid_out")
    after = world_matrices(obj, frames)
    error = float(np.linalg.norm(after[..., :3, 3] - world[..., :3, 3], axis=-1).max())
    directions = np.array([np.array(b.vector.normalized()) for b in obj.data.bones])
    obj.animation_data.action.name += "_LaidOut"
    return {
        "kind": "laid_out",
        "rest_axis": [0.0, 1.0, 0.0],
        "max_head_error_m": error,
        "max_rest_direction_error": float(np.abs(directions - [0, 1, 0]).max()),
    }


NARROWING = 0.035  # m each foot moves toward the other: legs that pass close in the capture


def v_narrow_stance(obj, ctx):
    """The walk of a performer with a narrower stance: each leg turned about its hip, about the
    body's forward axis, so the foot comes NARROWING closer to the midline, and the foot turned
    back about the ankle so it stays flat; the legs' capsules then overlap in the capture itself
    (issue 25: a clean capture whose legs pass close)."""
    frames = scene_frames()
    mw = np.array(obj.matrix_world)
    pose = np.linalg.inv(mw) @ world_matrices(obj, frames)  # armature space
    names = [b.name for b in obj.data.bones]
    bmap = bonemap.guess_bone_map(skeleton(obj))
    hips = {s: names.index(bmap["thigh_" + s]) for s in ("l", "r")}
    yaw = trajectory.facing_yaw(pose[:, hips["l"], :3, 3], pose[:, hips["r"], :3, 3])
    forward = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1)
    new = pose.copy()
    for side, sign in (("l", -1.0), ("r", 1.0)):
        thigh, foot = names.index(bmap["thigh_" + side]), names.index(bmap["foot_" + side])
        leg = float(np.linalg.norm(pose[:, foot, :3, 3] - pose[:, thigh, :3, 3], axis=-1).mean())
        angle = sign * math.atan2(NARROWING, leg)
        below = [thigh] + [names.index(b.name) for b in obj.data.bones[thigh].children_recursive]
        feet = [foot] + [names.index(b.name) for b in obj.data.bones[foot].children_recursive]
        for k in range(len(frames)):
            turn = np.array(Matrix.Rotation(angle, 4, Vector(forward[k])).to_3x3())
            for b, pivot, rot in ((below, thigh, turn), (feet, foot, turn.T)):
                centre = new[k, pivot, :3, 3].copy()
                for i in b:
                    new[k, i, :3, :3] = rot @ new[k, i, :3, :3]
                    new[k, i, :3, 3] = centre + rot @ (new[k, i, :3, 3] - centre)
    rekey_to_pose(obj, new, "narrow_stance")
    after = np.linalg.inv(mw) @ world_matrices(obj, frames)
    ankles = [names.index(bmap["foot_" + s]) for s in ("l", "r")]
    gap = [
        float(np.linalg.norm(p[:, ankles[0], :3, 3] - p[:, ankles[1], :3, 3], axis=-1).min())
        for p in (pose, after)
    ]
    obj.animation_data.action.name += "_Narrow"
    return {"kind": "narrow_stance", "narrowing_m": NARROWING, "closest_ankles_m": gap}


def gltf_round_trip(path):
    """Through Blender's glTF exporter and importer, default options, into an empty file."""
    bpy.ops.export_scene.gltf(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(path))
    return armature()


def fbx_round_trip(path):
    bpy.ops.export_scene.fbx(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=str(path))
    return armature()


def v_fbx(obj, ctx):
    path = ctx["out"] / (ctx["stem"] + ".fbx")
    new = fbx_round_trip(path)
    return {"kind": "fbx", "exported": path.name, "world_scale": 1.0, "_obj": new}


def v_in_place_mixamo_fbx(obj, ctx):
    v_in_place(obj, ctx)
    for b in obj.data.bones:  # renaming a bone renames its F-curve paths too
        b.name = MIXAMO_PREFIX + b.name
    path = ctx["out"] / (ctx["stem"] + ".fbx")
    new = fbx_round_trip(path)
    return {
        "kind": "in_place_fbx",
        "exported": path.name,
        "world_scale": 1.0,
        "bone_prefix": MIXAMO_PREFIX,
        "_obj": new,
    }


def yup_cm_mixamo(obj, verify=True):
    """Turn the rig into an FBX import's: object Rx(90) x 0.01, rest and location keys in cm in
    the Y-up armature space, bones named mixamorig:*; every bone's world matrix unchanged but
    for the object's 0.01 scale (heads equal, orientations equal). (manifest entry, the world
    heads (F, B, 3) before, in bone order); verify: measure the new heads and orientations."""
    frames = scene_frames()
    before = world_matrices(obj, frames)
    old = obj.matrix_world.copy()
    if abs(old.to_3x3().determinant() - 1.0) > 1e-6:
        raise RuntimeError("yup_cm: the source object is scaled")
    obj.rotation_mode = "XYZ"
    obj.rotation_euler = YUP_CM_ROTATION
    obj.scale = (YUP_CM_SCALE,) * 3
    bpy.context.view_layer.update()
    # Data by D = new^-1 @ old = S(100) @ (rigid), so rest' = D rest S^-1 and the bases become
    # S basis S^-1: rotation keys as they were (each location is in its bone's rest frame, which
    # turns with it), location keys x100. Re-keyed from the target pose D pose S^-1 over the rest
    # Blender really made (its float32 rolls are ~1e-6 off, ~1e-5 m over metres of travel).
    unscale = np.diag([YUP_CM_SCALE] * 3 + [1.0])
    obj.data.transform(obj.matrix_world.inverted() @ old)
    target = np.linalg.inv(obj.matrix_world) @ before @ unscale
    rekey_to_pose(obj, target, "yup_cm", stray=1e-5 / YUP_CM_SCALE)
    for b in obj.data.bones:  # renaming a bone renames its F-curve paths too
        b.name = MIXAMO_PREFIX + b.name
    obj.animation_data.action.name += "_YupCmMixamo"
    entry = {
        "kind": "yup_cm_fbx_import",
        "world_scale": 1.0,
        "bone_prefix": MIXAMO_PREFIX,
        "data_scale": 1.0 / YUP_CM_SCALE,
        "note": "object rotation (90, 0, 0) deg, scale 0.01; rest and location keys in cm in "
        "a Y-up armature space, as Blender's FBX importer gives a Mixamo / Unreal FBX",
    }
    if verify:
        after = world_matrices(obj, frames)
        moved = np.linalg.norm(after[..., :3, 3] - before[..., :3, 3], axis=-1)
        turned = after[..., :3, :3] / YUP_CM_SCALE - before[..., :3, :3]
        entry.update(
            max_head_error_m=float(moved.max()), max_orientation_error=float(np.abs(turned).max())
        )
    return entry, before[..., :3, 3]


def v_yup_cm_mixamo(obj, ctx):
    return yup_cm_mixamo(obj)[0]


def v_in_place_yup_cm_mixamo(obj, ctx):
    removed = v_in_place(obj, ctx)
    entry = yup_cm_mixamo(obj)[0]
    entry.update(kind="in_place_yup_cm_fbx_import", removed_travel_m=removed["removed_travel_m"])
    return entry


def v_yup_cm_mixamo_fbx(obj, ctx):
    """Variant yup_cm_mixamo through Blender's FBX exporter (object transform kept) and back
    with the default import; the object transform is whatever the importer gives."""
    frames = scene_frames()
    source_fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    _, source = yup_cm_mixamo(obj, verify=False)
    names = [b.name for b in obj.data.bones]
    path = ctx["out"] / (ctx["stem"] + ".fbx")
    bpy.ops.export_scene.fbx(filepath=str(path), **YUP_CM_EXPORT)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=str(path))
    new = armature()
    entry = {
        "kind": "yup_cm_fbx",
        "exported": path.name,
        "export_settings": YUP_CM_EXPORT,
        "world_scale": 1.0,
        "bone_prefix": MIXAMO_PREFIX,
        "imported_object_rotation_deg": [math.degrees(a) for a in new.rotation_euler],
        "imported_object_scale": list(new.scale),
        "imported_bone_names": [b.name for b in new.data.bones],
        "_obj": new,
    }
    scene = bpy.context.scene
    if abs(scene.render.fps / scene.render.fps_base - source_fps) < 1e-6:
        offset = round(new.animation_data.action.frame_range[0] - frames[0])
        after = world_matrices(new, frames[::3] + offset, names)[..., :3, 3]
        error = np.linalg.norm(after - source[::3], axis=-1).max()
        entry["max_head_error_m"] = float(error)  # every third frame
    return entry


def cut_bvh(source: Path, first: int, end: int, path: Path) -> None:
    """The file frames first .. end - 1 of a BVH, as they are (header and channel values
    untouched), written to `path`: a shorter take of the same capture."""
    lines = source.read_text().splitlines()
    motion = lines.index("MOTION")
    frames = lines[motion + 3 :][first:end]
    header = lines[: motion + 1] + ["Frames: %d" % len(frames), lines[motion + 2]]
    path.write_text("\n".join(header + frames) + "\n")


def v_turning_bvh(obj, ctx):
    """The ACCAD turn-left take cut to its turn, a walk that curves about 70 degrees in one gait
    cycle, imported as a user does: Blender's BVH importer with its default options (cm as
    metres, the 30 fps keys on their file frames in a 24 fps scene)."""
    first, end = TURN_FRAMES
    path = ctx["out"] / (ctx["stem"] + ".bvh")
    cut_bvh(ctx["mocap"] / TURN_BVH, first, end, path)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(path))
    return {
        "kind": "turning_bvh",
        "exported": path.name,
        "source_bvh": TURN_BVH,
        "source_file_frames": [first, end - 1],
        "world_scale": 100.0,  # the take's centimetres read as metres
        "frame_map": {"scale": 1.0, "offset": 1.0 - first},  # of the take's file frames
        "_obj": armature(),
    }


def v_gltf_open_loop(obj, ctx):
    """A game asset's walk loop: in place, one gait cycle whose last frame does not repeat the
    first (the loop closes between the last frame and the first, as game engines play it), a
    character GAME_HEIGHT tall, through Blender's glTF exporter and importer (default options)."""
    removed = v_in_place(obj, ctx)
    loop = v_one_loop(obj, ctx)
    scene = bpy.context.scene
    last = scene.frame_end  # repeats frame 1: dropped
    for fc in fcurves(obj):
        points = fc.keyframe_points
        for kp in reversed(list(points)):
            if kp.co[0] > last - 0.5:
                points.remove(kp, fast=True)
        fc.update()
    scene.frame_end = last - 1
    heads = world_matrices(obj, [scene.frame_start])[0, :, :3, 3]
    factor = GAME_HEIGHT / float(np.ptp(heads[:, 2]) + 0.1)  # the head joint is 0.1 m below the top
    scale_rig(obj, factor)
    path = ctx["out"] / (ctx["stem"] + ".glb")
    gltf_round_trip(path)
    return {
        "kind": "gltf_open_loop",
        "exported": path.name,
        "world_scale": factor,
        "removed_travel_m": removed["removed_travel_m"],
        "source_frames": [loop["source_frames"][0], loop["source_frames"][1] - 1],
        "loop_frames": last - 1,
        "frame_map": {"scale": 1.0, "offset": 1.0 - loop["source_frames"][0]},
        "_obj": armature(),
    }


def v_gltf_actions(obj, ctx):
    """A game asset with several animations: the walk as 'Walk' beside an 'Idle' that stands
    in the walk's first pose, both on NLA tracks, through Blender's glTF exporter and
    importer (default options: every action exported, one active after the import)."""
    walk = obj.animation_data.action
    walk.name = "Walk"
    idle = bpy.data.actions.new("Idle")
    bpy.context.scene.frame_set(bpy.context.scene.frame_start)
    obj.animation_data.action = idle  # keyed with the pose left by the walk's first frame
    for frame in (1, 40):
        for pb in obj.pose.bones:
            rotation = (
                "rotation_quaternion" if pb.rotation_mode == "QUATERNION" else "rotation_euler"
            )
            pb.keyframe_insert(rotation, frame=frame)
        obj.pose.bones[HIPS].keyframe_insert("location", frame=frame)
    obj.animation_data.action = walk
    for action in (walk, idle):
        obj.animation_data.nla_tracks.new().strips.new(action.name, 1, action)
    path = ctx["out"] / (ctx["stem"] + ".glb")
    gltf_round_trip(path)
    return {
        "kind": "gltf_actions",
        "exported": path.name,
        "actions": sorted(a.name for a in bpy.data.actions),
        "walks": ["Walk"],
        "_obj": armature(),
    }


def v_gltf(obj, ctx):
    path = ctx["out"] / (ctx["stem"] + ".glb")
    gltf_round_trip(path)
    return {"kind": "gltf", "exported": path.name, "world_scale": 1.0, "_obj": armature()}


VARIANTS = {
    "in_place": v_in_place,
    "one_loop": v_one_loop,
    "scale_0.01": v_scale_001,
    "scale_100": v_scale_100,
    "obj_scale_0.01": v_obj_scale_001,
    "cm_obj_scale_0.01": v_cm_obj_scale_001,
    "laid_out": v_laid_out,
    "narrow_stance": v_narrow_stance,
    "fbx": v_fbx,
    "gltf": v_gltf,
    "in_place_mixamo_fbx": v_in_place_mixamo_fbx,
    "yup_cm_mixamo": v_yup_cm_mixamo,
    "in_place_yup_cm_mixamo": v_in_place_yup_cm_mixamo,
    "yup_cm_mixamo_fbx": v_yup_cm_mixamo_fbx,
}
# Variants of one sample each, made only when named with --only (they are the tests' own).
EXTRA_VARIANTS = {
    "turning_bvh": ("accad_turn_left_90", v_turning_bvh),
    "gltf_open_loop": ("accad_walk", v_gltf_open_loop),
    "gltf_actions": ("accad_walk", v_gltf_actions),
}


def enable_addons():
    for module, op in (("io_scene_fbx", "fbx"), ("io_scene_gltf2", "gltf")):
        if not hasattr(bpy.ops.export_scene, op):
            bpy.ops.preferences.addon_enable(module=module)


def wanted(only, sample, variant):
    return not only or any(n in (sample, variant, sample + "__" + variant) for n in only)


def main():
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    enable_addons()
    manifest_path = args.out / "variants.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    manifest.setdefault("variants", {})
    manifest["blender"] = bpy.app.version_string
    total = time.perf_counter()
    extra = {}
    for variant, (sample, _) in EXTRA_VARIANTS.items():
        if args.only and wanted(args.only, sample, variant):
            extra.setdefault(sample, []).append(variant)
    for sample in (*SAMPLES, *(s for s in extra if s not in SAMPLES)):
        todo = [v for v in VARIANTS if sample in SAMPLES and wanted(args.only, sample, v)]
        todo += extra.get(sample, [])
        if not todo:
            continue
        obj = open_sample(args.samples, sample)
        cycle = gait_cycle(obj)
        for variant in todo:
            t0 = time.perf_counter()
            stem = "%s__%s" % (sample, variant)
            obj = open_sample(args.samples, sample)
            source_action = obj.animation_data.action.name
            ctx = {"cycle": cycle, "out": args.out, "stem": stem, "mocap": args.mocap}
            source_start = bpy.context.scene.frame_start
            source_fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
            entry = {"world_scale": 1.0}
            make = VARIANTS.get(variant) or EXTRA_VARIANTS[variant][1]
            entry.update(make(obj, ctx))
            obj = entry.pop("_obj", obj)
            carrier_bone = entry.get("bone_prefix", "") + HIPS
            if HIPS not in obj.data.bones and carrier_bone not in obj.data.bones:
                raise RuntimeError("%s: no hips bone after the round trip" % stem)
            path = args.out / (stem + ".blend")
            save(path)
            entry.update(
                file=path.name,
                sample=sample + ".blend",
                variant=variant,
                source_action=source_action,
                expected_carrier="HIPS",
                expected_carrier_bone=carrier_bone,
                **describe(obj),
            )
            # Variant frame = scale * source frame + offset (importers map time by scene fps).
            rate = entry["scene_fps"] / source_fps
            entry.setdefault(
                "frame_map",
                {"scale": rate, "offset": entry["action_frame_range"][0] - rate * source_start},
            )
            if entry["kind"] == "one_loop":
                entry["frame_map"]["offset"] = 1 - entry["source_frames"][0]
            entry["seconds"] = round(time.perf_counter() - t0, 2)
            manifest["variants"][stem] = entry
            print(
                "%-42s %-16s action=%s slot=%s scale=%g %.1fs"
                % (
                    stem,
                    entry["kind"],
                    entry["action"],
                    entry["slot"],
                    entry["world_scale"],
                    entry["seconds"],
                )
            )
    manifest_path.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    print("wrote %s (%.1fs)" % (manifest_path, time.perf_counter() - total))


if __name__ == "__main__":
    main()
