"""Lean into turns: the body banks into a curved path by the angle a walker needs there.

On a curve of radius r at speed v a walker leans inward by ``atan(v^2 / (g r)) = atan(v omega
/ g)`` (4 deg at 1.1 m/s on a 1.7 m radius); `lean` scales it (0 keeps the capture, 1 is the
physical lean, 2 twice it). ``v omega`` is the lateral (centripetal) acceleration of the
deformed root trajectory, smoothed over one cycle: from the ground positions one cycle before,
at and one cycle after each frame (``p_{i-M}, p_i, p_{i+M}``), which cancels the gait's own
sway and speed changes and is exact on the circle that chained turning cycles trace. The
travel direction is the chord from ``p_{i-M}`` to ``p_{i+M}``; a turn of the facing alone
(final orientation) does not curve the path and does not lean.

The bank is a rotation about the travel direction through a pivot on the ground: the ball of
the support foot, or the point between the balls weighted by the feet's IK weights (the foot
phases), so that the planted feet keep their distance to the hips and the leg IK keeps the
plants. It acts on the body (every bone the deformation carries) on the left of the ground
delta ``D_i``; the plants themselves stay the unleaned ``D_c P``.
"""

from __future__ import annotations

import numpy as np

from .errors import MobilityError
from .legs import run_stages

GRAVITY = 9.81  # m/s^2
LEAN_RANGE = (0.0, 2.0)
_STILL = 1e-6  # m: a chord shorter than this has no travel direction


def check_lean(lean) -> float:
    """The lean factor as a float; MobilityError naming the range when it is not a finite number
    in 0..2."""
    value = float(lean)
    lo, hi = LEAN_RANGE
    if not np.isfinite(value):
        raise MobilityError("lean must be a finite number (0 keeps the capture, 1 is physical)")
    if not lo - 1e-6 <= value <= hi + 1e-6:
        raise MobilityError(
            "lean %.4g is outside %g to %g (0 keeps the capture, 1 is the physical lean)"
            % (value, lo, hi)
        )
    return value


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def lateral_acceleration(before, here, after, span):
    """(v omega (..., N) m/s^2, + = toward the left; travel direction (..., N, 2)) of ground
    positions (..., N, 2) at each frame and one `span` (s, broadcasting over the leading axes)
    before and after it.

    The change of the chords ``(p_{i+1} - p_i) - (p_i - p_{i-1})`` across the travel
    direction, over span^2, is the acceleration averaged over two spans; on a circle it falls
    short of ``v^2 / r`` by ``sinc^2`` of half the chords' angle, which is put back (that
    angle held within 90 degrees, where one chord is tiny and the angle noise)."""
    first, second = here - before, after - here
    chord = first + second
    size = np.linalg.norm(chord, axis=-1, keepdims=True)
    direction = np.divide(chord, size, out=np.zeros_like(chord), where=size > _STILL)
    across = _cross(direction, second - first)
    half = 0.5 * np.arctan2(_cross(first, second), np.sum(first * second, axis=-1))
    half = np.clip(half, -np.pi / 4, np.pi / 4)
    safe = np.where(np.abs(half) > 1e-9, half, 1.0)
    arc = np.where(np.abs(half) > 1e-9, safe / np.sin(safe), 1.0)
    span = np.asarray(span, dtype=float)[..., None]
    return across * arc**2 / span**2, direction


def cycle_neighbours(xy, theta, continues: bool):
    """(p_{i-M}, p_{i+M}), each (..., N, 2), for one deformed cycle's ground positions xy
    (..., N, 2) and yaw theta (..., N): a gait cycle (`continues`) is continued by itself (the
    chained cycle before and after with the same parameters: the planar move from its first
    ground frame to its last); a step has rest on both sides (its end positions held)."""
    if not continues:
        return (
            np.broadcast_to(xy[..., :1, :], xy.shape),
            np.broadcast_to(xy[..., -1:, :], xy.shape),
        )
    turn = (theta[..., -1] - theta[..., 0])[..., None]
    start, end = xy[..., :1, :], xy[..., -1:, :]
    return _turned(xy - end, -turn) + start, _turned(xy - start, turn) + end


def _turned(v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def support_pivot(xy, floor: float, balls, weights):
    """(..., N, 3) the ground point the body banks about: the balls of the feet (..., N, 3)
    each, where their plants put them) weighted by the feet's IK weights (N,) each; where the
    weights add up to less than 1 (both feet in the air), the rest of the weight is the root's
    ground point (xy (..., N, 2) at the floor height)."""
    root = np.concatenate([xy, np.full(xy.shape[:-1] + (1,), float(floor))], axis=-1)
    total = np.maximum(sum(weights), 1.0)[..., None]
    return root + sum(w[..., None] * (b - root) for b, w in zip(balls, weights)) / total


def lean_turns(lean: float, before, here, after, span, pivot) -> np.ndarray:
    """(..., N, 4, 4) the banks ``T(pivot) R(direction, -angle) T(-pivot)``, applied on the left
    of the ground deltas: the body turned about the travel direction by ``lean * atan(v omega
    / g)`` toward the inside of the curve (``lateral_acceleration``)."""
    accel, direction = lateral_acceleration(before, here, after, span)
    angle = -lean * np.arctan(accel / GRAVITY)  # a left curve tilts up toward the left
    axis = np.concatenate([direction, np.zeros(direction.shape[:-1] + (1,))], axis=-1)
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    k = np.zeros(axis.shape + (3,))  # the cross-product matrix of the axis
    k[..., 0, 2], k[..., 1, 2] = axis[..., 1], -axis[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -axis[..., 1], axis[..., 0]
    rotation = np.eye(3) + s * k + (1 - c) * (k @ k)
    out = np.zeros(here.shape[:-1] + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = pivot - np.einsum("...ij,...j->...i", rotation, pivot)
    out[..., 3, 3] = 1.0
    return out


def plant_balls(plants, balls) -> np.ndarray:
    """(..., N, 3) where a foot's plants (..., N, 4, 4), the ``D_c`` of each frame's plant,
    put its captured ball (N, 3)."""
    return np.einsum("...ij,...j->...i", plants[..., :3, :3], balls) + plants[..., :3, 3]


def banked_deltas(lean: float, deltas, here, before, after, span, floor, feet) -> np.ndarray:
    """The deltas (..., N, 4, 4) with the bank on their left (``lean_turns``): ground positions
    here (..., N, 2) and one cycle before and after, `span` the cycle's duration (s), `feet`
    one (plants (..., N, 4, 4), captured balls (N, 3), IK weights (N,)) per foot."""
    return run_stages(banked_stages(lean, deltas, here, before, after, span, floor, feet))


def banked_stages(lean: float, deltas, here, before, after, span, floor, feet):
    """``banked_deltas`` as a generator of two stages (the pivot, the bank) that returns them:
    a stream runs them on different steps (``legs.solve_leg_stages``)."""
    balls = [plant_balls(plants, ball) for plants, ball, _ in feet]
    pivot = support_pivot(here, floor, balls, [w for _, _, w in feet])
    yield
    return lean_turns(lean, before, here, after, span, pivot) @ deltas
