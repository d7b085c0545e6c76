"""Analytic two-bone leg IK. No iteration.

Public functions take vectors (..., 3) and rotations (..., 3, 3), as the rest of core; the
kernels the leg and arm solves run on (``legs.solve_joints_cf``, ``arm``) are the ``*_cf`` ones,
on the component-first layout of ``_cf``.

The knee stays in the original leg plane: the plane of the hip, knee and ankle before IK,
turned about the hip to contain the target (its normal is kept). Taking the knee side from the
original knee's offset to the new hip-target line instead flips the knee when the original
leg is nearly straight and the target moves across it.

Targets beyond the original leg's extension are reached softly: the last few per cent to full
extension ease out exponentially (a hard clamp snaps the knee), and what is left over is the
shortfall, the paper's IK error; the original pose itself is always reproduced exactly.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from ._cf import (
    aos,
    aos_matrix,
    cross,
    dot,
    length,
    mm,
    normalize,
    partial_rotation_cf,
    soa,
    soa_matrix,
    stacked,
)

SOFT_ZONE = 0.03  # of the leg length below full extension where the reach eases out
# Bias toward the foot's forward direction, metres: decides the plane only for a perfectly
# straight original leg, far below the 1 mm the result is checked at otherwise.
_STRAIGHT_LEG_BIAS = 1e-6


def partial_rotation(rot: np.ndarray, weight) -> np.ndarray:
    """Rotations (..., 3, 3) taken only `weight` (...) of the way from identity, on their axis
    and angle (the turns blended here stay well below 180 degrees). Weight 0 gives the identity
    exactly."""
    return aos_matrix(partial_rotation_cf(soa_matrix(rot), weight))


def solve_two_bone(hip, upper, lower, straight, normal, target):
    """(knee, ankle, shortfall) for an ankle target, vectors (..., 3), knee in the plane of
    `normal` through the hip and the target (``solve_two_bone_cf``)."""
    hip, normal, target = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (hip, normal, target))
    )
    knee, ankle, shortfall, _ = solve_two_bone_cf(
        soa(hip), upper, lower, straight, soa(normal), soa(target)
    )
    return aos(knee), aos(ankle), shortfall


def _perpendicular(v, axis):
    return v - dot(v, axis) * axis


def leg_plane_normal_cf(hip, knee, ankle, forward):
    """Unit normal of the leg plane: hip-to-ankle x the knee's side of that line (toward the
    foot's forward direction for a perfectly straight leg)."""
    d = normalize(ankle - hip)
    side = _perpendicular(knee - hip + _STRAIGHT_LEG_BIAS * normalize(forward), d)
    return cross(d, normalize(side))


def _soft_reach(dist, start, soft):
    """How far the ankle goes toward a target `dist` from the hip: all the way up to the
    original extension (or the soft zone short of full: `start`), then easing exponentially
    toward full extension, `soft` beyond it (``two_bone_terms``). A hard clamp at full
    extension snaps the knee straight and back."""
    beyond = np.maximum(dist - start, 0.0)
    return np.where(dist <= start, dist, start + soft * (1.0 - np.exp(-beyond / soft)))


def two_bone_terms(upper, lower, straight, zone=SOFT_ZONE) -> tuple:
    """What ``solve_two_bone_cf`` derives of the bones' lengths alone (the same for every
    solve of a carried leg, so made once there): the soft zone's start and width
    (``_soft_reach``), the least reach, upper^2 and upper^2 - lower^2."""
    full = upper + lower
    start = np.minimum(np.maximum(straight, full * (1.0 - zone)), full)
    soft = np.maximum(full - start, 1e-9)
    return start, soft, np.abs(upper - lower) + 1e-9, upper**2, upper**2 - lower**2


def solve_two_bone_cf(hip, upper, lower, straight, normal, target, terms=None):
    """(knee, ankle, shortfall, normal) for an ankle target, in the plane of `normal` through
    the hip: the ankle ends at the target when reachable, misses it by the shortfall (metres)
    otherwise; the returned normal is the solved leg plane's (hip-to-target x knee side).

    upper, lower: the thigh's and the shin's lengths; straight: the original hip-ankle
    distance (reached exactly, the soft zone starts no earlier); normal: the original leg
    plane's (``leg_plane_normal_cf``), which keeps the original knee's side; terms: their
    ``two_bone_terms`` when the caller has them.
    """
    if (kernel := kernels.get("two_bone")) is not None:
        return kernels.two_bone(kernel, hip, upper, lower, straight, normal, target, SOFT_ZONE)
    start, soft, least, upper2, difference = (
        two_bone_terms(upper, lower, straight) if terms is None else terms
    )
    to_target = target - hip
    dist = length(to_target)
    d = to_target / np.where(dist > 1e-12, dist, 1.0)
    reach = np.maximum(_soft_reach(dist, start, soft), least)
    pole = normalize(cross(normal, d))
    along = (difference + reach**2) / (2 * reach)
    height = np.sqrt(np.maximum(upper2 - along**2, 0.0))
    return hip + along * d + height * pole, hip + reach * d, np.abs(dist - reach), cross(d, pole)


def aligning_rotation_cf(from_dir, from_normal, to_dir, to_normal, before=None):
    """Rotation taking the frame (from_dir, from_normal) onto (to_dir, to_normal): frames of
    columns (x, z x x, z), x along the direction and z the normal made perpendicular to it.
    `to_normal` must already be a unit vector perpendicular to `to_dir`, as the solved leg
    plane's normal is to both bones (``solve_two_bone_cf``); `before`: the from-frames
    (``aligning_frames``) when the caller has them."""
    if (kernel := kernels.get("aligning")) is not None:
        return kernels.aligning(kernel, from_dir, from_normal, to_dir, to_normal)
    if before is None:
        before = aligning_frames(from_dir, from_normal)
    x = normalize(to_dir)
    after = stacked([x, cross(to_normal, x), to_normal], 1)  # (to_normal broadcast)
    return mm(after, before.swapaxes(0, 1))


def aligning_frames(direction, normal):
    """The frames (3, 3, ...) ``aligning_rotation_cf`` turns from: columns (x, z x x, z), x
    along `direction` and z `normal` made perpendicular to it."""
    x = normalize(direction)
    z = normalize(_perpendicular(normal, x))
    return np.stack([x, cross(z, x), z], axis=1)
