"""Analytic two-bone leg IK and the rotation algebra under it. No iteration.

Everything here is component-first: vectors (3, ...) and rotations (3, 3, ...), broadcasting
over the trailing axes. A batch of samples then runs on contiguous planes (S, N) (stacks of
small matrices are several times slower), a frame's two legs in few numpy calls, and the
constants of a batch (the original leg) broadcast as (3, 1, N) instead of being repeated.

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
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[[0, 1, 2], [1, 2, 0], [2, 0, 1]] = 1.0
_LEVI_CIVITA[[0, 1, 2], [2, 0, 1], [1, 2, 0]] = -1.0


def soa(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) -> (3, ...), a view (transpose: moveaxis costs more on a frame)."""
    return v.transpose(-1, *range(v.ndim - 1))


def aos(v: np.ndarray) -> np.ndarray:
    """Vectors (3, ...) -> (..., 3), a view."""
    return v.transpose(*range(1, v.ndim), 0)


def soa_matrix(m: np.ndarray) -> np.ndarray:
    """Matrices (..., 3, 3) -> (3, 3, ...), a view."""
    return m.transpose(-2, -1, *range(m.ndim - 2))


def as_matrices(m: np.ndarray) -> np.ndarray:
    """Rotations (3, 3, ...) -> (..., 3, 3), a view."""
    return m.transpose(*range(2, m.ndim), 0, 1)


def dot(a, b):
    return np.einsum("i...,i...->...", a, b)


def length(v):
    return np.sqrt(dot(v, v))


def normalize(v):
    n = length(v)
    return v / np.where(n > 1e-12, n, 1.0)


# einsum makes a product one numpy call, which is what counts for a frame's two legs; over many
# samples it is several times slower than sums on component planes, broadcasting the per-frame
# constants (the original leg) over the samples
_EINSUM_SIZE = 9 * 64  # elements of the larger operand: up to 64 rotations


def _few(a, b) -> bool:
    return max(np.size(a), np.size(b)) <= _EINSUM_SIZE


