"""Control rigs: read what the rig does, write what the animator edits.

A rig whose leg bones are driven by constraints (Rigify, or IK constraints on the shins with
free foot controls) is read through the depsgraph: its deform skeleton's evaluated world
matrices become a plain FK clip (each bone's basis taken relative to its nearest deform
ancestor), so contacts, phases, cycles and maps see what the character does. A result is keyed
on the controls the source action keys: each control that moves rigidly with one bone of that
skeleton on every source frame (the IK foot control with the foot, the torso with the hips, a
pole or IK chain root with the leg's plane, an FK control in FK) is carried with the bone's
new pose, and Blender turns those world poses into the control's own channels (visual keying,
as Bake Action does); every other channel (pivots, IK/FK switches, controls that follow no
bone) is copied from the source as the clip has it.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from itertools import pairwise

import bpy
import numpy as np
from mathutils import Matrix

from ..core.bonemap import (
    CONTROL_FOLLOWS,
    LEG_ROLES,
    SIDE_WORDS,
    SIDES,
    guess_bone_map,
    resolve_bone_map,
    resolve_controls,
    split_name,
    switch_path,
)
from ..core.clip import Clip, Skeleton, rest_offsets
from ..core.errors import MobilityError
from ..core.rotations import affine_inverse, decompose, matrix_to_channels
from ..core.size import REFERENCE_LEG, leg_length
from . import compat, keys, markers, results, rig

log = logging.getLogger(__name__)
# A control follows a bone when their relative pose never changes by more than this over the
# source frames (metres for a 0.9 m leg, and radians): the noise of the rig's own mechanism
# (Rigify's foot follows its control within 0.07 degrees); a bone the control only drives
# partly (a twist segment) differs by degrees.
RIGID_DISTANCE = 1e-3
RIGID_ANGLE = np.radians(0.25)
# A tweak control is keyed when it would turn its bone by more than this (degrees).
TWEAK_ANGLE = 0.05
# Legs as long as planned within this (metres for a 0.9 m leg, half the 1 mm promised)
# after at most CHAIN_PASSES refinements of a stretchy IK chain root's scale.
CHAIN_TOLERANCE = 5e-4
CHAIN_PASSES = 4
_TRANSFORMS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")


@dataclass(frozen=True)
class ControlRig:
    """How a control rig was read: its deform skeleton and which control follows which bone."""

    bones: tuple[str, ...]  # the deform skeleton (the clip's bones), real bone names
    legs: tuple  # per side (thigh, shin, foot) indices into `bones`
    # control name -> (anchor, offset (4, 4): anchor^-1 @ control); an anchor indexes `bones`,
    # then the legs' planes (``anchors``)
    followers: dict
    copied: tuple[str, ...]  # keyed controls that follow no bone: their keys are copied
    spans: tuple  # per side the rest distances hip-knee and knee-ankle (metres)
    # unkeyed tweak controls of the leg bones: name -> (bone index, offset), keyed (rotation
    # only) where the plan turns their bone in a way the other controls cannot
    tweaks: dict
    # (control, leg index) of the legs' IK chain roots that are controls: their scale sets the
    # chain's length (a follower's target is scaled, another control gets scale keys)
    roots: tuple
    notes: tuple[str, ...] = ()  # what the user should know (a foot control left unplanted)

    def anchors(self, world: np.ndarray) -> np.ndarray:
        """(..., B + 6, 4, 4): the bones' world matrices (..., B, 4, 4), then per leg three
        frames in its plane, at the hip along the thigh and at the knee along the shin (X
        across the plane, scaled as the segment is from its rest length: an IK chain's root
        keeps its place in the leg's plane whatever the deform bones' twist, and is squashed
        or stretched as the chain is) and the knee's direction frame."""
        frames = []
        for (thigh, shin, foot), spans in zip(self.legs, self.spans, strict=True):
            hip, knee, ankle = (world[..., b, :3, 3] for b in (thigh, shin, foot))
            normal = np.cross(knee - hip, ankle - knee)
            straight = np.linalg.norm(normal, axis=-1, keepdims=True) < 1e-9
            normal = np.where(straight, world[..., shin, :3, 0], normal)  # the shin's own X
            for origin, tip, span in ((hip, knee, spans[0]), (knee, ankle, spans[1])):
                y = _unit(tip - origin)
                x = _unit(np.cross(y, normal))
                length = np.linalg.norm(tip - origin, axis=-1)[..., None] / span
                m = np.zeros(world.shape[:-3] + (4, 4))
                m[..., :3, 0], m[..., :3, 1] = x * length, y * length
                m[..., :3, 2] = np.cross(x, y) * length
                m[..., :3, 3], m[..., 3, 3] = origin, 1.0
                frames.append(m)
            # at the knee, Y the way it points off the hip-ankle line (Z across the plane):
            # a pole kept at its average place here keeps the knee's plane
            along = _unit(ankle - hip)
            off = knee - hip - np.sum((knee - hip) * along, axis=-1)[..., None] * along
            out = _unit(np.where(straight, np.cross(_unit(normal), along), off))
            m = np.zeros(world.shape[:-3] + (4, 4))
            m[..., :3, 0], m[..., :3, 1] = np.cross(out, _unit(normal)), out
            m[..., :3, 2] = _unit(normal)
            m[..., :3, 3], m[..., 3, 3] = knee, 1.0
            frames.append(m)
        return np.concatenate([world, np.stack(frames, axis=-3)], axis=-3)

    def pole_anchor(self, side: int) -> int:
        """The anchor index of a leg's knee direction frame (``anchors``)."""
        return len(self.bones) + 3 * side + 2

    def describe(self) -> str:
        return "control rig: %d controls follow the deform bones (%s)%s" % (
            len(self.followers),
            ", ".join(sorted(self.followers)),
            "; keys copied for " + ", ".join(self.copied) if self.copied else "",
        )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _driven(obj, names) -> bool:
    """Whether any of `names` (or their parents) is moved by a constraint or a driver."""
    driven_paths = set()
    if obj.animation_data is not None:
        driven_paths = {d.data_path for d in obj.animation_data.drivers}
    for name in names:
        bone = obj.data.bones.get(name)
        while bone is not None:
            pb = obj.pose.bones[bone.name]
            if any(c.enabled and c.influence > 0 for c in pb.constraints):
                return True
            base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(bone.name)
            if any(p.startswith(base) and p[len(base) :] in _TRANSFORMS for p in driven_paths):
                return True
            bone = bone.parent
    return False


