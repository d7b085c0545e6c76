"""The three trajectory deformations (stretch s, turn phi, final orientation psi), the forward
map to the end placement and its inverse. Vectorised over any number of parameter samples.

Per DESIGN section 2, with M = N - 1 displacements ``v_i = p_i - p_{i-1}`` and the share of
the motion done by frame i, ``k_i = w_1 + ... + w_i``: turn rotates ``v_i`` by ``k_i phi`` and
adds ``k_i phi`` to ``theta_i``; stretch adds ``s w_i v_i / |v_i|`` with ``sum(w_i) = 1``;
orientation adds ``(i / M) psi`` to ``theta_i``, the paper's even share, whatever the weights.

Weights: ``DISPLACEMENT`` (default) weights each frame by its share of the path,
``w_i = |v_i| / L``, so the path scales by ``(L + s) / L``, and frames that barely move (a step
from rest, the rest at its end) are neither pushed nor turned: a body standing on a planted foot
does not rotate over it while the path turns. ``UNIFORM`` is the paper's ``w_i = 1/M``
(``k_i = i / M``), right for steady walking, where both agree.

The final orientation stays even because it is meant to turn the body over its plants (the
paper's Figure 4 has stop steps valid at every orientation from -75 to +75 degrees): packed into
the frames that move, it doubles the body's yaw rate there and the joints' frame-to-frame change
exceeds the capture's own (the stop step's orientation map loses all its dark blue).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import MobilityError
from .rotations import turn_angle
from .trajectory import GroundTrajectory, relative_placement

STRETCH_WEIGHTINGS = ("DISPLACEMENT", "UNIFORM")


@dataclass(frozen=True)
class ParameterLimits:
    """Box of allowed parameters: stretch as a fraction of the path length, angles in radians."""

    stretch_min: float = -0.9
    stretch_max: float = 1.0
    turn: float = np.pi / 2
    orientation: float = np.radians(75)

    def stretch_range(self, path_length: float) -> tuple[float, float]:
        return self.stretch_min * path_length, self.stretch_max * path_length

    def check(self, stretch, turn, orientation, path_length: float) -> None:
        """MobilityError naming the parameter and its range when any value lies outside the box
        (the controller's own: what its maps cover); values may be arrays."""
        lo, hi = self.stretch_range(path_length)
        for label, value, low, high, unit in (
            ("stretch", stretch, lo, hi, 1.0),
            ("turn", turn, -self.turn, self.turn, np.pi / 180),
            ("orientation", orientation, -self.orientation, self.orientation, np.pi / 180),
        ):
            value = np.asarray(value, dtype=float)  # the methods: np.all costs twice as much
            if not np.isfinite(value).all():
                raise MobilityError("%s must be a finite number" % label)
            eps = 1e-6 * max(1.0, abs(high))  # a float32 property lands just past the end
            if (value < low - eps).any() or (value > high + eps).any():
                worst = value.flat[np.argmax(np.abs(value))]
                units = "m" if unit == 1.0 else "deg"
                raise MobilityError(
                    "%s %.4g %s is outside this clip's range, %.4g to %.4g %s%s"
                    % (
                        label,
                        worst / unit,
                        units,
                        low / unit,
                        high / unit,
                        units,
                        " (%d%% to %d%% of its %.3g m path)"
                        % (100 * self.stretch_min, 100 * self.stretch_max, path_length)
                        if label == "stretch"
                        else "",
                    )
                )


def _rotate(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


@dataclass(frozen=True)
class TrajectoryShape:
    """What the deformations need of a trajectory, computed once."""

    start_xy: np.ndarray  # (2,)
    theta: np.ndarray  # (N,)
    displacements: np.ndarray  # (M, 2)
    weights: np.ndarray  # (M,) stretch weights, summing to 1
    units: np.ndarray  # (M, 2) unit displacement directions (0 where the root stands still)
    fractions: np.ndarray  # (M,) k_i, the share of the motion done by frame i (ends at 1)
    path_length: float
    even_fractions: np.ndarray  # (M,) i / M: the share of the final orientation by frame i

    @classmethod
    def of(cls, traj: GroundTrajectory, weighting: str = "DISPLACEMENT") -> TrajectoryShape:
        if weighting not in STRETCH_WEIGHTINGS:
            raise MobilityError("unknown stretch weighting %r" % weighting)
        v = np.diff(traj.xy, axis=0)
        lengths = np.linalg.norm(v, axis=-1)
        total = float(lengths.sum())
        m = len(v)
        if m < 1:
            raise MobilityError("a trajectory needs at least two frames")
        if weighting == "DISPLACEMENT" and total > 1e-6:
            weights = lengths / total
        else:
            weights = np.full(m, 1.0 / m)
        units = np.divide(v, lengths[:, None], out=np.zeros_like(v), where=lengths[:, None] > 1e-9)
        fractions = np.cumsum(weights)
        fractions /= fractions[-1]  # exactly 1 at the end: the end yaw is theta_N + phi + psi
        even = np.arange(1, m + 1) / m
        return cls(traj.xy[0].copy(), traj.theta.copy(), v, weights, units, fractions, total, even)

    def displacement_terms(self, turn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame (A_i, B_i), (..., M, 2), with deformed ``v'_i = A_i + s B_i``."""
        angle = np.asarray(turn, dtype=float)[..., None] * self.fractions
        a = _rotate(self.displacements, angle)
        b = _rotate(self.weights[:, None] * self.units, angle)
        return a, b


def check_parameters(stretch, turn, orientation, path_length: float) -> None:
    for label, value in (("stretch", stretch), ("turn", turn), ("orientation", orientation)):
        if not np.isfinite(value).all():
            raise MobilityError("%s must be a finite number" % label)
    if (np.asarray(stretch) <= -path_length).any():
        raise MobilityError(
            "stretch %.3f m would shrink the %.3f m path to nothing or reverse it; "
            "use more than %.3f m" % (np.min(stretch), path_length, -path_length)
        )
    for label, value in (("turn", turn), ("orientation", orientation)):
        if (np.abs(value) > 2 * np.pi).any():
            raise MobilityError("%s beyond 360 degrees is not meaningful for one cycle" % label)


def deform_trajectory(shape: TrajectoryShape, stretch, turn, orientation) -> GroundTrajectory:
    """Deformed trajectories for parameter arrays of a common shape (...,): xy (..., N, 2)."""
    stretch, turn, orientation = np.broadcast_arrays(
        *(np.asarray(p, dtype=float) for p in (stretch, turn, orientation))
    )
    check_parameters(stretch, turn, orientation, shape.path_length)
    a, b = shape.displacement_terms(turn)
    v = a + stretch[..., None, None] * b
    xy = np.concatenate(
        [
            np.broadcast_to(shape.start_xy, v[..., :1, :].shape),
            shape.start_xy + np.cumsum(v, axis=-2),
        ],
        axis=-2,
    )
    turned = turn[..., None] * shape.fractions + orientation[..., None] * shape.even_fractions
    extra = np.concatenate([np.zeros(stretch.shape + (1,)), turned], axis=-1)
    return GroundTrajectory(xy=xy, theta=shape.theta + extra)


def end_placement(shape: TrajectoryShape, stretch, turn, orientation) -> np.ndarray:
    """(x right, y forward, theta) of the deformed last frame in the start frame: (..., 3)."""
    stretch, turn, orientation = np.broadcast_arrays(
        *(np.asarray(p, dtype=float) for p in (stretch, turn, orientation))
    )
    # the summed displacement terms (``displacement_terms``) as complex numbers: one turn per
    # frame and sample for both sums, and a product for each instead of (..., M, 2) arrays
    # per distinct turn (a map's grid has one per row of stretches), then spread over them
    turns, which = np.unique(turn, return_inverse=True)
    spin = np.exp(1j * (turns[:, None] * shape.fractions))
    moves = shape.displacements[:, 0] + 1j * shape.displacements[:, 1]
    pushes = shape.weights * (shape.units[:, 0] + 1j * shape.units[:, 1])
    # summed, not ``spin @ moves``: a product that large goes to BLAS, whose threads then spin
    # on the other core for a tenth of a second (as much CPU as a 64 x 64 map's own work)
    which = which.reshape(turn.shape)
    end = (spin * moves).sum(axis=-1)[which] + stretch * (spin * pushes).sum(axis=-1)[which]
    end_xy = shape.start_xy + np.stack([end.real, end.imag], axis=-1)
    end_theta = shape.theta[-1] + turn + orientation
    return relative_placement(shape.start_xy, shape.theta[0], end_xy, end_theta)


@dataclass(frozen=True)
class PlacementSolution:
    stretch: np.ndarray  # metres
    turn: np.ndarray  # radians
    orientation: np.ndarray  # radians
    reachable: np.ndarray  # bool: the target is reached within the limits
    placement: np.ndarray  # (..., 3) the placement these parameters reach


def solve_placement(
    shape: TrajectoryShape,
    target,
    limits: ParameterLimits = ParameterLimits(),
    resolution: int = 1441,
) -> PlacementSolution:
    """Parameters that put the end placement at `target` (..., 3) in the start frame.

    End position is ``A(phi) + s B(phi)``: for each turn on a fine grid the best stretch is a
    projection, the exact turn is refined between grid points by the secant method, and the
    orientation takes up the remaining yaw. Targets out of the limits get the nearest reachable
    position (within the grid) and ``reachable = False``.
    """
    target = np.asarray(target, dtype=float)
    if not np.all(np.isfinite(target)):
        raise MobilityError("target placement must be finite")
    c0, s0 = np.cos(shape.theta[0]), np.sin(shape.theta[0])
    world = np.stack(
        [c0 * target[..., 0] - s0 * target[..., 1], s0 * target[..., 0] + c0 * target[..., 1]],
        axis=-1,
    )  # offset from start
    s_lo, s_hi = limits.stretch_range(shape.path_length)
    grid = np.linspace(-limits.turn, limits.turn, resolution)
    a, b = shape.displacement_terms(grid)
    a, b = a.sum(-2), b.sum(-2)  # (G, 2)
    flat = world.reshape(-1, 2)

    def best_stretch(phi):
        aa, bb = shape.displacement_terms(phi)
        aa, bb = aa.sum(-2), bb.sum(-2)
        d = flat - aa
        s = np.einsum("ij,ij->i", d, bb) / np.einsum("ij,ij->i", bb, bb)
        return s, aa, bb

    d = flat[:, None, :] - a[None]  # (T, G, 2)
    bb = np.einsum("gj,gj->g", b, b)
    s_grid = np.clip(np.einsum("tgj,gj->tg", d, b) / bb, s_lo, s_hi)
    miss = np.linalg.norm(d - s_grid[..., None] * b, axis=-1)  # (T, G)
    cross = b[None, :, 0] * d[..., 1] - b[None, :, 1] * d[..., 0]

    # Exact roots: sign changes of the cross product, refined; pick the smallest |turn|.
    change = np.signbit(cross[:, :-1]) != np.signbit(cross[:, 1:])
    cost = np.where(change, np.abs(grid[:-1]), np.inf)
    k = np.argmin(cost, axis=1)
    has_root = np.isfinite(cost[np.arange(len(flat)), k])
    lo, hi = grid[k], grid[k + 1]
    f_lo, f_hi = cross[np.arange(len(flat)), k], cross[np.arange(len(flat)), k + 1]
    phi = lo - f_lo * (hi - lo) / np.where(f_hi != f_lo, f_hi - f_lo, 1.0)
    for _ in range(4):  # secant steps on r(phi) = B x (T - A)
        s_phi, aa, bbb = best_stretch(phi)
        r = bbb[:, 0] * (flat - aa)[:, 1] - bbb[:, 1] * (flat - aa)[:, 0]
        step = 1e-6
        _, aa2, bb2 = best_stretch(phi + step)
        r2 = bb2[:, 0] * (flat - aa2)[:, 1] - bb2[:, 1] * (flat - aa2)[:, 0]
        slope = np.where(np.abs(r2 - r) > 1e-15, (r2 - r) / step, np.inf)
        phi = np.clip(phi - r / slope, lo - (hi - lo), hi + (hi - lo))
    s_phi, _, _ = best_stretch(phi)
    exact = has_root & (s_phi >= s_lo) & (s_phi <= s_hi) & (np.abs(phi) <= limits.turn)

    nearest = np.argmin(miss, axis=1)
    turn = np.where(exact, phi, grid[nearest])
    stretch = np.where(exact, s_phi, s_grid[np.arange(len(flat)), nearest])
    base_yaw = shape.theta[-1] - shape.theta[0]
    orientation_wanted = turn_angle(target.reshape(-1, 3)[:, 2] - base_yaw - turn)
    orientation = np.clip(orientation_wanted, -limits.orientation, limits.orientation)
    reachable = exact & (orientation == orientation_wanted)
    shape_out = target.shape[:-1]
    stretch, turn, orientation = (x.reshape(shape_out) for x in (stretch, turn, orientation))
    return PlacementSolution(
        stretch,
        turn,
        orientation,
        reachable.reshape(shape_out),
        end_placement(shape, stretch, turn, orientation),
    )
