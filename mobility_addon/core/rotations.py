"""Rotation conversions matching Blender's pose evaluation, vectorised over leading axes."""

from __future__ import annotations

import numpy as np

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = ("QUATERNION", "AXIS_ANGLE", *EULER_ORDERS)
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about one coordinate axis."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Blender Euler (x, y, z) in `order`: the first letter's axis is applied first."""
    angles = np.asarray(angles, dtype=float)
    first, second, third = (axis_rotation(angles[..., _AXIS[c]], _AXIS[c]) for c in order)
    return third @ second @ first


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions, normalised first as Blender's pose evaluation does."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(norm > 1e-12, q / np.where(norm > 1e-12, norm, 1.0), [1.0, 0.0, 0.0, 0.0])
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def axis_angle_to_matrix(aa: np.ndarray) -> np.ndarray:
    """(angle, x, y, z) with the axis normalised; a zero axis gives identity, as in Blender."""
    aa = np.asarray(aa, dtype=float)
    angle, axis = aa[..., 0], aa[..., 1:]
    norm = np.linalg.norm(axis, axis=-1)
    ok = norm > 1e-12
    axis = axis / np.where(ok, norm, 1.0)[..., None]
    half = np.where(ok, angle, 0.0) / 2
    q = np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], axis=-1)
    return quaternion_to_matrix(q)


