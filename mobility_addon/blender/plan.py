"""Plan steps to a target placement and bake them onto the armature (the paper's "planners ...
pick the best controller for a placement"): over the scene library's controllers when it has
any, else over the armature's own controller."""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core.errors import MobilityError
from ..core.joins import planted_frames, solved_heel_excess
from ..core.planner import Plan, plan_to
from ..core.quality import QualitySettings
from ..core.stepsets import local_placement, step_set
from ..core.stream import (
    JOIN_RATE,
    SLOW,
    StreamingController,
    chained_cycles,
    join_rates,
    travel_rates,
)
from ..core.words import bake_report_type, count, shortfall_summary
from . import library
from .analysis import build_controller
from .deform import target_placement
from .steps import generate_steps, starts

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanResult:
    action: object
    plan: Plan
    miss: tuple[float, float]  # (m, rad) between the baked chain's end and the target
    library_size: int = 0  # controllers planned over (0: the clip's own, no library)
    max_shortfall: float = 0.0  # m, the bake's worst leg IK shortfall
    shortfall_frames: int = 0  # frames with a shortfall over the IK tolerance
    # per join, the hips' worst travel turn (rad) and speed change (m/s) from frame to frame
    # around it, and the most either may be there (JOIN_RATE times the two captures' worst)
    joins: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    join_limits: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def describe(self) -> str:
        over = (
            " over the library's %s" % count(self.library_size, "controller")
            if self.library_size
            else ""
        )
        steps = "; ".join(
            "%d. %s: stretch %+.2f m, turn %+.0f deg, orientation %+.0f deg"
            % (k + 1, s.controller, s.params[0], np.degrees(s.params[1]), np.degrees(s.params[2]))
            for k, s in enumerate(self.plan.steps)
        )
        joins = ""
        if len(self.joins):
            worst, most = self.joins.max(axis=0), self.join_limits.max(axis=0)
            joins = (
                "; at its %s the hips turn at most %.1f deg and change speed at most %.2f m/s "
                "from one frame to the next (at most %.1f deg and %.2f m/s allowed)"
                % (count(len(self.joins), "join"), np.degrees(worst[0]), worst[1],
                   np.degrees(most[0]), most[1])
            )  # fmt: skip
        end = "at rest" if self.plan.at_rest else "mid-stride (no stop step ends it)"
        text = (
            "Baked '%s': %s %s, planned%s in %.0f ms, ending %s %.1f mm and %.2f deg from %s%s: %s"
            % (
                self.action.name,
                count(len(self.plan.steps), "step"),
                starts(self.action),
                over,
                1000 * self.plan.seconds,
                end,
                1000 * self.miss[0],
                np.degrees(self.miss[1]),
                "the target",
                joins,
                steps,
            )
        )
        if self.plan.refused:
            text += (
                "; %s found first refused: a planted heel lifted beyond its capture's across a "
                "join" % count(self.plan.refused, "plan")
            )
        if self.shortfall_frames:
            text += "; " + shortfall_summary(self.max_shortfall, self.shortfall_frames)
        return text


class JoinCheck:
    """The planner's ``accept`` check of a plan's joins: the plan chained as the bake chains it
    (its cycles' parameters from their first frames, on the armature's `controller` or the
    library's `followers`, `names` the step sets' names in their order), the first step whose
    cycle lifts a planted heel beyond its capture's (``joins.solved_heel_excess``, over the
    quality model's ``heel_margin``) or None. The chain is judged cycle by cycle as it is made,
    each cycle on its legs as soon as they are solved (``stream.chained_cycles``' `judge`), so
    a refused plan is chained only up to its first refused cycle's legs; and a plan whose first
    steps are a plan's checked before goes on from that one's chain where its own cycles begin
    to differ (the plans the search finds after a refusal share most of their steps), which
    gives the same frames as chaining it whole. The chain of the plan it accepts is kept for
    the bake (``poses``): the check costs the bake nothing."""

    KEPT = 128  # chains kept to go on from (a plan's first steps): a dozen plans' cycles

    def __init__(self, controller, followers, names, settings: QualitySettings = QualitySettings()):
        self.streamer = StreamingController(controller, followers=followers)
        self.controllers = self.streamer.controllers
        self.names = list(names)
        self.start = controller.first_ground
        self.margin = settings.heel_margin
        self.accepted: tuple = ((), [])
        # a plan's first steps (k + 1 of them) -> the streamer after its first k cycles, and
        # their frames: where a plan with the same first steps goes on from
        self.chained: OrderedDict[tuple, tuple] = OrderedDict()
        # cycles chained so far, a refused one up to its legs (work: what the machine's load
        # does not change)
        self.made = 0

    def sequence(self, steps) -> list[int]:
        """Per step, its controller among the streamer's (0: the armature's own)."""
        if len(self.controllers) == 1:
            return [0] * len(steps)
        return [1 + self.names.index(s.controller) for s in steps]

    def __call__(self, steps) -> int | None:
        sequence = self.sequence(steps)
        cycles = [self.controllers[k] for k in sequence]
        schedule = [s.params for s in steps]
        keys = [tuple((s.controller, s.params) for s in steps[: k + 1]) for k in range(len(steps))]
        first = next((k for k in range(len(steps) - 1, 0, -1) if keys[k] in self.chained), 0)
        poses = []
        planted = planted_frames(cycles)
        if first:
            snapshot, poses = self.chained[keys[first]]
            self.chained.move_to_end(keys[first])
            self.streamer.restore(snapshot)
        refused = []

        def lifted(k: int, legs: dict) -> bool:
            self.made += 1
            if solved_heel_excess(legs, cycles, k, planted) > self.margin:
                refused.append(k)
            return bool(refused)

        made = chained_cycles(self.streamer, schedule, True, sequence, self.start, first, lifted)
        for k, frames in enumerate(made, first):
            poses = [*poses, *frames]
            if k + 1 < len(steps):
                self.chained[keys[k + 1]] = (self.streamer.snapshot(), poses)
                while len(self.chained) > self.KEPT:
                    self.chained.popitem(last=False)
        if refused:
            return refused[0]
        self.accepted = (tuple(steps), poses)
        return None

    def poses(self, plan: Plan) -> list:
        """The chained frames of `plan`, the one it accepted."""
        steps, poses = self.accepted
        if steps != plan.steps:
            raise MobilityError("the plan baked is not the plan its joins were checked on")
        return poses


