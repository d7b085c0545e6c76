"""Deform an armature's step clip and bake the result into a new action."""

from __future__ import annotations

import logging
import weakref
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np

from ..core.controller import Controller, DeformedPose
from ..core.deform import ParameterLimits
from ..core.errors import MobilityError
from ..core.quality import IK_TOLERANCE, QualitySettings
from ..core.sampling import QualityModel
from ..core.trajectory import relative_placement
from ..core.words import bake_report_type, placement_words, shortfall_summary
from .analysis import BuiltController, build_controller
from .keys import Motion, bake, same_frames

log = logging.getLogger(__name__)
DEFORM_KIND = "deformed"  # `<action> [deformed]`
STEP_KIND = "step to target"  # Step to Target's own result: it never replaces Deform's


@dataclass(frozen=True, kw_only=True)  # by keyword: a new setting cannot shift the others
class DeformSettings:
    stretch: float = 0.0  # metres of path length
    turn: float = 0.0  # radians
    orientation: float = 0.0  # radians
    keep_speed: bool = False
    fix_feet: bool = True
    lock_plants: bool = False  # pin the ball of each planted foot during support
    lean: float = 0.0  # bank into turns (``core.lean``): 0 keeps the capture, 1 is physical
    pivot_feet: bool = True  # planted feet swivel on the ball where the body turns over them


@dataclass(frozen=True)
class DeformResult:
    action: object
    placement: np.ndarray  # (x right, y forward, theta) in the start frame
    max_shortfall: float
    shortfall_frames: int
    settings: DeformSettings
    frames: tuple[int, int]  # the result's first and last scene frames
    quality: dict | None = None  # the deformation's counts (``SampleQuality``), with Fix Feet

    def describe(self) -> str:
        x, y, theta = self.placement
        ik = shortfall_summary(self.max_shortfall, self.shortfall_frames)
        where = placement_words(x, y, theta)
        text = (
            "Baked '%s' on frames %d-%d, where the clip has its cycle: end placement %s of the "
            "cycle's start; %s" % (self.action.name, *self.frames, where, ik)
        )
        if self.quality is not None:
            q = self.quality
            text += "; %d frames off balance, %d with motion errors, %d with leg collisions" % (
                q["balance_frames"],
                q["continuity_frames"],
                q["collision_frames"],
            )
        return text