def is_control_rig(obj) -> bool:
    """True when the bones the legs would be read from are driven by constraints or drivers."""
    guess = guess_bone_map(rig.read_skeleton(obj))
    user = obj.mobility.bone_map.as_dict()
    names = [user.get(r) or guess.get(r) for r in ("hips", *legs_roles())]
    return _driven(obj, [n for n in names if n and n in obj.data.bones])


def legs_roles() -> tuple[str, ...]:
    return tuple("%s_%s" % (r, s) for s in SIDES for r in LEG_ROLES)


def _deform_set(obj, user_map: dict) -> set:
    """The deform bones, the bones the user mapped, and the top bone above them (a root)."""
    keep = {b.name for b in obj.data.bones if b.use_deform}
    keep |= {n for n in user_map.values() if n in obj.data.bones}
    if not keep:
        raise MobilityError(
            "'%s' has no deform bones; map the leg bones in the Bone Map or turn on Deform for "
            "the bones the mesh follows (Bone properties > Deform)" % obj.name
        )
    for name in list(keep):
        top = obj.data.bones[name]
        while top.parent is not None:
            top = top.parent
        keep.add(top.name)
    return keep


def _virtual_parent(obj, name: str, keep: set) -> str | None:
    """The nearest kept ancestor; an ORG-/MCH- ancestor stands for its DEF- twin (Rigify)."""
    bone = obj.data.bones[name].parent
    while bone is not None:
        if bone.name in keep:
            return bone.name
        prefix, _, _, _ = split_name(bone.name)
        if prefix in ("ORG", "MCH"):
            twin = "DEF" + bone.name[3:]
            if twin in keep and twin != name and not _is_below(obj, twin, name):
                return twin
        bone = bone.parent
    return None


def _is_below(obj, name: str, ancestor: str) -> bool:
    bone = obj.data.bones[name].parent
    while bone is not None:
        if bone.name == ancestor:
            return True
        bone = bone.parent
    return False


def _skeleton(obj, parents: dict) -> Skeleton:
    order, placed = [], set()
    pending = sorted(parents, key=lambda n: list(obj.data.bones.keys()).index(n))
    while pending:
        rest = [n for n in pending if parents[n] is not None and parents[n] not in placed]
        for n in pending:
            if n not in rest:
                order.append(n)
                placed.add(n)
        if len(rest) == len(pending):
            raise MobilityError("the deform bones of '%s' loop through their parents" % obj.name)
        pending = rest
    index = {n: i for i, n in enumerate(order)}
    bones = [obj.data.bones[n] for n in order]
    return Skeleton(
        names=tuple(order),
        parents=np.array([index[parents[n]] if parents[n] else -1 for n in order], dtype=int),
        rest=np.array([np.array(b.matrix_local) for b in bones], dtype=float).reshape(-1, 4, 4),
        rotation_modes=("QUATERNION",) * len(order),
        lengths=np.array([b.length for b in bones], dtype=float),
    )