def cross(a, b):
    if _few(a, b):
        return np.einsum("ijk,j...,k...->i...", _LEVI_CIVITA, a, b)
    x = a[1] * b[2] - a[2] * b[1]
    return np.stack([x, a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def mv(m, v):
    """Rotations applied to vectors."""
    if _few(m, v):
        return np.einsum("ij...,j...->i...", m, v)
    return np.stack([m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2] for i in range(3)])


def mm(a, b):
    """Rotation products a b."""
    if _few(a, b):
        return np.einsum("ij...,jk...->ik...", a, b)
    return _product(a, b, False)


def mtm(a, b):
    """a^T b."""
    if _few(a, b):
        return np.einsum("ji...,jk...->ik...", a, b)
    return _product(a, b, True)


def _product(a, b, transpose_a: bool):
    """a b (or a^T b) plane by plane, reusing one temporary."""
    shape = np.broadcast_shapes(a.shape[2:], b.shape[2:])
    out = np.empty((3, 3) + shape)
    tmp = np.empty(shape)
    for i in range(3):
        row = [a[j, i] for j in range(3)] if transpose_a else [a[i, j] for j in range(3)]
        for k in range(3):
            o = out[i, k]
            np.multiply(row[0], b[0, k], out=o)
            np.multiply(row[1], b[1, k], out=tmp)
            o += tmp
            np.multiply(row[2], b[2, k], out=tmp)
            o += tmp
    return out


def inverse(m):
    """Inverses of 3x3 matrices (3, 3, ...): the rows are cross products of the columns over
    the determinant."""
    a, b, c = m[:, 0], m[:, 1], m[:, 2]
    rows = cross(np.stack([b, c, a], 1), np.stack([c, a, b], 1))
    return np.swapaxes(rows, 0, 1) / dot(a, rows[:, 0])


def rodrigues(axis, c, s):
    """Rotations about unit axes (3, ...) by angles of cosine c and sine s (...)."""
    t = 1.0 - c
    x, y, z = axis
    out = np.empty((3, 3) + np.shape(c))
    tx, ty, tz = t * x, t * y, t * z
    sx, sy, sz = s * x, s * y, s * z
    out[0, 0], out[1, 1], out[2, 2] = c + tx * x, c + ty * y, c + tz * z
    xy, xz, yz = tx * y, tx * z, ty * z
    out[0, 1], out[1, 0] = xy - sz, xy + sz
    out[0, 2], out[2, 0] = xz + sy, xz - sy
    out[1, 2], out[2, 1] = yz - sx, yz + sx
    return out


def partial_rotation(rot, weight):
    """`rot` taken only `weight` (...) of the way from identity, on its axis and angle (the
    turns blended here stay well below 180 degrees). Weight 0 gives the identity exactly."""
    skew = 0.5 * (rot[[2, 0, 1], [1, 2, 0]] - rot[[1, 2, 0], [2, 0, 1]])  # sin(angle) * axis
    sin = length(skew)
    angle = np.arctan2(sin, 0.5 * (np.einsum("ii...->...", rot) - 1.0)) * weight
    return rodrigues(skew / np.maximum(sin, 1e-12), np.cos(angle), np.sin(angle))


def _perpendicular(v, axis):
    return v - dot(v, axis) * axis


def leg_plane_normal(hip, knee, ankle, forward):
    """Unit normal of the leg plane: hip-to-ankle x the knee's side of that line (toward the
    foot's forward direction for a perfectly straight leg)."""
    d = normalize(ankle - hip)
    side = _perpendicular(knee - hip + _STRAIGHT_LEG_BIAS * normalize(forward), d)
    return cross(d, normalize(side))


def _soft_reach(dist, original, full, zone=SOFT_ZONE):
    """How far the ankle goes toward a target `dist` from the hip: all the way up to the
    original extension (or `zone` short of full), then easing exponentially toward full
    extension. A hard clamp at full extension snaps the knee straight and back."""
    start = np.minimum(np.maximum(original, full * (1.0 - zone)), full)
    soft = np.maximum(full - start, 1e-9)
    beyond = np.maximum(dist - start, 0.0)
    return np.where(dist <= start, dist, start + soft * (1.0 - np.exp(-beyond / soft)))


@dataclass(frozen=True)
class LegSolution:
    knee: np.ndarray  # (3, ...)
    ankle: np.ndarray  # (3, ...) where the ankle ends up (the target when reachable)
    shortfall: np.ndarray  # (...) metres the ankle misses the target by
    normal: np.ndarray  # (3, ...) unit normal of the leg plane (hip-to-target x knee side)


def solve_two_bone(hip, upper, lower, straight, normal, target) -> LegSolution:
    """Knee and ankle for an ankle target, in the plane of `normal` through the hip.

    upper, lower: the thigh's and the shin's lengths; straight: the original hip-ankle
    distance (reached exactly, the soft zone starts no earlier); normal: the original leg
    plane's (``leg_plane_normal``), which keeps the original knee's side.
    """
    to_target = target - hip
    dist = length(to_target)
    d = to_target / np.where(dist > 1e-12, dist, 1.0)
    reach = _soft_reach(dist, straight, upper + lower)
    reach = np.maximum(reach, np.abs(upper - lower) + 1e-9)
    pole = normalize(cross(normal, d))
    along = (upper**2 - lower**2 + reach**2) / (2 * reach)
    height = np.sqrt(np.maximum(upper**2 - along**2, 0.0))
    return LegSolution(
        knee=hip + along * d + height * pole,
        ankle=hip + reach * d,
        shortfall=np.abs(dist - reach),
        normal=cross(d, pole),
    )


def aligning_rotation(from_dir, from_normal, to_dir, to_normal):
    """Rotation taking the frame (from_dir, from_normal) onto (to_dir, to_normal): frames of
    columns (x, z x x, z), x along the direction and z the normal made perpendicular to it.
    `to_normal` must already be a unit vector perpendicular to `to_dir`, as the solved leg
    plane's normal is to both bones (``solve_two_bone``)."""
    x = normalize(from_dir)
    z = normalize(_perpendicular(from_normal, x))
    before = np.stack([x, cross(z, x), z], axis=1)
    x = normalize(to_dir)
    after = np.stack([x, cross(to_normal, x), np.broadcast_to(to_normal, x.shape)], axis=1)
    return mm(after, np.swapaxes(before, 0, 1))
