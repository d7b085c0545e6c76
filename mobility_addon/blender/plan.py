"""Plan steps to a target placement and bake them onto the armature (the paper's "planners ...
pick the best controller for a placement"): over the scene library's controllers when it has
any, else over the armature's own controller."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.errors import MobilityError
from ..core.planner import Plan, plan_to
from ..core.stepsets import local_placement, step_set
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
        text = (
            "Baked '%s': %s %s, planned%s in %.0f ms, ending %.1f mm and %.2f deg from %s: %s"
            % (
                self.action.name,
                count(len(self.plan.steps), "step"),
                starts(self.action),
                over,
                1000 * self.plan.seconds,
                1000 * self.miss[0],
                np.degrees(self.miss[1]),
                "the target",
                steps,
            )
        )
        if self.shortfall_frames:
            text += "; " + shortfall_summary(self.max_shortfall, self.shortfall_frames)
        return text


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
    scene = bpy.context.scene
    if len(scene.mobility_library.entries):
        found = library.library_steps(scene, obj)
        sets, followers = found.sets, found.built
    else:
        sets, followers = (step_set(controller),), []
        if not len(sets[0].params):
            raise MobilityError(
                "'%s' has no fully valid (dark-blue) deformation to plan with"
                % controller.analysis.clip.name
            )
    try:
        plan = plan_to(wanted, sets)
    except MobilityError as exc:
        raise MobilityError("%s: %s" % (label, exc)) from None
    schedule = [s.params for s in plan.steps]
    names = [s.name for s in sets]
    sequence = [1 + names.index(s.controller) for s in plan.steps] if followers else None
    result = generate_steps(
        obj,
        schedule,
        kind="plan",
        at_once=True,
        built=built,
        followers=followers,
        sequence=sequence,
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
    done = PlanResult(
        action, plan, miss, len(followers), result.max_shortfall, result.shortfall_frames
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
