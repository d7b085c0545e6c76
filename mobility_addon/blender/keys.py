"""Write results into a NEW action, in bulk: rewritten channels from arrays, every other channel
copied from the source (with its handles and interpolation). The source action is never touched.
"""

from __future__ import annotations

import bpy
import numpy as np

from . import compat

RESULT_TAG = "mobility_source_action"  # custom property: the action a result was made from
RESULT_KIND = "mobility_result"
_KEY_ARRAYS = {"co": 2, "handle_left": 2, "handle_right": 2}
_KEY_ENUMS = ("interpolation", "handle_left_type", "handle_right_type", "easing")
_KEY_FLOATS = ("back", "amplitude", "period")


def _enum_value(prop: str, identifier: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties[prop].enum_items[identifier].value


def source_of(action):
    """The user's source action behind `action` (itself unless it is one of our results)."""
    name = action.get(RESULT_TAG)
    return bpy.data.actions.get(name, action) if name else action


def result_name(source, kind: str) -> str:
    return "%s [%s]" % (source.name, kind)


def prepare_result_action(obj, source, kind: str):
    """The result action of `kind` for `source`: the previous one emptied, else a new one;
    assigned to `obj` with a slot. Returns (action, slot)."""
    name = result_name(source, kind)
    old = next(
        (
            a
            for a in bpy.data.actions
            if a.get(RESULT_TAG) == source.name and a.get(RESULT_KIND) == kind
        ),
        None,
    )
    if old is not None:
        bpy.data.actions.remove(old)
    action, slot = compat.new_action_for(obj, name)
    action[RESULT_TAG] = source.name
    action[RESULT_KIND] = kind
    action.use_fake_user = False
    return action, slot


def copy_fcurve(src, bag, frame_map=None):
    """Copy an F-curve into a channel bag in bulk; `frame_map` retimes key frames (and handles)."""
    dst = compat.new_fcurve(
        bag, src.data_path, src.array_index, src.group.name if src.group else ""
    )
    n = len(src.keyframe_points)
    dst.keyframe_points.add(n)
    for prop, width in _KEY_ARRAYS.items():
        buf = np.empty(n * width, dtype=np.float32)
        src.keyframe_points.foreach_get(prop, buf)
        if frame_map is not None:
            buf[0::2] = frame_map(buf[0::2])
        dst.keyframe_points.foreach_set(prop, buf)
    for prop in _KEY_ENUMS:
        buf = np.empty(n, dtype=np.int32)
        src.keyframe_points.foreach_get(prop, buf)
        dst.keyframe_points.foreach_set(prop, buf)
    for prop in _KEY_FLOATS:
        buf = np.empty(n, dtype=np.float32)
        src.keyframe_points.foreach_get(prop, buf)
        dst.keyframe_points.foreach_set(prop, buf)
    dst.extrapolation = src.extrapolation
    dst.update()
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
    fc.keyframe_points.foreach_set(
        "interpolation", np.full(n, _enum_value("interpolation", "LINEAR"), np.int32)
    )
    fc.update()
    return fc