def channels_to_matrix(values: np.ndarray, mode: str) -> np.ndarray:
    """Rotation channel values (..., 4) in a Blender rotation_mode to matrices (..., 3, 3).

    Quaternion channels are (w, x, y, z), axis-angle (angle, x, y, z), Euler (x, y, z, unused).
    """
    if mode == "QUATERNION":
        return quaternion_to_matrix(values)
    if mode == "AXIS_ANGLE":
        return axis_angle_to_matrix(values)
    if mode in EULER_ORDERS:
        return euler_to_matrix(values[..., :3], mode)
    raise ValueError("unknown rotation mode " + repr(mode))


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to unit (w, x, y, z) quaternions with w >= 0."""
    m = np.asarray(m, dtype=float)
    t = np.stack(
        [
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        axis=-1,
    )
    # Shepperd's method: pivot on the largest component for precision.
    k = np.argmax(t, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    r = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300))
    inv = 0.5 / r
    cases = [
        (
            0.5 * r,
            (m[..., 2, 1] - m[..., 1, 2]) * inv,
            (m[..., 0, 2] - m[..., 2, 0]) * inv,
            (m[..., 1, 0] - m[..., 0, 1]) * inv,
        ),
        (
            (m[..., 2, 1] - m[..., 1, 2]) * inv,
            0.5 * r,
            (m[..., 0, 1] + m[..., 1, 0]) * inv,
            (m[..., 0, 2] + m[..., 2, 0]) * inv,
        ),
        (
            (m[..., 0, 2] - m[..., 2, 0]) * inv,
            (m[..., 0, 1] + m[..., 1, 0]) * inv,
            0.5 * r,
            (m[..., 1, 2] + m[..., 2, 1]) * inv,
        ),
        (
            (m[..., 1, 0] - m[..., 0, 1]) * inv,
            (m[..., 0, 2] + m[..., 2, 0]) * inv,
            (m[..., 1, 2] + m[..., 2, 1]) * inv,
            0.5 * r,
        ),
    ]
    for i, case in enumerate(cases):
        sel = k == i
        q[sel] = np.stack([c[sel] for c in case], axis=-1)
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q


def rotation_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians of the rotation taking matrix a to matrix b (..., 3, 3)."""
    # atan2 on the quaternion stays precise for tiny angles, where arccos of the trace does not.
    q = matrix_to_quaternion(np.swapaxes(a, -1, -2) @ b)
    return 2 * steady_arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Blender Euler angles (..., 3) in `order` of rotation matrices (..., 3, 3)."""
    i, j, k = (_AXIS[a] for a in order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    out = np.empty(m.shape[:-2] + (3,))
    out[..., j] = np.arcsin(np.clip(-parity * m[..., k, i], -1.0, 1.0))
    out[..., i] = steady_arctan2(parity * m[..., k, j], m[..., k, k])
    out[..., k] = steady_arctan2(parity * m[..., j, i], m[..., i, i])
    return out


def matrix_to_channels(
    rot: np.ndarray, mode: str, reference: np.ndarray | None = None
) -> np.ndarray:
    """Rotation matrices (N, ..., 3, 3) to channel values (N, ..., 4) in `mode`, continuous
    over frames (the first axis): the other axes (bones of one mode) in one go.

    `reference` (..., 4) are the channel values the first frame should stay close to (the
    source's), so quaternion signs and Euler turns match the keys they replace.
    """
    if mode in EULER_ORDERS:
        e = matrix_to_euler(rot, mode)
        if reference is not None:
            e[0] += 2 * np.pi * np.round((reference[..., :3] - e[0]) / (2 * np.pi))
        e = np.unwrap(e, axis=0)
        return np.concatenate([e, np.zeros(e.shape[:-1] + (1,))], axis=-1)
    q = matrix_to_quaternion(rot)
    first = np.ones(q.shape[1:-1])
    if reference is not None:
        ref = reference if mode == "QUATERNION" else _axis_angle_to_quaternion(reference)
        first = np.where(np.sum(q[0] * ref, axis=-1) < 0, -1.0, 1.0)
    flips = np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0, -1.0, 1.0)
    q = q * np.cumprod(np.concatenate([first[None], flips]), axis=0)[..., None]
    if mode == "QUATERNION":
        return q
    return _quaternion_to_axis_angle(q)


def _axis_angle_to_quaternion(aa: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions of axis-angle channels (..., 4)."""
    size = np.sqrt(np.sum(aa[..., 1:] ** 2, axis=-1, keepdims=True))
    axis = aa[..., 1:] / np.maximum(size, 1e-12)
    half = aa[..., :1] / 2
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def _quaternion_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Continuous (angle, x, y, z): the sign-continuous quaternion gives angles in (-2pi, 2pi)."""
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2 * steady_arctan2(s, q[..., 0])
    axis = np.where(
        s[..., None] > 1e-12, q[..., 1:] / np.where(s > 1e-12, s, 1.0)[..., None], [0.0, 1.0, 0.0]
    )
    return np.concatenate([angle[..., None], axis], axis=-1)


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(location, rotation (..., 3, 3), scale) of affine matrices without shear."""
    scale = np.linalg.norm(m[..., :3, :3], axis=-2)
    rot = m[..., :3, :3] / scale[..., None, :]
    negative = determinant3(rot) < 0
    scale = np.where(negative[..., None], scale * [-1.0, 1.0, 1.0], scale)
    rot = np.where(negative[..., None, None], rot * [-1.0, 1.0, 1.0], rot)
    return m[..., :3, 3].copy(), rot, scale


def _adjugate_terms(size: int) -> np.ndarray:
    """(4, 9) flat indices into a size x size matrix of the adjugate's products: element (k, r)
    of the adjugate of its top-left 3 x 3 is ``a[i] a[j] - a[l] a[m]`` over the four rows
    (row k is the cross product of columns k + 1 and k + 2)."""
    after, last = [1, 2, 0], [2, 0, 1]  # the axis after each axis, and the one after that
    terms = np.zeros((4, 9), dtype=np.intp)
    for k in range(3):
        for r in range(3):
            n_r, l_r, n_k, l_k = after[r], last[r], after[k], last[k]
            pairs = ((n_r, n_k), (l_r, l_k), (l_r, n_k), (n_r, l_k))
            terms[:, 3 * k + r] = [row * size + col for row, col in pairs]
    return terms


_ADJUGATE_TERMS = {size: _adjugate_terms(size) for size in (3, 4)}


def _adjugate(a: np.ndarray) -> np.ndarray:
    """The adjugates of the top-left 3 x 3 of matrices (..., 3, 3) or (..., 4, 4), so
    ``_adjugate(a) @ a[..., :3, :3]`` is ``det`` times the identity: the 36 factors gathered in
    one indexing (a few numpy calls however small the stack), (..., 3, 3)."""
    size = a.shape[-1]
    f = a.reshape(a.shape[:-2] + (size * size,))[..., _ADJUGATE_TERMS[size]]
    adjugate = f[..., 0, :] * f[..., 1, :] - f[..., 2, :] * f[..., 3, :]
    return adjugate.reshape(a.shape[:-2] + (3, 3))


def determinant3(a: np.ndarray) -> np.ndarray:
    """Determinants of 3 x 3 matrices (..., 3, 3), without LAPACK (see ``inverse3``)."""
    return np.einsum("...i,...i->...", a[..., :, 0], _adjugate(a)[..., 0, :])


def inverse3(a: np.ndarray) -> np.ndarray:
    """Inverses of 3 x 3 matrices (..., 3, 3), or of the top-left 3 x 3 of (..., 4, 4) ones (read
    in place, no copy), by their adjugate (inf or nan where singular). Not ``np.linalg.inv``
    or ``solve``: they call LAPACK per matrix, and OpenBLAS's LU, however small the matrix,
    wakes its threads, which then spin on the other cores for about a tenth of a second (a
    plan's processor time doubled; a tick's pose write took 0.31 ms instead of 0.09 and
    Analyse 17.4 s instead of 4.5 on the Rigify walk, at load 8)."""
    rows = _adjugate(a)
    det = np.einsum("...i,...i->...", rows[..., 0, :], a[..., :3, 0])
    return rows / det[..., None, None]


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """Inverses of affine matrices (..., 4, 4) (last row 0 0 0 1, any scale or shear), without
    LAPACK (``inverse3``)."""
    out = np.zeros(m.shape)
    out[..., :3, :3] = inverse3(m)  # (its top-left 3 x 3)
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", out[..., :3, :3], m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def steady_arctan2(y, x):
    """``np.arctan2`` on contiguous copies of strided inputs: numpy's SIMD loop (AVX-512) gives
    way to a scalar one, an ulp apart, where the output might overlap an input's span (its
    first element to one stride past its last), i.e. where the allocator happens to put the
    output; a result would then depend on the heap, not on the inputs alone."""
    return np.arctan2(np.ascontiguousarray(y), np.ascontiguousarray(x))


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def turn_angle(angle):
    """The angles (-pi, pi] of turns by `angle`: ``np.angle`` of e^(i angle) by
    ``steady_arctan2`` (np.angle's arctan2 reads the imaginary and real parts, strided views)."""
    z = np.exp(1j * angle)
    return steady_arctan2(np.imag(z), np.real(z))
