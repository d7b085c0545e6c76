"""Plan steps of the armature's controller to a target placement and bake them (the paper's
"planners ... pick the best controller for a placement", here on the clip's own controller)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..core.clip import ClipError
from ..core.deform import ParameterLimits
from ..core.planner import Plan, StepSet, plan_to
from ..core.quality import VALID, QualityModel
from ..core.stream import ChainSettings, CyclePlan
from ..core.words import count
from .analysis import build_controller
from .deform import target_placement
from .steps import generate_steps

log = logging.getLogger(__name__)
SAMPLES = (13, 19, 7)  # stretch, turn, orientation samples over the controller's limits


@dataclass(frozen=True)
class PlanResult:
    action: object
    plan: Plan
    miss: tuple[float, float]  # (m, rad) between the baked chain's end and the target

    def describe(self) -> str:
        return "Baked '%s': %s planned in %.0f ms, ending %.1f mm and %.2f deg from %s" % (
            self.action.name,
            count(len(self.plan.steps), "step"),
            1000 * self.plan.seconds,
            1000 * self.miss[0],
            np.degrees(self.miss[1]),
            "the target",
        )


def _local(origin: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(x right, y forward, yaw) of ground frame `frame` in ground frame `origin`."""
    rel = np.linalg.inv(origin) @ frame
    return np.array([rel[0, 3], rel[1, 3], np.arctan2(rel[1, 0], rel[0, 0])])


def step_set(controller, settings: ChainSettings = ChainSettings()) -> StepSet:
    """The controller's dark-blue steps as chained cycles take them: a grid over its limits,
    kept where the quality model finds them fully valid, each with the move the streamer makes
    (its heading closure included)."""
    cycle = CyclePlan.of(controller, settings)
    limits = ParameterLimits()
    lo, hi = limits.stretch_range(controller.path_length)
    grid = np.meshgrid(
        np.linspace(lo, hi, SAMPLES[0]),
        np.linspace(-limits.turn, limits.turn, SAMPLES[1]),
        np.linspace(-limits.orientation, limits.orientation, SAMPLES[2]),
        indexing="ij",
    )
    params = np.stack([g.ravel() for g in grid], axis=-1)
    model = QualityModel(controller)

    def quality_class(p: np.ndarray) -> np.ndarray:
        # the single-cycle deformation a chained cycle makes: its turn carries the closure
        return model.evaluate(p[..., 0], p[..., 1] + cycle.closure, p[..., 2]).classes

    params = params[quality_class(params) == VALID]

    def move(p) -> np.ndarray:
        track = cycle.advance((cycle.start_xy.copy(), 0.0, 0.0), 1, cycle.last, tuple(p))
        return _local(cycle.ground[0], cycle.ground_at(cycle.ground[0], track, cycle.last))

    def solve(target: np.ndarray) -> np.ndarray | None:
        """The exact parameters whose chained move lands on `target`: the controller's own
        inverse, then Newton steps on the streamer's move."""
        guess = controller.solve_placement(target, limits)
        if not guess.reachable:
            return None
        p = np.array([guess.stretch, guess.turn - cycle.closure, guess.orientation], dtype=float)
        scale = np.array([1e-4, 1e-5, 1e-5])
        for _ in range(4):
            error = move(p) - target
            error[2] = np.angle(np.exp(1j * error[2]))
            if np.abs(error).max() < 1e-9:
                break
            jac = np.stack(
                [(move(p + np.eye(3)[k] * scale[k]) - move(p)) / scale[k] for k in range(3)], 1
            )
            p = p - np.linalg.solve(jac, error)
        return p

    lo_hi = (
        np.array([lo, -limits.turn, -limits.orientation]),
        np.array([hi, limits.turn, limits.orientation]),
    )

    def valid(p: np.ndarray) -> bool:
        inside = np.all(p >= lo_hi[0] - 1e-9) and np.all(p <= lo_hi[1] + 1e-9)
        return bool(inside and quality_class(np.asarray(p)[None])[0] == VALID)

    return StepSet(
        name=controller.analysis.clip.name,
        params=params,
        moves=np.array([move(p) for p in params]).reshape(-1, 3),
        solve=solve,
        valid=valid,
        scale=np.array([controller.path_length, limits.turn, limits.orientation]),
    )


def plan_to_placement(
    obj, wanted, label: str = "the placement", report=None, built=None
) -> PlanResult:
    """Plan and bake `<action> [plan]` to a placement (x right, y forward, yaw) in the clip's
    start frame: the fewest dark-blue steps, the last one by the exact inverse."""
    built = built or build_controller(obj)
    controller = built.controller
    wanted = np.asarray(wanted, dtype=float)
    steps = step_set(controller)
    if not len(steps.params):
        raise ClipError(
            "'%s' has no fully valid (dark-blue) deformation to plan with"
            % controller.analysis.clip.name
        )
    try:
        plan = plan_to(wanted, [steps])
    except ClipError as exc:
        raise ClipError("%s: %s" % (label, exc)) from None
    schedule = [s.params for s in plan.steps]
    result = generate_steps(obj, schedule, kind="plan", at_once=True, built=built)
    end = _local(controller.trajectory.matrices()[0], result.end_ground)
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
    done = PlanResult(action, plan, miss)
    log.info("%s (%d placements expanded)", done.describe(), plan.expanded)
    if report is not None:
        report({"INFO"}, done.describe())
    return done


def plan_to_target(obj, target_obj, report=None) -> PlanResult:
    """Plan to an object's floor position facing its local +Y."""
    built = build_controller(obj)
    wanted = target_placement(built.controller, target_obj)
    return plan_to_placement(obj, wanted, "target '%s'" % target_obj.name, report, built)
