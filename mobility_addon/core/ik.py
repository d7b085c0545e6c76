"""Analytic two-bone leg IK, vectorised over any leading axes. No iteration.

The knee stays in the original leg plane: the plane of the hip, knee and ankle before IK,
turned about the hip to contain the target (its normal is kept). Taking the knee side from the
original knee's offset to the new hip-target line instead flips the knee when the original
leg is nearly straight and the target moves across it.

Targets beyond the original leg's extension are reached softly: the last few per cent to full
extension ease out exponentially (a hard clamp snaps the knee), and what is left over is the
shortfall, the paper's IK error; the original pose itself is always reproduced exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOFT_ZONE = 0.03  # of the leg length below full extension where the reach eases out
# Bias toward the foot's forward direction, metres: decides the plane only for a perfectly
# straight original leg, far below the 1 mm the result is checked at otherwise.
_STRAIGHT_LEG_BIAS = 1e-6


def _length(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross without its per-call overhead, which dominates on single frames."""
    return a[..., _YZX] * b[..., _ZXY] - a[..., _ZXY] * b[..., _YZX]


_YZX, _ZXY = [1, 2, 0], [2, 0, 1]


def _normalize(v: np.ndarray) -> np.ndarray:
    n = _length(v)[..., None]
    return v / np.where(n > 1e-12, n, 1.0)


def _perpendicular(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return v - np.sum(v * axis, axis=-1, keepdims=True) * axis


@dataclass(frozen=True)
class LegSolution:
    knee: np.ndarray  # (..., 3)
    ankle: np.ndarray  # (..., 3) where the ankle ends up (the target when reachable)
    shortfall: np.ndarray  # (...,) metres the ankle misses the target by
    normal: np.ndarray  # (..., 3) unit normal of the leg plane (hip-to-target x knee side)


def _knee_side(hip, knee0, direction, forward) -> np.ndarray:
    """Unit direction, perpendicular to `direction`, toward the original knee."""
    return _normalize(
        _perpendicular(knee0 - hip + _STRAIGHT_LEG_BIAS * _normalize(forward), direction)
    )


def leg_plane_normal(hip, knee, ankle, forward) -> np.ndarray:
    d = _normalize(ankle - hip)
    return _cross(d, _knee_side(hip, knee, d, forward))


def _soft_reach(dist, original, full, zone=SOFT_ZONE):
    """How far the ankle goes toward a target `dist` from the hip: all the way up to the
    original extension (or `zone` short of full), then easing exponentially toward full
    extension. A hard clamp at full extension snaps the knee straight and back."""
    start = np.minimum(np.maximum(original, full * (1.0 - zone)), full)
    soft = np.maximum(full - start, 1e-9)
    beyond = np.maximum(dist - start, 0.0)
    return np.where(dist <= start, dist, start + soft * (1.0 - np.exp(-beyond / soft)))


def solve_two_bone(hip, knee0, ankle0, target, forward) -> LegSolution:
    """Knee and ankle positions for an ankle target, keeping the original knee's side.

    hip, knee0, ankle0: the leg's joints before IK; forward: the foot's forward direction, used
    only when the original leg is perfectly straight.
    """
    upper = _length(knee0 - hip)
    lower = _length(ankle0 - knee0)
    to_target = target - hip
    dist = _length(to_target)
    d = _normalize(to_target)
    reach = _soft_reach(dist, _length(ankle0 - hip), upper + lower)
    reach = np.maximum(reach, np.abs(upper - lower) + 1e-9)
    shortfall = np.abs(dist - reach)
    normal = leg_plane_normal(hip, knee0, ankle0, forward)
    pole = _normalize(_cross(normal, d))
    along = (upper**2 - lower**2 + reach**2) / (2 * reach)
    height = np.sqrt(np.maximum(upper**2 - along**2, 0.0))
    knee = hip + along[..., None] * d + height[..., None] * pole
    ankle = hip + reach[..., None] * d
    return LegSolution(knee=knee, ankle=ankle, shortfall=shortfall, normal=_cross(d, pole))


def aligning_rotation(from_dir, from_normal, to_dir, to_normal) -> np.ndarray:
    """Rotation (..., 3, 3) taking the frame (from_dir, from_normal) onto (to_dir, to_normal)."""

    def frame(direction, normal):
        x = _normalize(direction)
        z = _normalize(_perpendicular(normal, x))
        return np.stack([x, _cross(z, x), z], axis=-1)

    return frame(to_dir, to_normal) @ np.swapaxes(frame(from_dir, from_normal), -1, -2)
