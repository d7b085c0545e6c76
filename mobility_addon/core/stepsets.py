"""The controllers' dark-blue steps as the planner takes them (``core.planner.StepSet``): the
fully valid deformations of a controller, each with the move the streamer makes."""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from .deform import ParameterLimits
from .planner import SPREAD_ORDER, StepSet, spread
from .quality import VALID
from .rotations import affine_inverse, inverse3, steady_arctan2, turn_angle
from .sampling import QualityModel
from .stream import ChainSettings, CyclePlan, heading_closure

SAMPLES = (13, 19, 7)  # stretch, turn, orientation samples over the controller's limits
NEWTON_STEPS = 6
# The dark-blue samples of the last few controllers, by what they are made from: finding them
# is most of a step set's cost (a quarter second), and a plan, a curve and a door in a row on
# one clip need the same ones.
_FOUND: OrderedDict[bytes, np.ndarray] = OrderedDict()
FOUND_KEPT = 8


def _made_from(controller, settings: ChainSettings) -> bytes:
    """A digest of everything a controller's quality classes and chained moves come from: its
    cycle's bones and ground trajectory, contacts, frame rate, size, legs and carrier, and the
    analysis and chain settings (a changed key, marker or setting is another digest)."""
    a = controller.analysis
    h = hashlib.sha256()
    for array in (controller.world, controller.trajectory.xy, controller.trajectory.theta):
        h.update(np.ascontiguousarray(array, dtype=float).tobytes())
    described = (
        controller.contacts.intervals,
        controller.clip.fps,
        a.leg_length,
        sorted(a.bone_map.items()),
        controller.clip.skeleton.names,
        a.carrier,
        a.carrier_bone,
        a.settings,
        settings,
    )
    h.update(repr(described).encode())
    return h.digest()


