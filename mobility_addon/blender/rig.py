"""Read an armature object and its assigned action into the core clip model."""

from __future__ import annotations

import re

import bpy
import numpy as np

from ..core.clip import Clip, Skeleton
from ..core.errors import MobilityError
from ..core.rotations import channels_to_matrix
from . import compat

_BONE_PATH = re.compile(r'^pose\.bones\["(.+)"\]\.(\w+)$')
_ROTATION_PROP = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
OBJECT_PROPS = (
    "location",
    "rotation_euler",
    "rotation_quaternion",
    "rotation_axis_angle",
    "scale",
)


def rotation_property(mode: str) -> str:
    return _ROTATION_PROP.get(mode, "rotation_euler")


def require_armature(obj):
    """The armature object to work on, or MobilityError naming what is wrong and the fix."""
    if obj is None or obj.type != "ARMATURE":
        raise MobilityError(
            "Select an armature object: the active object is %s"
            % ("none" if obj is None else "'%s' (%s)" % (obj.name, obj.type.lower()))
        )
    require_editable(obj, "armature object")
    require_editable(obj.data, "armature data")
    return obj


def require_editable(block, what: str) -> None:
    """MobilityError naming `block` when it cannot be changed here: linked from a library, or a
    library override that is not editable. An editable override is fine."""
    if block.library is not None:
        # advice that ends in a clip that works: the action, which gets the contact markers,
        # must be local too, and an override of the armature leaves it linked
        how = (
            "give the armature a local copy of it (Action Editor: the Duplicate button beside its "
            "name), or make the armature and its action local"
            if what == "action"
            else "make it local with its data and its action"
        )
        raise MobilityError(
            "the %s '%s' is linked from '%s'; %s (3D Viewport: select it, Object > Relations > "
            "Make Local... > Selected Objects and Data)"
            % (what, block.name, block.library.filepath, how)
        )
    override = block.override_library
    if override is not None and override.is_system_override:
        raise MobilityError(
            "the %s '%s' is a library override that is not editable; make it editable "
            "(Outliner: right-click > Library Override > Make Editable)" % (what, block.name)
        )


def _bone_order(bones) -> list:
    """Bones ordered parents first (the collection order is not guaranteed to be)."""
    ordered, seen = [], set()
    pending = list(bones)
    while pending:
        rest = []
        for b in pending:
            if b.parent is None or b.parent.name in seen:
                ordered.append(b)
                seen.add(b.name)
            else:
                rest.append(b)
        pending = rest
    return ordered


def read_skeleton(obj) -> Skeleton:
    bones = _bone_order(obj.data.bones)
    names = tuple(b.name for b in bones)
    index = {n: i for i, n in enumerate(names)}
    rest = np.array([np.array(b.matrix_local) for b in bones], dtype=float).reshape(-1, 4, 4)
    return Skeleton(
        names=names,
        parents=np.array([index[b.parent.name] if b.parent else -1 for b in bones], dtype=int),
        rest=rest,
        rotation_modes=tuple(obj.pose.bones[n].rotation_mode for n in names),
        connected=np.array([b.use_connect for b in bones], dtype=bool),
        lengths=np.array([b.length for b in bones], dtype=float),
    )


def check_inheritance(obj, bone_names) -> None:
    """FK models full inheritance only; name the bones (and their parents) that differ."""
    bad = set()
    for name in bone_names:
        bone = obj.data.bones[name]
        while bone is not None:
            if (
                bone.inherit_scale != "FULL"
                or not bone.use_inherit_rotation
                or not bone.use_local_location
            ):
                bad.add(bone.name)
            bone = bone.parent
    if bad:
        raise MobilityError(
            "bones %s do not inherit their parent's full transform (Bone properties > "
            "Relations: Inherit Rotation on, Inherit Scale Full, Local Location on)"
            % ", ".join(sorted(bad))
        )


def action_frames(action) -> np.ndarray:
    """Every frame the action's keys span (its manual frame range marks the cycle, not this)."""
    start, end = action.curve_frame_range
    start, end = round(start), round(end)
    return np.arange(start, end + 1, dtype=float)


def _sample(fc, frames) -> np.ndarray:
    evaluate = fc.evaluate
    return np.fromiter((evaluate(f) for f in frames), dtype=float, count=len(frames))


