"""Generate chained steps (K cycles, constant or per-cycle parameters) into one new action."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..core.clip import ClipError
from ..core.deform import ParameterLimits
from ..core.quality import IK_TOLERANCE
from ..core.stream import ChainSettings, StreamingController, chain_contacts
from ..core.words import count, shortfall_summary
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

    def describe(self) -> str:
        ik = shortfall_summary(self.max_shortfall, self.shortfall_frames)
        return "Baked '%s': %s, %s; %s" % (
            self.action.name,
            count(self.cycles, "cycle"),
            count(self.frames, "frame"),
            ik,
        )


def chain(streamer: StreamingController, schedule, at_once: bool = False) -> list:
    """Frames of whole chained cycles, one (stretch, turn, orientation) per cycle. `at_once`
    applies each cycle's parameters from its first frame, as the paper does (so the chain ends
    exactly where its cycles' moves compose); otherwise they are eased in (the streamer's run)."""
    if not at_once:
        return streamer.run(schedule)
    streamer.reset()
    out = []
    for k, params in enumerate(schedule):
        streamer.set_parameters(*params, at_once=True)
        count = streamer.plan.frame_count if k == 0 else streamer.plan.last
        out.extend(streamer.step() for _ in range(count))
    return out


def chained_poses(
    controller, schedule, settings: ChainSettings = ChainSettings(), at_once: bool = False
) -> list:
    """The frames of a schedule's chained cycles, the schedule checked first."""
    if not 1 <= len(schedule) <= MAX_CYCLES:
        raise ClipError("give between 1 and %d cycles (got %d)" % (MAX_CYCLES, len(schedule)))
    if any(len(p) != 3 for p in schedule):
        raise ClipError("each cycle needs three parameters: stretch, turn, orientation")
    arr = np.array(schedule, dtype=float)
    ParameterLimits().check(arr[:, 0], arr[:, 1], arr[:, 2], controller.path_length)
    return chain(StreamingController(controller, settings), schedule, at_once)


def generate_steps(
    obj,
    schedule,
    settings: ChainSettings = ChainSettings(),
    report=None,
    kind: str = "steps",
    at_once: bool = False,
    built=None,
    poses=None,
    world=None,
) -> StepsResult:
    """`schedule`: one (stretch m, turn rad, orientation rad) per cycle, baked into
    `<action> [kind]`; `built` is the armature's controller when the caller has it already.
    `poses` are the schedule's chained frames when the caller made them already
    (``chained_poses``), `world` (T, B, 4, 4) their bones as the caller changed them."""
    schedule = [tuple(float(v) for v in p) for p in schedule]
    built = built or build_controller(obj)
    controller = built.controller
    if poses is None:
        poses = chained_poses(controller, schedule, settings, at_once)
    n = controller.frame_count
    contacts = {
        side: chain_contacts(found, n, len(schedule))
        for side, found in controller.contacts.intervals.items()
    }
    shortfall = np.array([p.shortfall for p in poses])
    motion = Motion(
        world=np.array([p.world for p in poses]) if world is None else world,
        object_matrix=np.array([p.object_matrix for p in poses]),
        shortfall=shortfall,
        frames=controller.clip.frames[0] + np.arange(len(poses), dtype=float),
        contacts=contacts,
    )
    bones = list(range(len(controller.clip.skeleton.names)))
    action = bake(obj, built, motion, kind, bones)
    action["mobility_schedule"] = [list(p) for p in schedule]
    result = StepsResult(
        action,
        len(schedule),
        len(poses),
        float(shortfall.max()),
        int(np.any(shortfall > IK_TOLERANCE * controller.analysis.size_factor, axis=-1).sum()),
        poses[-1].ground,
        np.array([p.ground[:2, 3] for p in poses]),
    )
    log.info("%s; schedule %s", result.describe(), schedule)
    if report is not None:
        report({"INFO"}, result.describe())
    return result
