"""Write results into a NEW action, in bulk: rewritten channels from arrays, every other channel
copied from the source (with its handles and interpolation). The source action is never touched.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.rotations import affine_inverse, decompose, matrix_to_channels
from . import compat, markers, rig
from .clipdigest import auto_handle_mask, fully_keyed
from .results import SOURCE_SLOT, prepare_result_action, results_of

# Custom property: "path|index" -> the value a channel the source leaves unkeyed held before
# any result keyed it (a result played leaves its values behind on those channels).
UNKEYED = "mobility_unkeyed"
log = logging.getLogger(__name__)
_KEY_ARRAYS = {"co": 2, "handle_left": 2, "handle_right": 2}
_KEY_ENUMS = ("interpolation", "handle_left_type", "handle_right_type", "easing")
_KEY_FLOATS = ("back", "amplitude", "period")


@functools.cache  # an RNA enum lookup costs as much as writing a curve's keys
def _enum_value(prop: str, identifier: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties[prop].enum_items[identifier].value


def unkeyed_values(obj, source) -> dict:
    """{(data path, index): value} the channels `source` leaves unkeyed held before any of our
    results for `obj` keyed them."""
    out = {}
    for result in results_of(source, obj):
        for key, value in result.get(UNKEYED, {}).items():
            path, index = key.rsplit("|", 1)
            out[(path, int(index))] = value
    return out


def _unkeyed_now(obj, bone_names, source_keyed: set) -> dict:
    """{(path, index): value} now, of the transform channels of the object and of `bone_names`
    that the source does not key; taken before a result is assigned, with the values an earlier
    result recorded taking precedence (they were taken before it played)."""
    owners = [(obj, "")] + [
        (obj.pose.bones[n], 'pose.bones["%s"].' % bpy.utils.escape_identifier(n))
        for n in bone_names
    ]
    out = {}
    for owner, base in owners:
        for prop in ("location", rig.rotation_property(owner.rotation_mode), "scale"):
            if fully_keyed(source_keyed, base + prop):
                continue
            for index, value in enumerate(getattr(owner, prop)):
                if (base + prop, index) not in source_keyed:
                    out[(base + prop, index)] = float(value)
    return out


def same_frames(frames):
    """The retiming of a result that keeps the source's timing."""
    return frames


def copy_fcurve(src, bag, frame_map=None):
    """Copy an F-curve into a channel bag; `frame_map` retimes key frames (and handles)."""
    dst = compat.copied_fcurve(bag, src) or _copied_in_bulk(src, bag)
    if frame_map is not None and frame_map is not same_frames:
        _retime_keys(dst, frame_map)
    return dst


def _retime_keys(fc, frame_map) -> None:
    """Key frames (and the handles a user placed) moved by `frame_map`; nothing written when
    it leaves them where they are."""
    points = fc.keyframe_points
    n = len(points)
    co = np.empty(2 * n, dtype=np.float32)
    points.foreach_get("co", co)
    frames = np.asarray(frame_map(co[0::2]), dtype=np.float32)
    if np.array_equal(frames, co[0::2]):
        return
    types = np.empty(2 * n, dtype=np.int32)
    points.foreach_get("handle_left_type", types[:n])
    points.foreach_get("handle_right_type", types[n:])
    props = ("co",) if auto_handle_mask()[types].all() else tuple(_KEY_ARRAYS)
    for prop in props:
        buf = co if prop == "co" else np.empty(2 * n, dtype=np.float32)
        if prop != "co":
            points.foreach_get(prop, buf)
        buf[0::2] = frames if prop == "co" else frame_map(buf[0::2])
        points.foreach_set(prop, buf)
    fc.update()  # sorts the keys and computes the automatic handles


def _copied_in_bulk(src, bag):
    """Copy an F-curve key arrays by key arrays (Blender 4.5 has no copy of its own)."""
    dst = compat.new_fcurve(
        bag, src.data_path, src.array_index, src.group.name if src.group else ""
    )
    n = len(src.keyframe_points)
    dst.keyframe_points.add(n)
    automatic = True  # every handle one that update() computes from the keys
    for prop in _KEY_ENUMS:
        buf = np.empty(n, dtype=np.int32)
        src.keyframe_points.foreach_get(prop, buf)
        dst.keyframe_points.foreach_set(prop, buf)
        if prop.startswith("handle"):
            automatic &= bool(auto_handle_mask()[buf].all())
    for prop, width in _KEY_ARRAYS.items():
        if automatic and prop != "co":
            continue  # reading and writing handles is the slow path
        buf = np.empty(n * width, dtype=np.float32)
        src.keyframe_points.foreach_get(prop, buf)
        dst.keyframe_points.foreach_set(prop, buf)
    for prop in _KEY_FLOATS:
        buf = np.empty(n, dtype=np.float32)
        src.keyframe_points.foreach_get(prop, buf)
        dst.keyframe_points.foreach_set(prop, buf)
    dst.extrapolation = src.extrapolation
    dst.auto_smoothing = src.auto_smoothing
    dst.update()  # sorts the keys and computes the automatic handles
    return dst


def write_fcurve(
    bag, data_path: str, index: int, frames: np.ndarray, values: np.ndarray, group: str = ""
):
    """A new F-curve with linear keys at `frames` (N,) holding `values` (N,)."""
    fc = compat.new_fcurve(bag, data_path, index, group)
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    fc.keyframe_points.foreach_set("co", co)
    fc.keyframe_points.foreach_set("interpolation", _linear(n))
    fc.update()
    return fc