def deform_object(
    obj,
    settings: DeformSettings,
    report=None,
    built: BuiltController | None = None,
    kind: str = DEFORM_KIND,
) -> DeformResult:
    """Deform and bake into `<action> [kind]`; `built` is the armature's controller when the
    caller has it already."""
    built = built or build_controller(obj)
    controller = built.controller
    ParameterLimits().check(
        settings.stretch, settings.turn, settings.orientation, controller.path_length
    )
    pose = controller.pose(
        settings.stretch,
        settings.turn,
        settings.orientation,
        fix_feet=settings.fix_feet,
        keep_speed=settings.keep_speed,
        lock_plants=settings.lock_plants,
        lean=settings.lean,
        pivot_feet=settings.pivot_feet,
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
    copied_keys = retime if scale != 1.0 else same_frames  # else they stay where they are
    action = bake(obj, built, motion, kind, controller.written_bones(), copied_keys)
    action["mobility_parameters"] = {
        "stretch": settings.stretch,
        "turn": settings.turn,
        "orientation": settings.orientation,
        "keep_speed": settings.keep_speed,
        "fix_feet": settings.fix_feet,
        "lock_plants": settings.lock_plants,
        "pivot_feet": settings.pivot_feet,
        "lean": settings.lean,
    }
    end = pose.trajectory.in_start_frame()[-1]
    tolerance = IK_TOLERANCE * controller.analysis.size_factor
    result = DeformResult(
        action=action,
        placement=end,
        max_shortfall=float(pose.shortfall.max()),
        shortfall_frames=int(np.any(pose.shortfall > tolerance, axis=-1).sum()),
        settings=settings,
        frames=(round(motion.frames[0]), round(motion.frames[-1])),
        quality=quality_counts(controller, settings, pose) if settings.fix_feet else None,
    )
    if report is not None or log.isEnabledFor(logging.INFO):
        text = result.describe()
        log.info("%s (%s)", text, settings)
        if report is not None:
            report(bake_report_type(result.shortfall_frames), text)
    return result


# The counts of the last few parameters judged on each kept controller (``analysis.
# build_controller``), by settings: they depend on nothing else, so a Deform baked again with
# other options (Keep Speed, Lock Plants, the redo panel) or a Step to Target onto the same
# placement is not judged twice (the model itself is ``QualityModel.of``'s, built once).
_JUDGED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
JUDGED_KEPT = 8


def quality_counts(controller: Controller, settings: DeformSettings, pose: DeformedPose) -> dict:
    """The coverage maps' counts of this deformation (``sampling.QualityModel``), of the legs
    its `pose` solved where they are the ones the maps judge (no Lock Plants, no Keep Speed
    with a lean: the maps judge neither)."""
    quality = QualitySettings(lean=settings.lean, pivot_feet=settings.pivot_feet)
    model = QualityModel.of(controller, quality)
    judged = _JUDGED.setdefault(controller, {}).setdefault(quality, OrderedDict())
    params = (float(settings.stretch), float(settings.turn), float(settings.orientation))
    if params not in judged:
        flat = [np.reshape(p, 1) for p in params]
        if settings.lock_plants or (settings.lean and settings.keep_speed):
            got = model.measure(*flat)
        else:
            got = model.measure_pose(pose, *flat)
        judged[params] = {name: value.item() for name, value in got.as_arrays().items()}
        while len(judged) > JUDGED_KEPT:
            judged.popitem(last=False)
    judged.move_to_end(params)
    return dict(judged[params])


def target_placement(controller: Controller, target_obj, origin=None) -> np.ndarray:
    """A target object's floor position and facing (its local +Y) in the ground frame `origin`
    (4, 4): by default the cycle's start frame, where a Deform result lands."""
    m = np.array(target_obj.matrix_world)
    facing = m[:3, 1]
    if np.hypot(facing[0], facing[1]) < 1e-6:
        raise MobilityError(
            "target '%s' has its +Y axis pointing straight up or down; rotate it so "
            "that +Y points the way the character should face" % target_obj.name
        )
    theta = np.arctan2(-facing[0], facing[1])
    if origin is None:
        origin = controller.trajectory.matrices()[0]
    origin_theta = np.arctan2(origin[1, 0], origin[0, 0])
    rel = relative_placement(origin[:2, 3], origin_theta, m[:2, 3], theta)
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
    wanted = target_placement(built.controller, target_obj)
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
    solution = built.controller.solve_placement(wanted, limits)
    if not solution.reachable and not go_nearest:
        raise MobilityError(
            "%s (from the cycle's start: %s) is out of this clip's reach; the nearest reachable "
            "placement is %s (enable Go Nearest to bake it)"
            % (label, placement_words(*wanted), placement_words(*solution.placement))
        )
    settings = DeformSettings(
        stretch=float(solution.stretch),
        turn=float(solution.turn),
        orientation=float(solution.orientation),
        keep_speed=keep_speed,
    )
    return deform_object(obj, settings, report, built, STEP_KIND)


def add_root_motion(obj, report=None):
    """Bake an in-place clip's inferred travel into `<action> [root motion]`: the whole clip,
    unchanged but for the carrier's keys, which now travel. Returns the new action."""
    built = build_controller(obj)
    analysis = built.controller.analysis
    if not analysis.in_place_speed:
        raise MobilityError(
            "'%s' already travels (%.2f m of ground path); Add Root Motion is for clips that "
            "walk in place" % (analysis.clip.name, analysis.summary.path_length)
        )
    whole = replace(analysis.cycle, start=0, end=analysis.clip.frame_count - 1)
    controller = Controller(replace(analysis, cycle=whole))
    motion = Motion(
        world=controller.world,
        object_matrix=controller.clip.object_matrix,
        shortfall=np.zeros((controller.frame_count, 2)),
        frames=controller.clip.frames,
        contacts=controller.contacts.intervals,
    )
    bones = [controller.clip.skeleton.index(analysis.carrier_bone)] if analysis.carrier_bone else []
    action = bake(
        obj, BuiltController(controller, built.action, built.slot), motion, "root motion", bones,
        retime=same_frames,
    )  # fmt: skip
    travel = analysis.summary.path_length
    message = "Baked '%s': the inferred travel (%.2f m over %d frames) on the %s" % (
        action.name,
        travel,
        controller.frame_count,
        analysis.carrier_bone or "armature object",
    )
    log.info(message)
    if report is not None:
        report({"INFO"}, message)
    return action
