"""Preview Target without Blender: what a step or a plan to a target placement would do, cheap
enough to recompute whenever the target moves. Where each foot would touch down (the balls of
the feet, carried by the deformed ground frames, as the plants are: ``P' = G'_c G_c^-1 P``),
whether the target is reached, and the report line. The feet are those of the trajectory's
deformation without the leg IK's millimetres, and a plan's cycles without their eased joins."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .controller import Controller
from .deform import ParameterLimits
from .errors import MobilityError
from .grid import MapGrid
from .planner import plan_to
from .quality import CLASS_LABELS, NOT_COVERED, VALID
from .stepsets import StepSet
from .stream import heading_closure
from .trajectory import ground_matrices
from .words import count, placement_words

STEP, PLAN = "STEP", "PLAN"


@dataclass(frozen=True)
class TargetPreview:
    mode: str  # STEP (Step to Target) or PLAN (Plan to Target)
    wanted: np.ndarray  # (3,) the target placement (x right, y forward, yaw) in the start frame
    reachable: bool
    placement: np.ndarray  # (3,) where the result would end (the nearest reachable, if not)
    schedule: tuple  # per cycle (stretch m, turn rad, orientation rad)
    footprints: np.ndarray  # (K, 3) the balls of the feet at each touch-down, start frame
    cell: int  # the map's class under the target (NOT_COVERED: no map, or off it)
    message: str  # the report line

    @property
    def colour_known(self) -> bool:
        return self.cell != NOT_COVERED


def touch_downs(
    controller: Controller, params, closure: float = 0.0, joined: bool = False
) -> np.ndarray:
    """(K, 3) the balls of both feet where one cycle deformed by `params` (stretch, turn,
    orientation; the turn plus `closure`, as a chained cycle turns) touches down, in the
    cycle's start frame (x right, y forward, z up). A cycle `joined` to one before it has no
    touch-down on its first frame: that plant is the one carried across the join."""
    s, phi, psi = (float(v) for v in params)
    deltas, _ = controller.deltas(s, phi + closure, psi)
    to_start = controller.ground_inverse[0]
    out = []
    for chain in controller.chains:
        ball = chain.toe if chain.toe >= 0 else chain.foot
        frames = [a for a, _ in controller.contacts.intervals[chain.side] if a or not joined]
        if frames:
            out.append((to_start @ deltas[frames] @ controller.world[frames, ball])[:, :3, 3])
    return np.concatenate(out) if out else np.zeros((0, 3))


def cell_under(grid: MapGrid | None, classes: np.ndarray | None, xy) -> int:
    """The class (rows, cols) of the map cell holding `xy` (map frame), NOT_COVERED when off it."""
    if grid is None or classes is None:
        return NOT_COVERED
    row, col, inside = grid.locate(np.asarray(xy, dtype=float))
    return int(classes[row, col]) if inside else NOT_COVERED


def describe_cell(cell: int) -> str:
    if cell == NOT_COVERED:
        return "no map cell under the target"
    if cell == VALID:
        return "the target is on a dark-blue (fully valid) cell"
    return "the target is on a cell with %s" % CLASS_LABELS[cell]


def step_preview(
    controller: Controller,
    wanted,
    cell: int = NOT_COVERED,
    limits: ParameterLimits = ParameterLimits(),
) -> TargetPreview:
    """Step to Target's result for `wanted` (the cycle's start frame): one deformed cycle."""
    wanted = np.asarray(wanted, dtype=float)
    solution = controller.solve_placement(wanted, limits)
    params = (float(solution.stretch), float(solution.turn), float(solution.orientation))
    placement = np.asarray(solution.placement, dtype=float)
    reachable = bool(solution.reachable)
    if reachable:
        head = "Step to Target: reachable with stretch %+.2f m, turn %+.0f deg, orientation " \
            "%+.0f deg" % (params[0], np.degrees(params[1]), np.degrees(params[2]))  # fmt: skip
    else:
        head = "Step to Target: out of reach; the nearest reachable placement is %s" % (
            placement_words(*placement)
        )
    return TargetPreview(
        STEP,
        wanted,
        reachable,
        placement,
        (params,),
        touch_downs(controller, params),
        cell,
        "%s; %s" % (head, describe_cell(cell)),
    )


def plan_preview(
    wanted,
    sets: Sequence[StepSet],
    controllers: Mapping[str, Controller],
    cell: int = NOT_COVERED,
    accept=None,
) -> TargetPreview:
    """Plan to Target's result for `wanted` (the frame the plan starts in): its steps over
    `sets` (each named as its controller in `controllers`) and where their feet touch down.
    `accept` is the bake's check of a plan's joins (``planner.plan_to``), so the plan shown is
    the plan baked."""
    wanted = np.asarray(wanted, dtype=float)
    try:
        plan = plan_to(wanted, sets, accept=accept)
    except MobilityError as exc:
        return TargetPreview(
            PLAN, wanted, False, np.zeros(3), (), np.zeros((0, 3)), cell,
            "Plan to Target: %s; %s" % (exc, describe_cell(cell)),
        )  # fmt: skip
    feet, start = [], np.zeros(3)
    for k, step in enumerate(plan.steps):
        c = controllers[step.controller]
        local = touch_downs(c, step.params, heading_closure(c), joined=k > 0)
        at = ground_matrices(start[:2], np.asarray(start[2]))
        feet.append(local @ at[:3, :3].T + at[:3, 3])
        start = np.asarray(step.placement, dtype=float)
    end = plan.end
    miss = float(np.hypot(*(end[:2] - wanted[:2])))
    message = "Plan to Target: %s, planned in %.0f ms, ending %.1f mm from the target; %s" % (
        count(len(plan.steps), "step"),
        1000 * plan.seconds,
        1000 * miss,
        describe_cell(cell),
    )
    return TargetPreview(
        PLAN,
        wanted,
        True,
        end,
        tuple(tuple(s.params) for s in plan.steps),
        np.concatenate(feet) if feet else np.zeros((0, 3)),
        cell,
        message,
    )