@functools.lru_cache(maxsize=8)  # a bake writes every curve with the same number of keys
def _linear(n: int) -> np.ndarray:
    keys = np.full(n, _enum_value("interpolation", "LINEAR"), np.int32)
    keys.flags.writeable = False
    return keys


@dataclass(frozen=True)
class Motion:
    """What a bake writes: world matrices per output frame and where the feet were planted."""

    world: np.ndarray  # (T, B, 4, 4)
    object_matrix: np.ndarray  # (T, 4, 4)
    shortfall: np.ndarray  # (T, 2)
    frames: np.ndarray  # (T,) scene frames of the keys
    contacts: dict  # side -> contact intervals, indices into the T frames


def bake(obj, built, motion: Motion, kind: str, bones: list[int], retime=None):
    """A new action holding `bones` keyed from `motion` (rotation always, location where the
    source animates it or the motion moves it, scale where the source animates it) and, with
    `retime` (source frame -> result frame), every other source channel copied. `built` is the
    armature's controller with its source action and slot (analysis.BuiltController); on a
    control rig the rig's controls are keyed instead (``controls.bake_controls``)."""
    if getattr(built, "controls", None) is not None:
        from . import controls  # it builds on this module

        return controls.bake_controls(obj, built, motion, kind, retime)
    controller, source, source_slot = built.controller, built.action, built.slot
    clip, sk = controller.clip, controller.clip.skeleton
    channels = controller.bone_channels(motion.world, motion.object_matrix, bones)
    source_curves = compat.fcurves(source, source_slot)
    source_channels = [(fc.data_path, fc.array_index) for fc in source_curves]  # read once
    animated = {path for path, _ in source_channels}
    source_keyed = set(source_channels)
    unkeyed = {
        **_unkeyed_now(obj, [sk.names[b] for b in bones], source_keyed),
        **unkeyed_values(obj, source),
    }

    action, slot = prepare_result_action(obj, source, kind, source_slot)
    action[SOURCE_SLOT] = source_slot.identifier if source_slot else ""
    bag = compat.ensure_channelbag(action, slot)
    written = set()
    for b in bones:
        name = sk.names[b]
        base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(name)
        rot_prop = rig.rotation_property(obj.pose.bones[name].rotation_mode)
        values = {rot_prop: channels[b]["rotation"][:, : 3 if rot_prop == "rotation_euler" else 4]}
        location = channels[b]["location"]
        if not sk.connected[b] and (
            base + "location" in animated or np.abs(location - clip.location[0, b]).max() > 1e-6
        ):
            values["location"] = location
        if base + "scale" in animated:
            values["scale"] = channels[b]["scale"]
        for prop, arr in values.items():
            for k in range(arr.shape[1]):
                write_fcurve(bag, base + prop, k, motion.frames, arr[:, k], group=name)
                written.add((base + prop, k))
    if controller.analysis.carrier == "OBJECT":
        written |= _write_object_channels(obj, bag, motion.object_matrix, motion.frames)
    action[UNKEYED] = {"%s|%d" % k: v for k, v in unkeyed.items() if k in written}
    if retime is not None:
        # an open loop closed by analysis ends on its first frame again, past the source's keys
        closing = (
            controller.analysis.closed_loop and clip.frames[-1] == controller.analysis.frames[-1]
        )
        for fc, channel in zip(source_curves, source_channels):
            if channel not in written:
                copied = copy_fcurve(fc, bag, retime)
                if closing:
                    end = float(retime(clip.frames[-1]))
                    copied.keyframe_points.insert(
                        end, fc.evaluate(clip.frames[0]), options={"FAST"}
                    )
                    copied.update()
    markers.write_contacts(action, motion.contacts, np.round(motion.frames))
    markers.write_range(action, round(motion.frames[0]), round(motion.frames[-1]))
    show_frames(bpy.context.scene, motion.frames[0], motion.frames[-1])
    for k, chain in enumerate(controller.chains):  # per frame, for users and quality checks
        action["mobility_shortfall_" + chain.side] = motion.shortfall[:, k].tolist()
    return action


def _write_object_channels(obj, bag, object_matrix: np.ndarray, frames) -> set:
    parent = np.eye(4)
    if obj.parent is not None:
        parent = np.array(obj.parent.matrix_world) @ np.array(obj.matrix_parent_inverse)
    location, rotation, scale = decompose(affine_inverse(parent) @ object_matrix)
    rot_prop = rig.rotation_property(obj.rotation_mode)
    reference = np.zeros(4)
    current = list(getattr(obj, rot_prop))
    reference[: len(current)] = current
    rot = matrix_to_channels(rotation, obj.rotation_mode, reference)
    values = {
        "location": location,
        rot_prop: rot[:, : 3 if rot_prop == "rotation_euler" else 4],
        "scale": scale,
    }
    written = set()
    for prop, arr in values.items():
        for k in range(arr.shape[1]):
            write_fcurve(bag, prop, k, frames, arr[:, k], group="Object Transforms")
            written.add((prop, k))
    return written


def show_frames(scene, first: float, last: float) -> None:
    """Extend the scene's frame range to show frames first..last of a result (never shrunk:
    the user's range may hold more than this result). Done inside the operator that bakes, so
    it is part of that operator's undo step."""
    scene.frame_start = min(scene.frame_start, int(np.floor(first)))
    scene.frame_end = max(scene.frame_end, int(np.ceil(last)))
