"""Component-first kernels, private to core: vectors (3, ...) and rotations (3, 3, ...),
broadcasting over the trailing axes. Everything public in core is (..., 3) / (..., 3, 3).

The leg IK runs on this layout: a batch of samples then runs on contiguous planes (S, N)
(stacks of small matrices are several times slower), a frame's two legs in few numpy calls,
and the constants of a batch (the original leg) broadcast as (3, 1, N) instead of being
repeated. The layout changes are transposes, so views: ``aos(soa(v))`` is `v` itself.
"""

from __future__ import annotations

import numpy as np

from . import kernels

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


def aos_matrix(m: np.ndarray) -> np.ndarray:
    """Matrices (3, 3, ...) -> (..., 3, 3), a view."""
    return m.transpose(*range(2, m.ndim), 0, 1)


def dot(a, b):
    return np.einsum("i...,i...->...", a, b)


def length(v):
    return np.sqrt(dot(v, v))


def normalize(v):
    n = length(v)
    return v / np.where(n > 1e-12, n, 1.0)


# einsum makes a product one numpy call, which is what counts for a frame's two legs and a
# stream's whole-cycle solve (2 x 38 to 2 x 132 frames); over many samples it is slower than sums
# on component planes (or the compiled kernels), broadcasting the per-frame constants (the
# original leg) over the samples. The most elements of the larger operand einsum takes, per
# product, measured (timeit, numpy 1.26, both routes): its cross product (the Levi-Civita
# tensor, three operands) is slower than planes from about 128 vectors, a rotation product
# from about 1500 rotations, rotations applied to vectors not below 2048 (the routes agree to
# rounding: a stream's frames moved by 1e-13 m at most when these limits were set)
_EINSUM_SIZE = {"cross": 3 * 64, "mm": 9 * 1024, "mv": 9 * 2048}


def _few(a, b, product: str) -> bool:
    return max(np.size(a), np.size(b)) <= _EINSUM_SIZE[product]


def cross(a, b):
    if _few(a, b, "cross"):
        return np.einsum("ijk,j...,k...->i...", _LEVI_CIVITA, a, b)
    if (kernel := kernels.get("cross")) is not None:
        return kernels.cross(kernel, a, b)
    x = a[1] * b[2] - a[2] * b[1]
    return np.stack([x, a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def mv(m, v):
    """Rotations applied to vectors."""
    if _few(m, v, "mv"):
        return np.einsum("ij...,j...->i...", m, v)
    if (kernel := kernels.get("matvec")) is not None:
        return kernels.matvec(kernel, m, v)
    return np.stack([m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2] for i in range(3)])


def mm(a, b):
    """Rotation products a b."""
    if _few(a, b, "mm"):
        return np.einsum("ij...,jk...->ik...", a, b)
    return _product(a, b, False)


def mtm(a, b):
    """a^T b."""
    if _few(a, b, "mm"):
        return np.einsum("ji...,jk...->ik...", a, b)
    return _product(a, b, True)


def _product(a, b, transpose_a: bool):
    """a b (or a^T b) plane by plane, reusing one temporary."""
    if (kernel := kernels.get("product")) is not None:
        return kernels.product(kernel, a, b, transpose_a)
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
    """Inverses of 3x3 matrices: the rows are cross products of the columns over the
    determinant."""
    a, b, c = m[:, 0], m[:, 1], m[:, 2]
    rows = cross(np.stack([b, c, a], 1), np.stack([c, a, b], 1))
    return np.swapaxes(rows, 0, 1) / dot(a, rows[:, 0])


def rodrigues(axis, c, s):
    """Rotations about unit axes by angles of cosine c and sine s (...)."""
    if (kernel := kernels.get("rodrigues")) is not None:
        return kernels.rodrigues(kernel, axis, c, s)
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


def stacked(arrays, axis: int, shape: tuple | None = None) -> np.ndarray:
    """``np.stack(arrays, axis)`` written into one new array, each array broadcast to `shape`
    (default: the first's): np.stack's wrappers cost more than a solve's small arrays do."""
    shape = np.shape(arrays[0]) if shape is None else shape
    axis %= len(shape) + 1
    out = np.empty(shape[:axis] + (len(arrays),) + shape[axis:])
    lead = (slice(None),) * axis
    for k, a in enumerate(arrays):
        out[lead + (k,)] = a
    return out


def identity(ndim: int) -> np.ndarray:
    """The identity (3, 3, 1, ...) broadcasting over ndim - 2 trailing axes."""
    return np.eye(3).reshape((3, 3) + (1,) * (ndim - 2))


def partial_rotation_cf(rot, weight):
    """``ik.partial_rotation`` on this layout: `rot` taken `weight` (...) of the way from
    identity on its axis and angle."""
    if (kernel := kernels.get("partial_rotation")) is not None:
        return kernels.partial_rotation(kernel, rot, weight)
    skew = 0.5 * (rot[[2, 0, 1], [1, 2, 0]] - rot[[1, 2, 0], [2, 0, 1]])  # sin(angle) * axis
    sin = length(skew)
    angle = np.arctan2(sin, 0.5 * (np.einsum("ii...->...", rot) - 1.0)) * weight
    return rodrigues(skew / np.maximum(sin, 1e-12), np.cos(angle), np.sin(angle))
