"""Digests of what an armature's clip is read from: its source action's keys, markers and frame
range, the rig's rest, current pose and object placement, the scene's frame rate. Equal digests
read the same clip, so what is built from it (a controller) can be kept and used again."""

from __future__ import annotations

import functools
import hashlib

import bpy
import numpy as np

from . import compat, rig

# key handles that follow from the keys' own positions (recalculated by Blender): reading the
# handles themselves is five times slower than the keys, so they are read only when another
# type holds them where the user put them
_AUTO_HANDLES = frozenset(("AUTO", "AUTO_CLAMPED", "VECTOR"))
# interpolations whose shape needs no easing or elastic settings
_PLAIN = frozenset(("CONSTANT", "LINEAR", "BEZIER"))
_FOUR = ("rotation_quaternion", "rotation_axis_angle")  # 4 channels, not 3


def _enum_mask(prop: str, chosen) -> np.ndarray:
    """A lookup by a key enum's value: True for the identifiers in `chosen`."""
    items = bpy.types.Keyframe.bl_rna.properties[prop].enum_items
    mask = np.zeros(max(item.value for item in items) + 1, dtype=bool)
    mask[[item.value for item in items if item.identifier in chosen]] = True
    return mask


@functools.cache
def _masks() -> dict:
    return {
        "bezier": _enum_mask("interpolation", {"BEZIER"}),
        "plain": _enum_mask("interpolation", _PLAIN),
        "auto": auto_handle_mask(),
    }


@functools.cache
def auto_handle_mask() -> np.ndarray:
    """By handle type value: True where ``FCurve.update`` computes the handles from the keys."""
    return _enum_mask("handle_left_type", _AUTO_HANDLES)


def _keys(points, prop: str, width: int, dtype) -> np.ndarray:
    buf = np.empty(width * len(points), dtype=dtype)
    points.foreach_get(prop, buf)
    return buf