def deform_skeleton(obj, user_map: dict) -> Skeleton:
    """The deform bones as an FK skeleton, without the twist segments inside the legs' bones
    (a thigh's ``.001`` between the thigh and the shin): the leg IK moves thigh, shin and foot."""
    keep = _deform_set(obj, user_map)
    parents = {n: _virtual_parent(obj, n, keep) for n in keep}
    sk = _skeleton(obj, parents)
    mapped = {**guess_bone_map(sk), **{r: b for r, b in user_map.items() if b in keep}}
    inside = set()
    for side in SIDES:
        chain = [mapped.get("%s_%s" % (r, side)) for r in LEG_ROLES[:3]]
        if not all(chain):
            continue
        for upper, lower in pairwise(chain):
            bone = obj.data.bones[lower].parent
            while bone is not None and bone.name != upper:
                inside.add(bone.name)
                bone = bone.parent
    inside -= set(mapped.values())
    if not inside:
        return sk
    keep -= inside
    parents = {n: _virtual_parent(obj, n, keep) for n in keep}
    return _skeleton(obj, parents)


_READS: dict = {}  # digest -> (world, object matrix): the last reads of control rigs
_READS_KEPT = 4


def _digest(obj, action, slot, frames, names) -> str:
    """What the evaluated pose depends on: the keys, the rig's rest, constraints, IK settings
    and custom properties, the object's placement, the frames and bones asked for."""
    h = hashlib.sha1()
    h.update(repr((obj.name, action.name, slot.identifier if slot else "", tuple(names))).encode())
    h.update(np.asarray(frames, dtype=float).tobytes())
    h.update(np.array(obj.matrix_world, dtype=float).tobytes())
    for fc in compat.fcurves(action, slot):
        n = len(fc.keyframe_points)
        buf = np.empty(6 * n, dtype=np.float32)
        for k, prop in enumerate(("co", "handle_left", "handle_right")):
            part = np.empty(2 * n, dtype=np.float32)
            fc.keyframe_points.foreach_get(prop, part)
            buf[2 * n * k : 2 * n * (k + 1)] = part
        h.update(repr((fc.data_path, fc.array_index, fc.extrapolation)).encode())
        h.update(buf.tobytes())
    rest = np.empty(16 * len(obj.data.bones), dtype=np.float32)
    obj.data.bones.foreach_get("matrix_local", rest)
    h.update(rest.tobytes())
    for pb in obj.pose.bones:
        h.update(repr((pb.ik_stretch, pb.lock_ik_x, pb.lock_ik_y, pb.lock_ik_z)).encode())
        for c in pb.constraints:
            h.update(repr((c.type, c.enabled, c.influence, getattr(c, "subtarget", ""))).encode())
        for key, value in pb.items():
            if isinstance(value, (int, float, str)):
                h.update(repr((key, value)).encode())
    return h.hexdigest()


def _cached_world(obj, action, slot, frames, names) -> tuple[np.ndarray, np.ndarray]:
    key = _digest(obj, action, slot, frames, names)
    if key not in _READS:
        while len(_READS) >= _READS_KEPT:
            _READS.pop(next(iter(_READS)))
        _READS[key] = evaluated_world(obj, action, slot, frames, names)
    return _READS[key]


def evaluated_world(obj, action, slot, frames, names) -> tuple[np.ndarray, np.ndarray]:
    """(bones' world matrices (F, B, 4, 4), the object's (F, 4, 4)) with `action` playing, as
    the depsgraph evaluates them; the object's assignment and the scene frame are restored."""
    scene = bpy.context.scene
    ad = obj.animation_data or obj.animation_data_create()
    before = ad.action, ad.action_slot, scene.frame_current
    pose = np.empty((len(frames), len(names), 4, 4))
    object_matrix = np.empty((len(frames), 4, 4))
    # every bone at once (Blender's float32 matrices, column by column), then those asked for
    index = [obj.pose.bones.find(n) for n in names]
    every = np.empty(16 * len(obj.pose.bones), dtype=np.float32)
    try:
        compat.assign(obj, action, slot)
        for k, f in enumerate(frames):
            scene.frame_set(int(f), subframe=float(f) % 1.0)
            object_matrix[k] = np.array(obj.matrix_world)
            obj.pose.bones.foreach_get("matrix", every)
            pose[k] = every.reshape(-1, 4, 4)[index].transpose(0, 2, 1)
    finally:
        compat.assign(obj, before[0], before[1])
        scene.frame_set(before[2])
    return object_matrix[:, None] @ pose, object_matrix


def _keyed_controls(obj, action, slot) -> list[str]:
    """Bones whose transforms the source keys: the controls (deform bones too, when keyed)."""
    out = []
    for fc in compat.fcurves(action, slot):
        m = rig._BONE_PATH.match(fc.data_path)
        if m and m.group(2) in _TRANSFORMS:
            name = bpy.utils.unescape_identifier(m.group(1))
            if name in obj.data.bones and name not in out:
                out.append(name)
    return out


def _ik_poles(obj, shell: ControlRig, sk: Skeleton) -> dict:
    """{pole bone: anchor} of the IK constraints that move each leg's bones (their pole
    targets), on the leg's knee direction frame."""
    out = {}
    for k, (thigh, shin, foot) in enumerate(shell.legs):
        for name in _drivers_of(obj, {sk.names[b] for b in (thigh, shin, foot)}):
            for c in obj.pose.bones[name].constraints:
                pole = getattr(c, "pole_subtarget", "") if c.type == "IK" else ""
                if pole and c.pole_target == obj and pole in obj.pose.bones:
                    out[pole] = shell.pole_anchor(k)
    return out