def read_clip(obj, action, slot, frames: np.ndarray | None = None, unkeyed=None) -> Clip:
    """An action sampled at `frames` (default: all its keyed frames).

    Channels without F-curves keep their current value, as Blender evaluates them, or the value
    in `unkeyed` ({(data path, index): value}): what they held before a result keyed them.
    """
    unkeyed = unkeyed or {}
    sk = read_skeleton(obj)
    frames = action_frames(action) if frames is None else np.asarray(frames, dtype=float)
    n, b = len(frames), len(sk.names)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base

    location = np.empty((n, b, 3))
    rotation = np.zeros((n, b, 4))
    scale = np.empty((n, b, 3))
    for i, name in enumerate(sk.names):
        pb = obj.pose.bones[name]
        base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(name)
        for prop, out in (("location", location), ("scale", scale)):
            out[:, i] = _current(pb, prop, base + prop, unkeyed)
        prop = rotation_property(pb.rotation_mode)
        values = _current(pb, prop, base + prop, unkeyed)
        rotation[:, i, : len(values)] = values
    channels = {"location": location, "scale": scale}
    object_channels = {}
    index = {nm: i for i, nm in enumerate(sk.names)}
    for fc in compat.fcurves(action, slot):
        m = _BONE_PATH.match(fc.data_path)
        if m:
            bone = index.get(bpy.utils.unescape_identifier(m.group(1)))
            prop = m.group(2)
            if bone is None:
                continue
            if prop in channels:
                channels[prop][:, bone, fc.array_index] = _sample(fc, frames)
            elif prop == rotation_property(sk.rotation_modes[bone]):
                rotation[:, bone, fc.array_index] = _sample(fc, frames)
        elif fc.data_path in OBJECT_PROPS:
            object_channels[(fc.data_path, fc.array_index)] = _sample(fc, frames)

    return Clip(
        name=action.name,
        skeleton=sk,
        frames=frames,
        fps=float(fps),
        location=location,
        rotation=rotation,
        scale=scale,
        object_matrix=object_matrices(obj, object_channels, n, unkeyed),
    )


def _current(owner, prop: str, data_path: str, unkeyed: dict) -> list:
    values = list(getattr(owner, prop))
    return [unkeyed.get((data_path, k), v) for k, v in enumerate(values)]


def object_matrices(obj, channels: dict, n: int, unkeyed=None) -> np.ndarray:
    """The object's world matrix per frame: constant, or composed from its animated channels
    (and the `unkeyed` values of the others)."""
    unkeyed = {k: v for k, v in (unkeyed or {}).items() if k[0] in OBJECT_PROPS}
    if not channels and not unkeyed:
        return np.broadcast_to(np.array(obj.matrix_world, dtype=float), (n, 4, 4)).copy()
    if (
        any(obj.delta_location)
        or any(obj.delta_rotation_euler)
        or tuple(obj.delta_scale) != (1.0, 1.0, 1.0)
        or tuple(obj.delta_rotation_quaternion) != (1.0, 0.0, 0.0, 0.0)
    ):
        raise MobilityError(
            "'%s' is animated and has delta transforms; apply or clear the deltas" % obj.name
        )
    if obj.constraints:
        raise MobilityError(
            "'%s' is animated and has object constraints; bake them first" % obj.name
        )
    mode = obj.rotation_mode
    rot_prop = rotation_property(mode)

    def channel(prop, count):
        current = _current(obj, prop, prop, unkeyed)
        return np.stack(
            [channels.get((prop, k), np.full(n, current[k])) for k in range(count)], axis=-1
        )

    rot = channel(rot_prop, 4 if rot_prop != "rotation_euler" else 3)
    if rot.shape[-1] == 3:
        rot = np.concatenate([rot, np.zeros((n, 1))], axis=-1)
    basis = np.zeros((n, 4, 4))
    basis[:, :3, :3] = channels_to_matrix(rot, mode) * channel("scale", 3)[:, None, :]
    basis[:, :3, 3] = channel("location", 3)
    basis[:, 3, 3] = 1.0
    parent = np.eye(4)
    if obj.parent is not None:
        parent = np.array(obj.parent.matrix_world) @ np.array(obj.matrix_parent_inverse)
    return parent @ basis