def _update_fcurves(h, curves, masks: dict) -> list:
    """Every F-curve's keys into `h` (see ``_AUTO_HANDLES``), their positions and
    interpolations read into one buffer each and hashed at once; returns each curve's
    channel, key count, settings and modifiers."""
    points = [fc.keyframe_points for fc in curves]
    counts = np.array([len(p) for p in points], dtype=np.int64)
    ends = np.cumsum(counts)
    co = np.empty(2 * int(ends[-1]) if len(ends) else 0, dtype=np.float32)
    interpolation = np.empty(co.size // 2, dtype=np.int32)
    for keys, a, b in zip(points, ends - counts, ends):
        keys.foreach_get("co", co[2 * a : 2 * b])
        keys.foreach_get("interpolation", interpolation[a:b])
    h.update(co.tobytes())
    h.update(interpolation.astype(np.int8).tobytes())  # a few values: a quarter to hash
    for i in _curves_with(masks["bezier"][interpolation], counts):
        types = _keys(points[i], "handle_left_type", 1, np.int32)
        types = np.concatenate([types, _keys(points[i], "handle_right_type", 1, np.int32)])
        h.update(types.tobytes())
        if not masks["auto"][types].all():
            for prop in ("handle_left", "handle_right"):
                h.update(_keys(points[i], prop, 2, np.float32).tobytes())
    for i in _curves_with(~masks["plain"][interpolation], counts):
        h.update(_keys(points[i], "easing", 1, np.int32).tobytes())
        for prop in ("back", "amplitude", "period"):
            h.update(_keys(points[i], prop, 1, np.float32).tobytes())
    return [
        (fc.data_path, fc.array_index, int(n), fc.extrapolation, fc.auto_smoothing)
        + ((tuple(_rna_values(m) for m in fc.modifiers),) if len(fc.modifiers) else ())
        for fc, n in zip(curves, counts)
    ]


def _curves_with(flags: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Indices of the curves (of `counts` keys each, in order) holding a flagged key."""
    keyed = np.flatnonzero(counts)
    if not flags.any():
        return keyed[:0]
    starts = np.cumsum(counts)[keyed] - counts[keyed]
    return keyed[np.add.reduceat(flags.astype(np.int64), starts) > 0]


def _rna_values(struct) -> tuple:
    """The plain (number, text, enum, vector) properties of an RNA struct: an F-curve
    modifier's settings."""
    out = []
    for prop in struct.bl_rna.properties:
        if prop.identifier == "rna_type" or prop.type in {"POINTER", "COLLECTION"}:
            continue
        value = getattr(struct, prop.identifier)
        out.append((prop.identifier, tuple(value) if hasattr(value, "__len__") else value))
    return tuple(out)


def fully_keyed(keyed: set, path: str) -> bool:
    """Whether every channel of a transform property (by its data path) is in `keyed`: a
    source keys most, and their values then need not be read."""
    return all((path, k) in keyed for k in range(4 if path.endswith(_FOUR) else 3))


def _unkeyed_channels(owner, base: str, keyed: set, unkeyed: dict) -> list:
    """The values of `owner`'s transform channels the source leaves unkeyed, as the clip reads
    them (``rig.read_clip``): what an earlier result recorded, else the current value."""
    out = []
    for prop in ("location", rig.rotation_property(owner.rotation_mode), "scale"):
        if fully_keyed(keyed, base + prop):
            continue
        for k, value in enumerate(getattr(owner, prop)):
            if (base + prop, k) not in keyed:
                out.append(unkeyed.get((base + prop, k), value))
    return out


def _update_rig(h, obj, keyed: set, unkeyed: dict) -> None:
    """The rest skeleton, the channels the source leaves unkeyed, the constraints and drivers
    (what makes a control rig), and the object's placement, as the clip reads them."""
    bones = obj.data.bones
    rest = np.empty(16 * len(bones), dtype=np.float32)
    bones.foreach_get("matrix_local", rest)
    h.update(rest.tobytes())
    h.update(
        repr(
            [
                (b.name, b.parent.name if b.parent else "", b.use_connect, b.length)
                + (b.inherit_scale, b.use_inherit_rotation, b.use_local_location)
                for b in bones
            ]
        ).encode()
    )
    pose = [
        (
            pb.rotation_mode,
            [(c.type, c.enabled, c.influence) for c in pb.constraints],
            _unkeyed_channels(
                pb, 'pose.bones["%s"].' % bpy.utils.escape_identifier(pb.name), keyed, unkeyed
            ),
        )
        for pb in obj.pose.bones
    ]
    ad = obj.animation_data
    drivers = [(d.data_path, d.array_index) for d in ad.drivers] if ad else []
    h.update(repr((pose, drivers)).encode())
    animated = any(path in rig.OBJECT_PROPS for path, _ in keyed) or any(
        path in rig.OBJECT_PROPS for path, _ in unkeyed
    )
    if not animated:  # the object stays where it is (``rig.object_matrices``)
        h.update(np.array(obj.matrix_world, dtype=float).tobytes())
        return
    placement = [obj.rotation_mode, len(obj.constraints)]
    placement.append(_unkeyed_channels(obj, "", keyed, unkeyed))
    for prop in ("delta_location", "delta_rotation_euler", "delta_rotation_quaternion"):
        placement.append(tuple(getattr(obj, prop)))
    placement.append(tuple(obj.delta_scale))
    if obj.parent is not None:
        placement.append(tuple(map(tuple, obj.parent.matrix_world)))
        placement.append(tuple(map(tuple, obj.matrix_parent_inverse)))
    h.update(repr(placement).encode())


def clip_digest(obj, action, slot, unkeyed: dict, described=()) -> bytes:
    """A digest of everything the armature's clip is read from when `action` (its `slot`)
    plays: a changed key, marker, frame range, rest bone, unkeyed channel, placement or frame
    rate is another digest. `unkeyed`: what earlier results recorded of the channels the
    source leaves unkeyed (``keys.unkeyed_values``). `described`: what else the caller's
    result depends on (settings, the bone map), by its repr."""
    h = hashlib.sha256()
    masks = _masks()
    scene = bpy.context.scene
    h.update(
        repr(
            (
                obj.name,
                action.name,
                action.library.filepath if action.library else "",
                slot.identifier if slot is not None else "",
                scene.render.fps,
                scene.render.fps_base,
                [(m.name, m.frame) for m in action.pose_markers],
                action.use_frame_range,
                tuple(action.frame_range),
                {k: _plain(v) for k, v in action.items()},
                described,
            )
        ).encode()
    )
    channels = _update_fcurves(h, compat.fcurves(action, slot), masks)
    h.update(repr(channels).encode())
    _update_rig(h, obj, {channel[:2] for channel in channels}, unkeyed)
    return h.digest()


def _plain(value):
    """A custom property's value as plain Python (ID properties print as their address)."""
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if hasattr(value, "to_list"):
        return value.to_list()
    if isinstance(value, bpy.types.ID):
        return value.name
    return value