def local_placement(origin: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(x right, y forward, yaw) of ground frame `frame` in ground frame `origin`."""
    return placement(affine_inverse(origin) @ frame)


def placement(rel: np.ndarray) -> np.ndarray:
    """(x right, y forward, yaw) of a ground frame relative to another (4, 4)."""
    return np.array([rel[0, 3], rel[1, 3], np.arctan2(rel[1, 0], rel[0, 0])])


def step_set(
    controller,
    settings: ChainSettings = ChainSettings(),
    dark_blue: np.ndarray | None = None,
    name: str = "",
    ends: tuple[str | None, str | None] = (None, None),
    refused: frozenset[str] = frozenset(),
) -> StepSet:
    """The controller's dark-blue steps as chained cycles take them: a grid over its limits,
    kept where the quality model finds them fully valid (or `dark_blue`, (S, 3) parameters of
    a single-cycle deformation as the maps and a library hold them), each with the move the
    streamer makes (its heading closure included). `name`, `ends` (its support at its ends) and
    `refused` (the controllers that may not follow it): a library entry's."""
    cycle = CyclePlan.of(controller, settings)
    limits = ParameterLimits()
    lo, hi = limits.stretch_range(controller.path_length)
    model = QualityModel.of(controller)

    def quality_class(p: np.ndarray) -> np.ndarray:
        # the single-cycle deformation a chained cycle makes: its turn carries the closure
        return model.classes(p[..., 0], p[..., 1] + cycle.closure, p[..., 2])

    if dark_blue is None:
        key = _made_from(controller, settings)
        if key not in _FOUND:
            grid = np.meshgrid(
                np.linspace(lo, hi, SAMPLES[0]),
                np.linspace(-limits.turn, limits.turn, SAMPLES[1]),
                np.linspace(-limits.orientation, limits.orientation, SAMPLES[2]),
                indexing="ij",
            )
            params = np.stack([g.ravel() for g in grid], axis=-1)
            _FOUND[key] = params[quality_class(params) == VALID]
            while len(_FOUND) > FOUND_KEPT:
                _FOUND.popitem(last=False)
        _FOUND.move_to_end(key)
        params = _FOUND[key].copy()
    else:
        params = np.asarray(dark_blue, dtype=float).reshape(-1, 3) - [0.0, cycle.closure, 0.0]

    def moves_of(p: np.ndarray) -> np.ndarray:
        """(K, 3) the placements the streamer's cycle ends at with parameters (K, 3)."""
        track = cycle.advance_many((cycle.start_xy.copy(), 0.0, 0.0), 1, cycle.last, p)
        rel = cycle.ground_inv[0] @ cycle.grounds_at(cycle.ground[0], track, cycle.last)
        return np.stack(
            [rel[:, 0, 3], rel[:, 1, 3], steady_arctan2(rel[:, 1, 0], rel[:, 0, 0])], -1
        )

    scale = np.array([1e-4, 1e-5, 1e-5])
    nudges = np.concatenate([np.zeros((1, 3)), np.eye(3) * scale[:, None]])

    def newton(p: np.ndarray, target: np.ndarray) -> np.ndarray | None:
        """Newton steps on the streamer's move from `p`; None when they do not land. Each
        step moves `p` and its three nudges (for the Jacobian) in one go."""
        for _ in range(NEWTON_STEPS):
            moved = moves_of(p + nudges)
            error = moved[0] - target
            error[2] = np.angle(np.exp(1j * error[2]))
            if np.abs(error).max() < 1e-9:
                return p
            # column k: nudge k's change (C order: the inverse's sums depend on the layout)
            jac = np.ascontiguousarray(((moved[1:] - moved[0]) / scale[:, None]).T)
            p = p - inverse3(jac) @ error
        return None

    moves = moves_of(params).reshape(-1, 3)
    lo_hi = (
        np.array([lo, -limits.turn, -limits.orientation]),
        np.array([hi, limits.turn, limits.orientation]),
    )

    def within_limits(p: np.ndarray) -> np.ndarray:
        return np.all((p >= lo_hi[0] - 1e-9) & (p <= lo_hi[1] + 1e-9), axis=-1)

    def nearest_sample(target: np.ndarray) -> np.ndarray:
        """The dark-blue parameters whose move lands nearest `target` (yaw weighed by the
        stride: a radian of facing counts as a path length)."""
        yaw = turn_angle(moves[:, 2] - target[2])
        gap = np.hypot(*(moves[:, :2] - target[:2]).T) + controller.path_length * np.abs(yaw)
        return params[int(np.argmin(gap))]

    def solve(target: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray | None:
        """The exact parameters whose chained move lands on `target`: Newton steps on the
        streamer's move from `guess` (a dark-blue sample's parameters near it) or, without one,
        from the dark-blue sample landing nearest (kept within the limits, where the inverse
        finds the same root); else from the controller's own inverse (several Newton solves'
        cost, so the fallback)."""
        target = np.asarray(target, dtype=float)
        start = nearest_sample(target) if guess is None and len(params) else guess
        if start is not None:
            found = newton(np.array(start, dtype=float), target)
            if found is not None and (guess is not None or within_limits(found)):
                return found
        inverse = controller.solve_placement(target, limits)
        if not inverse.reachable:
            return None
        p = [inverse.stretch, inverse.turn - cycle.closure, inverse.orientation]
        return newton(np.array(p, dtype=float), target)

    def valid_many(p: np.ndarray) -> np.ndarray:
        """(K,) whether each of the parameters (K, 3) is dark blue: one quality evaluation of
        those within the limits (a single evaluation costs most of what a batch does)."""
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        out = within_limits(p)
        if out.any():
            out[out] = quality_class(p[out]) == VALID
        return out

    steps = StepSet(
        name=name or controller.analysis.clip.name,
        params=params,
        moves=moves,
        solve=solve,
        valid_many=valid_many,
        scale=np.array([controller.path_length, limits.turn, limits.orientation]),
        first=ends[0],
        last=ends[1],
        refused=frozenset(refused),
    )
    spread(steps, SPREAD_ORDER)  # the planner's order of its moves, found once with the set
    return steps


def single_cycle_parameters(steps: StepSet, controller) -> np.ndarray:
    """(S, 3) a step set's parameters as a single-cycle deformation takes them (the maps' and
    a library's convention): the streamer's turn with the heading closure added."""
    return steps.params + [0.0, heading_closure(controller), 0.0]
