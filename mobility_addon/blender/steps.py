"""Generate chained steps (K cycles, constant or per-cycle parameters) into one new action."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..core.deform import ParameterLimits
from ..core.errors import MobilityError
from ..core.quality import IK_TOLERANCE
from ..core.stream import (
    ChainSettings,
    StreamingController,
    chained_cycles,
    sequence_contacts,
)
from ..core.words import bake_report_type, count, shortfall_summary
from .analysis import build_controller
from .keys import Motion, bake

MAX_CYCLES = 200
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StepsResult:
    action: object
    cycles: int
    frames: int
    max_shortfall: float
    shortfall_frames: int
    end_ground: np.ndarray  # (4, 4) the world ground frame of the chain's last frame
    ground_path: np.ndarray  # (F, 2) the world floor point of every frame's ground frame
    hips_path: np.ndarray  # (F, 2) the world floor point of the hips on every frame

    def describe(self) -> str:
        ik = shortfall_summary(self.max_shortfall, self.shortfall_frames)
        return "Baked '%s': %s %s; %s" % (
            self.action.name,
            count(self.cycles, "cycle"),
            starts(self.action),
            ik,
        )


def starts(action, where: str = "where the character stands") -> str:
    """'on frames 1-112, starting where the character stands on frame 1' (or `where`): where
    a result that walks is."""
    first, last = (round(f) for f in action.frame_range)
    return "on frames %d-%d, starting %s on frame %d" % (first, last, where, first)


def chain(
    streamer: StreamingController, schedule, at_once: bool = False, sequence=None, start=None
) -> list:
    """Frames of whole chained cycles, one (stretch, turn, orientation) per cycle. `at_once`
    applies each cycle's parameters from its first frame, as the paper does (so the chain ends
    exactly where its cycles' moves compose); otherwise they are eased in (the streamer's run).
    `sequence`: per cycle, which of the streamer's controllers it is (default: the first); the
    chain's first frame is the world ground frame `start` (default: the first controller's
    where its cycle starts) whichever controller comes first."""
    if start is None:
        start = streamer.plans[0].ground[0]
    if sequence is None:
        if not at_once:
            return streamer.run(schedule, start)
        sequence = [0] * len(schedule)
    cycles = chained_cycles(streamer, schedule, at_once, sequence, start)
    return [pose for frames in cycles for pose in frames]


def _check_schedule(schedule, controllers, indices) -> None:
    """MobilityError unless every cycle has three parameters within its controller's range."""
    if not 1 <= len(schedule) <= MAX_CYCLES:
        raise MobilityError("give between 1 and %d cycles (got %d)" % (MAX_CYCLES, len(schedule)))
    if any(len(p) != 3 for p in schedule):
        raise MobilityError("each cycle needs three parameters: stretch, turn, orientation")
    for index, params in zip(indices, schedule):
        ParameterLimits().check(*params, controllers[index].path_length)


def chained_poses(
    controller,
    schedule,
    settings: ChainSettings = ChainSettings(),
    at_once: bool = False,
    start=None,
) -> list:
    """The frames of a schedule's chained cycles of one controller, the schedule checked,
    starting at the world ground frame `start` (default: where the character stands on the
    clip's first frame)."""
    schedule = [tuple(float(v) for v in p) for p in schedule]
    _check_schedule(schedule, (controller,), [0] * len(schedule))
    start = controller.first_ground if start is None else start
    return chain(StreamingController(controller, settings), schedule, at_once, start=start)


def generate_steps(
    obj,
    schedule,
    settings: ChainSettings = ChainSettings(),
    report=None,
    kind: str = "steps",
    at_once: bool = False,
    built=None,
    followers=(),
    sequence=None,
    poses=None,
    world=None,
    start=None,
) -> StepsResult:
    """`schedule`: one (stretch m, turn rad, orientation rad) per cycle, baked into
    `<action> [kind]`; `built` is the armature's controller when the caller has it already.
    `followers`: other controllers of the armature's skeleton (a library's; BuiltController)
    and `sequence`, per cycle, which one it is (0: the armature's own, k: followers[k - 1]); the
    result then records which armature, clip and frames each cycle came from
    (``mobility_sequence``). `poses` are the schedule's chained frames of the armature's own
    controller when the caller made them already (``chained_poses``), `world` (T, B, 4, 4)
    their bones as the caller changed them. The walk starts on the source clip's first frame
    at the world ground frame `start` (default: where the character stands on that frame)."""
    schedule = [tuple(float(v) for v in p) for p in schedule]
    built = built or build_controller(obj)
    controller = built.controller
    controllers = (controller, *(b.controller for b in followers))
    indices = [0] * len(schedule) if sequence is None else list(sequence)
    start = controller.first_ground if start is None else start
    if poses is None:
        _check_schedule(schedule, controllers, indices)
        streamer = StreamingController(controller, settings, controllers[1:])
        poses = chain(streamer, schedule, at_once, None if sequence is None else indices, start)
    cycles = [controllers[k] for k in indices]
    contacts = {
        side: sequence_contacts([(c.contacts.intervals[side], c.frame_count) for c in cycles])
        for side in controller.contacts.intervals
    }
    shortfall = np.array([p.shortfall for p in poses])
    object_matrix = np.array([p.object_matrix for p in poses])
    if followers and controller.analysis.carrier != "OBJECT":
        # the bake keys no object: the bones are keyed under the armature's own matrix
        object_matrix[:] = controller.clip.object_matrix[0]
    motion = Motion(
        world=np.array([p.world for p in poses]) if world is None else world,
        object_matrix=object_matrix,
        shortfall=shortfall,
        frames=controller.first_frame + np.arange(len(poses), dtype=float),
        contacts=contacts,
    )
    bones = list(range(len(controller.clip.skeleton.names)))
    action = bake(obj, built, motion, kind, bones)
    action["mobility_schedule"] = [list(p) for p in schedule]
    if followers:  # which clip and frames each cycle is, for users and checks
        built_by = (built, *followers)
        action["mobility_sequence"] = [
            {"armature": built_by[k].armature.name, "action": built_by[k].action.name,
             "frames": [int(f) for f in controllers[k].clip.frames[[0, -1]]]}
            for k in indices
        ]  # fmt: skip
    hips = controller.clip.skeleton.index(controller.analysis.bone_map["hips"])
    result = StepsResult(
        action,
        len(schedule),
        len(poses),
        float(shortfall.max()),
        int(np.any(shortfall > IK_TOLERANCE * controller.analysis.size_factor, axis=-1).sum()),
        poses[-1].ground,
        np.array([p.ground[:2, 3] for p in poses]),
        motion.world[:, hips, :2, 3],
    )
    log.info("%s; schedule %s", result.describe(), schedule)
    if report is not None:
        report(bake_report_type(result.shortfall_frames), result.describe())
    return result
