"""Deform an armature's step clip and bake the result into a new action."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..core.analysis import analyze_clip
from ..core.clip import ClipError
from ..core.controller import Controller
from ..core.deform import ParameterLimits
from ..core.quality import IK_TOLERANCE
from ..core.rotations import decompose, matrix_to_channels
from ..core.trajectory import relative_placement
from . import compat, keys, markers, rig
from .analysis import resolve_object_bone_map

SOURCE_SLOT = "mobility_source_slot"
SHORTFALL_TOLERANCE = IK_TOLERANCE  # m; the quality maps' own, so bake and map agree


@dataclass(frozen=True)
class DeformSettings:
    stretch: float = 0.0  # metres of path length
    turn: float = 0.0  # radians
    orientation: float = 0.0  # radians
    keep_speed: bool = False
    fix_feet: bool = True


@dataclass(frozen=True)
class DeformResult:
    action: object
    placement: np.ndarray  # (x right, y forward, theta) in the start frame
    max_shortfall: float
    shortfall_frames: int
    settings: DeformSettings

    def describe(self) -> str:
        x, y, theta = self.placement
        ik = (
            "IK shortfall up to %.1f mm on %d frames"
            % (1000 * self.max_shortfall, self.shortfall_frames)
            if self.shortfall_frames
            else "no IK shortfall"
        )
        return "Baked '%s': end placement %.3f m forward, %.3f m right, facing %+.1f deg; %s" % (
            self.action.name,
            y,
            x,
            np.degrees(theta),
            ik,
        )


def source_action(obj):
    """(action, slot) of the user's clip: the assigned one, or the one behind our result."""
    action, slot = rig.require_action(obj)
    source = keys.source_of(action)
    if source is not action:
        wanted = action.get(SOURCE_SLOT, "")
        slot = next((s for s in source.slots if s.identifier == wanted), None) or (
            source.slots[0] if source.slots else None
        )
    return source, slot


def build_controller(obj) -> tuple[Controller, object, object]:
    """The controller of the armature's clip, read without changing anything."""
    rig.require_armature(obj)
    source, slot = source_action(obj)
    bone_map = resolve_object_bone_map(obj)
    rig.check_inheritance(obj, bone_map.values())
    frames = rig.action_frames(source)
    clip = rig.read_clip(obj, frames, source, slot)
    analysis = analyze_clip(
        clip,
        bone_map,
        contact_intervals=markers.read_contacts(source, frames),
        cycle_range=markers.cycle_range(source, frames),
        bone_lengths={b.name: b.length for b in obj.data.bones},
    )
    return Controller(analysis), source, slot


def deform_object(obj, settings: DeformSettings, report=None, built=None) -> DeformResult:
    """Deform and bake; `built` is a (controller, source, slot) from build_controller, if any."""
    controller, source, slot = built or build_controller(obj)
    pose = controller.pose(
        settings.stretch,
        settings.turn,
        settings.orientation,
        fix_feet=settings.fix_feet,
        keep_speed=settings.keep_speed,
    )
    start, scale = controller.clip.frames[0], float(pose.time_scale)

    def retime(f):
        return start + (f - start) * scale

    motion = Motion(
        pose.world,
        pose.object_matrix,
        pose.shortfall,
        retime(controller.clip.frames),
        controller.contacts.intervals,
    )
    action = bake(
        obj, controller, motion, source, slot, "deformed", controller.written_bones(), retime
    )
    action["mobility_parameters"] = {
        "stretch": settings.stretch,
        "turn": settings.turn,
        "orientation": settings.orientation,
        "keep_speed": settings.keep_speed,
        "fix_feet": settings.fix_feet,
    }
    end = pose.trajectory.in_start_frame()[-1]
    result = DeformResult(
        action=action,
        placement=end,
        max_shortfall=float(pose.shortfall.max()),
        shortfall_frames=int(np.any(pose.shortfall > SHORTFALL_TOLERANCE, axis=-1).sum()),
        settings=settings,
    )
    if report is not None:
        report({"INFO"}, result.describe())
    return result