def _chain_roots(obj, shell: ControlRig, sk: Skeleton) -> dict:
    """{top bone of an IK chain that moves a leg: the leg's index}."""
    out = {}
    for k, leg in enumerate(shell.legs):
        for name in _drivers_of(obj, {sk.names[b] for b in leg}):
            for c in obj.pose.bones[name].constraints:
                if c.type != "IK" or not c.enabled or c.influence == 0:
                    continue
                bone, count = obj.pose.bones[name], c.chain_count or len(obj.pose.bones)
                while bone.parent is not None and count > 1:
                    bone, count = bone.parent, count - 1
                out[bone.name] = k
    return out


def _tweak(obj, name: str, keyed) -> str | None:
    """The control a deform bone copies its transform from (Rigify's tweaks: DEF-thigh.L copies
    thigh_tweak.L), when the source does not key it and it is no mechanism bone."""
    for c in obj.pose.bones[name].constraints:
        if c.type == "COPY_TRANSFORMS" and c.enabled and c.influence > 0 and c.target == obj:
            bone = c.subtarget
            if bone in obj.pose.bones and not split_name(bone)[0] and bone not in keyed:
                return bone
            return None
    return None


def _switch_value(obj, action, slot, path: str | None, frames) -> float:
    """The IK/FK switch (`bone["property"]`) over the clip: its keys' mean, else its value;
    0 (IK) when there is none."""
    found = switch_path(path or "")
    if found is None or found[0] not in obj.pose.bones:
        return 0.0
    bone, prop = found
    data_path = 'pose.bones["%s"]["%s"]' % (bpy.utils.escape_identifier(bone), prop)
    for fc in compat.fcurves(action, slot):
        if fc.data_path == data_path:
            return float(np.mean([fc.evaluate(f) for f in frames]))
    value = obj.pose.bones[bone].get(prop, 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def _rotation_angle(r: np.ndarray) -> np.ndarray:
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _follow(world: np.ndarray, inverse: np.ndarray, control: np.ndarray, size: float, prefer=None):
    """(anchor index, mean offset) of the anchor (of `world`, (F, A, 4, 4), whose inverses are
    `inverse`) that `control` (F, 4, 4) moves rigidly with, or None; `prefer` (an anchor
    index) when it is one of them. Failing that, an anchor it keeps its place and direction
    (Y axis) on, turning about it (an FK thigh control, its twist free under Rigify's own
    twist of the deform thigh): carried at its average twist, its children keyed as they
    are planned."""
    offset = inverse @ control[:, None]  # (F, A, 4, 4)
    mean = offset.mean(axis=0)
    u, _, vt = np.linalg.svd(mean[:, :3, :3])
    mean[:, :3, :3] = u @ vt * np.linalg.norm(mean[:, :3, :3], axis=-2)[:, None, :]
    carried = world @ mean  # (F, B, 4, 4) the control as its offset from each bone
    distance = np.linalg.norm(carried[..., :3, 3] - control[:, None, :3, 3], axis=-1).max(axis=0)
    _, r_carried, _ = decompose(carried)
    _, r_control, _ = decompose(control)
    angle = _rotation_angle(np.swapaxes(r_carried, -1, -2) @ r_control[:, None]).max(axis=0)
    fits = (distance < RIGID_DISTANCE * size) & (angle < RIGID_ANGLE)
    if not fits.any():
        along = np.einsum("fai,fi->fa", r_carried[..., :, 1], r_control[:, :, 1])
        fits = (distance < RIGID_DISTANCE * size) & (along.min(axis=0) > np.cos(RIGID_ANGLE))
    if not fits.any():
        return None
    # the nearest of those it follows: the foot control the foot, not the toe it also carries
    near = np.linalg.norm(world[..., :3, 3] - control[:, None, :3, 3], axis=-1).mean(axis=0)
    best = int(np.argmin(np.where(fits, near, np.inf)))
    if prefer is not None and fits[prefer]:
        best = prefer
    return best, mean[best]


def _uniform_scale(world: np.ndarray) -> np.ndarray:
    """World matrices (..., 4, 4) with each scale made uniform (its geometric mean): an FK
    skeleton passes a parent's non-uniform scale on to its children as shear, which no bone
    of the rig has (Rigify's Stretch To keeps the volume, X and Z up 1.7 % as Y shrinks; its
    children are placed in world space, unsheared)."""
    location, rotation, scale = decompose(world)
    out = world.copy()
    size = np.cbrt(np.prod(np.abs(scale), axis=-1))[..., None, None]
    out[..., :3, :3] = rotation * size
    out[..., :3, 3] = location
    return out


def read_clip(obj, action, slot, frames, user_map: dict) -> tuple[Clip, dict, ControlRig]:
    """The deform skeleton's evaluated motion as an FK clip, its bone map (`user_map`
    completed by the guess) and which controls follow it."""
    sk = deform_skeleton(obj, user_map)
    controls = _keyed_controls(obj, action, slot)
    tweak_of = {n: t for n in sk.names if (t := _tweak(obj, n, controls))}
    extra = [c for c in controls if c not in sk.names] + list(tweak_of.values())
    world, object_matrix = _cached_world(obj, action, slot, frames, list(sk.names) + extra)
    index = {n: i for i, n in enumerate(sk.names)}
    bone_world = _uniform_scale(world[:, : len(sk.names)])
    control_world = {c: world[:, len(sk.names) + k] for k, c in enumerate(extra)} | {
        c: bone_world[:, index[c]] for c in controls if c in index
    }
    parent = np.where(sk.parents[None, :, None, None] >= 0, bone_world[:, sk.parents], 0.0)
    parent[:, sk.parents < 0] = object_matrix[:, None]
    basis = affine_inverse(rest_offsets(sk)) @ affine_inverse(parent) @ bone_world
    location, rotation, scale = decompose(basis)
    quaternion = np.stack(
        [matrix_to_channels(rotation[:, b], "QUATERNION") for b in range(len(sk.names))], axis=1
    )
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    clip = Clip(
        name=action.name,
        skeleton=sk,
        frames=np.asarray(frames, dtype=float),
        fps=float(fps),
        location=location,
        rotation=quaternion,
        scale=scale,
        object_matrix=object_matrix,
    )
    bone_map = resolve_bone_map(sk, bone_world, obj.name, user_map)
    legs = tuple(tuple(sk.index(bone_map["%s_%s" % (r, s)]) for r in LEG_ROLES[:3]) for s in SIDES)
    heads = sk.rest[:, :3, 3]
    spans = tuple(
        tuple(float(np.linalg.norm(heads[b] - heads[a])) for a, b in pairwise(leg)) for leg in legs
    )
    shell = ControlRig(sk.names, legs, {}, (), spans, {}, ())
    anchors = shell.anchors(bone_world)
    size = leg_length(bone_world, sk, bone_map) / REFERENCE_LEG
    mapped = resolve_controls(obj.data.bones.keys(), obj.mobility.bone_map.controls_dict())
    prefer = {
        mapped[role]: sk.index(bone_map[follows])
        for role, follows in CONTROL_FOLLOWS.items()
        if role in mapped and not role.startswith("pole")
    }
    # A pole only sets the knee's plane: kept at its average place off the knee, in the plane.
    poles = {mapped["pole_" + s]: shell.pole_anchor(k) for k, s in enumerate(SIDES) if
             "pole_" + s in mapped} | _ik_poles(obj, shell, sk)  # fmt: skip
    inverse = affine_inverse(anchors)
    followers, copied = {}, []
    for c in controls:
        if c in poles:
            offset = (inverse[:, poles[c]] @ control_world[c]).mean(axis=0)
            offset[:3, :3] = decompose(offset)[1]
            followers[c] = (poles[c], offset)
            continue
        found = _follow(anchors, inverse, control_world[c], size, prefer.get(c))
        if found is None:
            copied.append(c)
        else:
            followers[c] = found
    tweaks = {}
    for side in SIDES:
        for role in LEG_ROLES:
            name = bone_map.get("%s_%s" % (role, side))
            if name in tweak_of:
                b = sk.index(name)
                found = _follow(
                    bone_world[:, [b]], inverse[:, [b]], control_world[tweak_of[name]], size
                )
                if found is not None:
                    tweaks[tweak_of[name]] = (b, found[1])
    notes, in_fk = [], []
    for k, side in enumerate(SIDES):
        fk = _switch_value(obj, action, slot, mapped.get("ik_switch_" + side), frames) >= 0.5
        in_fk += [k] if fk else []
        foot = mapped.get("foot_ik_" + side)
        planted = any(a == sk.index(bone_map["foot_" + side]) for a, _ in followers.values())
        if not fk and foot in copied and not planted:
            notes.append(
                "the IK foot control %s does not move with %s on every frame (a pivot or "
                "parent of it is keyed): its keys are copied and the %s foot is not planted; "
                "bake the pivots into the foot control or map the control that carries the "
                "foot (Bone Map > Control rig)" % (foot, bone_map["foot_" + side], SIDE_WORDS[side])
            )
    roots = tuple(
        (n, k)
        for n, k in sorted(_chain_roots(obj, shell, sk).items())
        if k not in in_fk and (n in followers or (not split_name(n)[0] and n not in copied))
    )
    return (
        clip,
        bone_map,
        ControlRig(sk.names, legs, followers, tuple(copied), spans, tweaks, roots, tuple(notes)),
    )


def bake_controls(obj, built, motion, kind: str, retime=None):
    """A new action with the controls that follow the deform skeleton keyed to carry `motion`
    (T, B, 4, 4 of the deform skeleton), every other source channel copied (retimed)."""
    if obj.mobility.write_deform:
        return bake_deform(obj, built, motion, kind)
    controls: ControlRig = built.controls
    source, source_slot = built.action, built.slot
    controller = built.controller
    action, slot = results.prepare_result_action(obj, source, kind, source_slot)
    action[results.SOURCE_SLOT] = source_slot.identifier if source_slot else ""
    bag = compat.ensure_channelbag(action, slot)
    names = list(controls.followers)
    written = set()
    for name in names:
        base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(name)
        pb = obj.pose.bones[name]
        for prop in ("location", rig.rotation_property(pb.rotation_mode), "scale"):
            written |= {(base + prop, k) for k in range(len(getattr(pb, prop)))}
    for fc in compat.fcurves(source, source_slot):
        if (fc.data_path, fc.array_index) not in written:
            keys.copy_fcurve(fc, bag, retime)
    want = controls.anchors(motion.world)
    target = {n: want[:, a] @ offset for n, (a, offset) in controls.followers.items()}
    target |= {n: motion.world[:, b] @ offset for n, (b, offset) in controls.tweaks.items()}
    frames = np.asarray(motion.frames, dtype=float)
    local = _visual_locals(obj, action, slot, frames, target)
    _write_locals(obj, bag, frames, {n: local[n] for n in controls.followers})
    tweaks = [n for n in controls.tweaks if _turns(obj.pose.bones[n], local[n])]
    _write_locals(obj, bag, frames, {n: local[n] for n in tweaks}, only="rotation")
    tolerance = controller.analysis.size_factor
    legs = [b for leg in controls.legs for b in leg]
    world = None
    if controls.roots and _stretchy(obj, controls, range(len(controls.legs))):
        world = _fit_chains(
            obj, action, slot, bag, controls, motion, target, tweaks, CHAIN_TOLERANCE * tolerance
        )
    # How far Blender's pose of the result lands from the motion's: a stretchy IK chain whose
    # root is no control squashes the leg its own way; users are told.
    if world is None:
        world, _ = evaluated_world(obj, action, slot, frames, [controls.bones[b] for b in legs])
    distance, angle = _miss(world, motion.world[:, legs])
    action["mobility_control_miss"] = [distance, angle]
    if distance > RIGID_DISTANCE * tolerance or angle > 1.0:
        log.warning(
            "'%s' on the controls of '%s' lands up to %.1f mm and %.1f deg from the planned "
            "pose (%s)",
            action.name,
            obj.name,
            1000 * distance,
            angle,
            stretchy_note(obj, controls),
        )
    markers.write_contacts(action, motion.contacts, np.round(motion.frames))
    markers.write_range(action, round(motion.frames[0]), round(motion.frames[-1]))
    keys.show_frames(bpy.context.scene, motion.frames[0], motion.frames[-1])
    for k, chain in enumerate(controller.chains):
        action["mobility_shortfall_" + chain.side] = motion.shortfall[:, k].tolist()
    return action


def _turns(pb, local: np.ndarray) -> bool:
    """Whether the local matrices (T, 4, 4) turn the bone from its current pose by more than
    TWEAK_ANGLE on some frame."""
    _, now, _ = decompose(np.array(pb.matrix_basis))
    _, rotation, _ = decompose(local)
    angle = _rotation_angle(np.swapaxes(rotation, -1, -2) @ now)
    return bool(np.degrees(angle).max() > TWEAK_ANGLE)


def _fit_chains(obj, action, slot, bag, controls, motion, target: dict, tweaks, tolerance):
    """Blender's IK solver with IK Stretch on squashes a chain its own way, more or less as the
    leg bends (about 3 % on Rigify's legs, IK Stretch 0.1): each chain root's scale is refined
    (a secant step per frame on the hip-knee-ankle length, every frame in one pass) until the
    legs are as long as planned, the `tweaks` keyed anew each pass (they ride on the chain).
    Returns the legs' world matrices (T, 3 per leg, 4, 4) as keyed, or None when the last
    pass changed them."""
    frames = np.asarray(motion.frames, dtype=float)
    chains = [b for leg in controls.legs for b in leg]

    def lengths(world):  # (T, legs): hip to knee plus knee to ankle
        joints = world.reshape(len(world), len(controls.legs), 3, 4, 4)[..., :3, 3]
        return np.linalg.norm(np.diff(joints, axis=2), axis=-1).sum(axis=-1)

    wanted = lengths(motion.world[:, chains])
    tried = {name: ([np.ones(len(frames))], []) for name, _ in controls.roots}
    for _ in range(CHAIN_PASSES):
        world, _ = evaluated_world(obj, action, slot, frames, [controls.bones[b] for b in chains])
        have = lengths(world)
        if np.abs(have - wanted).max() <= tolerance:
            return world
        scaled = {}
        for name, leg in controls.roots:
            scales, got = tried[name]
            got.append(have[:, leg])
            step = scales[-1] * wanted[:, leg] / got[-1]
            if len(got) > 1:  # the secant through the last two tries, where they differ
                ds, dg = scales[-1] - scales[-2], got[-1] - got[-2]
                fine = np.abs(dg) > 1e-9 * tolerance
                secant = scales[-1] + (wanted[:, leg] - got[-1]) * ds / np.where(fine, dg, 1.0)
                step = np.where(fine, secant, step)
            scales.append(np.clip(step, 0.5, 2.0))
            if name in target:
                scaled[name] = target[name].copy()
                scaled[name][:, :3, :3] *= scales[-1][:, None, None]
            else:  # a chain root the solver turns (a pole leg's): keyed in scale only
                basis = np.array(obj.pose.bones[name].matrix_basis) * np.ones((len(frames), 1, 1))
                basis[:, :3, :3] *= scales[-1][:, None, None]
                _write_locals(obj, bag, frames, {name: basis}, only="scale")
        local = _visual_locals(obj, action, slot, frames, scaled | {n: target[n] for n in tweaks})
        _write_locals(obj, bag, frames, {n: local[n] for n in scaled})
        _write_locals(obj, bag, frames, {n: local[n] for n in tweaks}, only="rotation")
    return None


def _miss(world: np.ndarray, wanted: np.ndarray) -> tuple[float, float]:
    """(metres, degrees): the farthest any bone of `world` lies from `wanted` (T, B, 4, 4)."""
    distance = np.linalg.norm(world[..., :3, 3] - wanted[..., :3, 3], axis=-1).max()
    _, r_world, _ = decompose(world)
    _, r_wanted, _ = decompose(wanted)
    angle = _rotation_angle(np.swapaxes(r_world, -1, -2) @ r_wanted).max()
    return float(distance), float(np.degrees(angle))


def stretchy_chains(obj, controls: ControlRig) -> list[str]:
    """The bones of IK chains with IK Stretch on that move the legs whose chain root is no
    control (``_fit_chains`` cannot make up for the solver's squash there)."""
    fitted = {leg for _, leg in controls.roots}
    return _stretchy(obj, controls, [k for k in range(len(controls.legs)) if k not in fitted])


def _stretchy(obj, controls: ControlRig, legs) -> list[str]:
    """The bones of IK chains with IK Stretch on that move the legs `legs` (indices)."""
    stretchy = set()
    for pb in obj.pose.bones:
        for c in pb.constraints:
            if c.type != "IK" or not c.enabled or c.influence == 0 or not c.use_stretch:
                continue
            bone, count = pb, c.chain_count or len(obj.pose.bones)
            while bone is not None and count > 0:
                if bone.ik_stretch > 0:
                    stretchy.add(bone.name)
                bone, count = bone.parent, count - 1
    if not stretchy:
        return []
    names = {controls.bones[b] for k in legs for b in controls.legs[k]}
    return sorted(stretchy & _drivers_of(obj, names))


def _drivers_of(obj, names: set) -> set:
    """`names` and every bone their pose depends on: parents and constraint targets, through."""
    seen, pending = set(), list(names)
    while pending:
        name = pending.pop()
        if name in seen or name not in obj.pose.bones:
            continue
        seen.add(name)
        pb = obj.pose.bones[name]
        if pb.parent is not None:
            pending.append(pb.parent.name)
        for c in pb.constraints:
            for attr in ("subtarget", "pole_subtarget"):
                if getattr(c, attr, ""):
                    pending.append(getattr(c, attr))
            for t in getattr(c, "targets", ()):
                if t.subtarget:
                    pending.append(t.subtarget)
    return seen


def stretchy_note(obj, controls: ControlRig) -> str:
    names = stretchy_chains(obj, controls)
    if not names:
        return "the rig's constraints place the legs their own way"
    return (
        "IK Stretch is on for %s: Blender's IK solver squashes the leg its own way; set it to 0 "
        "(Bone properties > Inverse Kinematics > IK Stretch) for knees as planned"
        % ", ".join(names)
    )


def _write_locals(obj, bag, frames, local: dict, only: str = "") -> None:
    """Key each control's channels (location, rotation in its mode, scale; or `only` 'rotation'
    or 'scale') from its local matrices (T, 4, 4), replacing the keys it had."""
    for name, matrices in local.items():
        pb = obj.pose.bones[name]
        base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(name)
        location, rotation, scale = decompose(matrices)
        rot_prop = rig.rotation_property(pb.rotation_mode)
        current = list(getattr(pb, rot_prop))
        reference = np.zeros(4)
        reference[: len(current)] = current
        rot = matrix_to_channels(rotation, pb.rotation_mode, reference)[:, : len(current)]
        channels = {"location": location, "rotation": rot, "scale": scale}
        channels = [(rot_prop if k == "rotation" else k, v) for k, v in channels.items()
                    if not only or k == only]  # fmt: skip
        for prop, arr in channels:
            for k in range(arr.shape[1]):
                old = bag.fcurves.find(base + prop, index=k)
                if old is not None:
                    bag.fcurves.remove(old)
                keys.write_fcurve(bag, base + prop, k, frames, arr[:, k], group=name)


def _visual_locals(obj, action, slot, frames, target: dict) -> dict:
    """Each control's local matrix (T, 4, 4) that puts it at its `target` world matrix on each
    frame with `action` playing: Blender solves it (a Copy Transforms constraint from an empty
    at the target, read back as Bake Action's visual keying does); nothing is left behind."""
    scene = bpy.context.scene
    ad = obj.animation_data
    before = ad.action, ad.action_slot, scene.frame_current
    empties, constraints = {}, []
    out = {n: np.empty((len(frames), 4, 4)) for n in target}
    try:
        for name in target:
            empty = bpy.data.objects.new("mobility target " + name, None)
            scene.collection.objects.link(empty)
            empties[name] = empty
            c = obj.pose.bones[name].constraints.new("COPY_TRANSFORMS")
            c.name = "mobility bake"
            c.target = empty
            constraints.append((name, c))
        compat.assign(obj, action, slot)
        for k, f in enumerate(frames):
            for name, empty in empties.items():
                empty.matrix_world = Matrix(target[name][k].tolist())
            scene.frame_set(int(f), subframe=float(f) % 1.0)
            inverse_object = affine_inverse(np.array(obj.matrix_world))
            for name in target:
                pb = obj.pose.bones[name]
                matrix = Matrix((inverse_object @ target[name][k]).tolist())
                out[name][k] = np.array(obj.convert_space(
                    pose_bone=pb, matrix=matrix, from_space="POSE", to_space="LOCAL"
                ))  # fmt: skip
    finally:
        for name, c in constraints:
            obj.pose.bones[name].constraints.remove(c)
        for empty in empties.values():
            bpy.data.objects.remove(empty)
        compat.assign(obj, before[0], before[1])
        scene.frame_set(before[2])
    return out


def bake_deform(obj, built, motion, kind: str):
    """The motion as plain FK keys (location, rotation, scale of every bone) on the deform
    skeleton, on its own armature ('<rig> deform', made or updated from the rig's rest): what
    exporters and game engines take."""
    controller = built.controller
    sk = controller.clip.skeleton
    twin = deform_twin(obj, sk)
    bones = list(range(len(sk.names)))
    # the twin stands still where the rig stands: the travel rides on its root bones (an
    # in-place clip's travel, which the rig's object would carry, included)
    placed = np.broadcast_to(np.array(twin.matrix_world), motion.object_matrix.shape)
    channels = controller.bone_channels(motion.world, placed, bones)
    action, slot = results.prepare_result_action(twin, built.action, kind + ", deform bones")
    bag = compat.ensure_channelbag(action, slot)
    for b in bones:
        base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(sk.names[b])
        for prop, arr in (
            ("location", channels[b]["location"]),
            ("rotation_quaternion", channels[b]["rotation"]),
            ("scale", channels[b]["scale"]),
        ):
            for k in range(arr.shape[1]):
                keys.write_fcurve(bag, base + prop, k, motion.frames, arr[:, k], group=sk.names[b])
    markers.write_contacts(action, motion.contacts, np.round(motion.frames))
    markers.write_range(action, round(motion.frames[0]), round(motion.frames[-1]))
    keys.show_frames(bpy.context.scene, motion.frames[0], motion.frames[-1])
    return action


def deform_twin(obj, sk: Skeleton):
    """The armature '<rig> deform' holding `sk`'s bones at their rest (no constraints), beside
    the rig and placed as it is; remade when its bones differ."""
    name = obj.name + " deform"
    twin = bpy.data.objects.get(name)
    same = (
        twin is not None
        and twin.type == "ARMATURE"
        and tuple(b.name for b in rig._bone_order(twin.data.bones)) == sk.names
    )
    if not same:
        if twin is not None:
            bpy.data.objects.remove(twin)
        twin = bpy.data.objects.new(name, bpy.data.armatures.new(name))
        for collection in obj.users_collection:
            collection.objects.link(twin)
        _build_bones(twin, obj, sk)
    twin.matrix_world = obj.matrix_world
    return twin


def _build_bones(twin, obj, sk: Skeleton) -> None:
    view_layer = bpy.context.view_layer
    active, mode = view_layer.objects.active, bpy.context.mode
    if mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = twin
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit = twin.data.edit_bones
        for name, p in zip(sk.names, sk.parents, strict=True):
            bone = obj.data.bones[name]
            eb = edit.new(name)
            eb.head, eb.tail = bone.head_local, bone.tail_local
            eb.matrix = bone.matrix_local
            eb.use_deform = True
            if p >= 0:
                eb.parent = edit[sk.names[p]]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = active
        if mode == "POSE" and active is not None:
            bpy.ops.object.mode_set(mode="POSE")
    for pb in twin.pose.bones:
        pb.rotation_mode = "QUATERNION"