def plan_steps(obj, controller) -> tuple[tuple, tuple]:
    """The step sets a plan on `obj` takes and the built controllers they are of: the scene
    library's (``library.library_steps``), or without one the armature's own `controller`'s
    set alone (no built controllers: the plan follows none)."""
    scene = bpy.context.scene
    if len(scene.mobility_library.entries):
        found = library.library_steps(scene, obj)
        return found.sets, found.built
    own = step_set(controller)
    if not len(own.params):
        raise MobilityError(
            "'%s' has no fully valid (dark-blue) deformation to plan with"
            % controller.analysis.clip.name
        )
    return (own,), ()


def plan_to_placement(
    obj, wanted, label: str = "the placement", report=None, built=None
) -> PlanResult:
    """Plan and bake `<action> [plan]` to a placement (x right, y forward, yaw) in the ground
    frame where the character stands on the clip's first frame, where the plan starts: the
    fewest dark-blue steps, the last one by the exact inverse. With a scene
    library the steps are its controllers' (chained as their ends allow, baked onto `obj`);
    without one, the armature's own controller's."""
    built = built or build_controller(obj)
    controller = built.controller
    wanted = np.asarray(wanted, dtype=float)
    sets, followers = plan_steps(obj, controller)
    accept = JoinCheck(controller, [b.controller for b in followers], [s.name for s in sets])
    try:
        plan = plan_to(wanted, sets, accept=accept)
    except MobilityError as exc:
        raise MobilityError("%s: %s" % (label, exc)) from None
    schedule = [s.params for s in plan.steps]
    sequence = accept.sequence(plan.steps) if followers else None
    result = generate_steps(
        obj,
        schedule,
        kind="plan",
        at_once=True,
        built=built,
        followers=followers,
        sequence=sequence,
        poses=accept.poses(plan),
    )
    end = local_placement(controller.first_ground, result.end_ground)
    miss = (
        float(np.hypot(*(end[:2] - wanted[:2]))),
        float(abs(np.angle(np.exp(1j * (end[2] - wanted[2]))))),
    )
    action = result.action
    action["mobility_plan"] = [
        {"controller": s.controller, "stretch": s.params[0], "turn": s.params[1],
         "orientation": s.params[2]}
        for s in plan.steps
    ]  # fmt: skip
    cycles = [accept.controllers[k] for k in accept.sequence(plan.steps)]
    ends = np.cumsum([c.frame_count - 1 for c in cycles])
    fps = controller.clip.fps
    slow = SLOW * controller.analysis.size_factor / fps
    joins = join_rates(result.hips_path, ends, slow) * [1.0, fps]
    own = []
    for c in cycles:
        hips = c.clip.skeleton.index(c.analysis.bone_map["hips"])
        own.append(travel_rates(c.world[:, hips, :2, 3], slow))
    own = np.array(own) * [1.0, fps]
    limits = JOIN_RATE * np.maximum(own[:-1], own[1:])
    action["mobility_plan_joins"] = [
        {"turn_deg": float(np.degrees(j[0])), "speed_change_mps": float(j[1]),
         "allowed_turn_deg": float(np.degrees(m[0])), "allowed_speed_change_mps": float(m[1])}
        for j, m in zip(joins, limits)
    ]  # fmt: skip
    action["mobility_plan_at_rest"] = plan.at_rest
    done = PlanResult(
        action,
        plan,
        miss,
        len(followers),
        result.max_shortfall,
        result.shortfall_frames,
        joins,
        limits,
    )
    log.info("%s (%d placements expanded)", done.describe(), plan.expanded)
    if report is not None:
        report(bake_report_type(done.shortfall_frames), done.describe())
    return done


def plan_to_target(obj, target_obj, report=None) -> PlanResult:
    """Plan to an object's floor position facing its local +Y, from where the character stands
    on the clip's first frame."""
    built = build_controller(obj)
    wanted = target_placement(built.controller, target_obj, built.controller.first_ground)
    return plan_to_placement(obj, wanted, "target '%s'" % target_obj.name, report, built)