def target_placement(controller: Controller, target_obj) -> np.ndarray:
    """A target object's floor position and facing (its local +Y) in the clip's start frame."""
    m = np.array(target_obj.matrix_world)
    facing = m[:3, 1]
    if np.hypot(facing[0], facing[1]) < 1e-6:
        raise ClipError(
            "target '%s' has its +Y axis pointing straight up or down; rotate it so "
            "that +Y points the way the character should face" % target_obj.name
        )
    theta = np.arctan2(-facing[0], facing[1])
    traj = controller.trajectory
    rel = relative_placement(traj.xy[0], traj.theta[0], m[:2, 3], theta)
    rel[2] = np.angle(np.exp(1j * rel[2]))
    return rel


def step_to_target(
    obj,
    target_obj,
    keep_speed=False,
    go_nearest=False,
    limits: ParameterLimits = ParameterLimits(),
    report=None,
) -> DeformResult:
    """Step so that the end placement lands on an object's floor position and +Y facing."""
    built = build_controller(obj)
    wanted = target_placement(built[0], target_obj)
    return step_to_placement(
        obj, wanted, "target '%s'" % target_obj.name, keep_speed, go_nearest, limits, report, built
    )


def step_to_placement(
    obj,
    wanted,
    label="the placement",
    keep_speed=False,
    go_nearest=False,
    limits: ParameterLimits = ParameterLimits(),
    report=None,
    built=None,
) -> DeformResult:
    """Step to a placement (x right, y forward, theta) given in the clip's start frame."""
    built = built or build_controller(obj)
    wanted = np.asarray(wanted, dtype=float)
    solution = built[0].solve_placement(wanted, limits)
    if not solution.reachable and not go_nearest:
        x, y, theta = solution.placement
        raise ClipError(
            "%s (%.2f m forward, %.2f m right, facing %+.0f deg) is out of this clip's reach; "
            "the nearest reachable placement is %.2f m forward, %.2f m right, facing %+.0f deg "
            "(enable Go Nearest to bake it)"
            % (label, wanted[1], wanted[0], np.degrees(wanted[2]), y, x, np.degrees(theta))
        )
    settings = DeformSettings(
        float(solution.stretch),
        float(solution.turn),
        float(solution.orientation),
        keep_speed=keep_speed,
    )
    return deform_object(obj, settings, report, built)


@dataclass(frozen=True)
class Motion:
    """What a bake writes: world matrices per output frame and where the feet were planted."""

    world: np.ndarray  # (T, B, 4, 4)
    object_matrix: np.ndarray  # (T, 4, 4)
    shortfall: np.ndarray  # (T, 2)
    frames: np.ndarray  # (T,) scene frames of the keys
    contacts: dict  # side -> contact intervals, indices into the T frames


def bake(
    obj,
    controller: Controller,
    motion: Motion,
    source,
    source_slot,
    kind: str,
    bones: list[int],
    retime=None,
):
    """A new action holding `bones` keyed from `motion` (rotation always, location where the
    source animates it or the motion moves it, scale where the source animates it) and, with
    `retime` (source frame -> result frame), every other source channel copied."""
    clip, sk = controller.clip, controller.clip.skeleton
    channels = controller.bone_channels(motion.world, motion.object_matrix, bones)
    source_curves = compat.fcurves(source, source_slot)
    animated = {fc.data_path for fc in source_curves}

    action, slot = keys.prepare_result_action(obj, source, kind)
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
                keys.write_fcurve(bag, base + prop, k, motion.frames, arr[:, k], group=name)
                written.add((base + prop, k))
    if controller.analysis.carrier == "OBJECT":
        written |= _write_object_channels(obj, bag, motion.object_matrix, motion.frames)
    if retime is not None:
        for fc in source_curves:
            if (fc.data_path, fc.array_index) not in written:
                keys.copy_fcurve(fc, bag, retime)
    markers.write_contacts(action, motion.contacts, np.round(motion.frames))
    markers.write_range(action, round(motion.frames[0]), round(motion.frames[-1]))
    for k, chain in enumerate(controller.chains):  # per frame, for users and quality checks
        action["mobility_shortfall_" + chain.side] = motion.shortfall[:, k].tolist()
    return action


def _write_object_channels(obj, bag, object_matrix: np.ndarray, frames) -> set:
    parent = np.eye(4)
    if obj.parent is not None:
        parent = np.array(obj.parent.matrix_world) @ np.array(obj.matrix_parent_inverse)
    location, rotation, scale = decompose(np.linalg.inv(parent) @ object_matrix)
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
            keys.write_fcurve(bag, prop, k, frames, arr[:, k], group="Object Transforms")
            written.add((prop, k))
    return written
