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
    m = None
    for letter in order:
        r = axis_rotation(angles[..., _AXIS[letter]], _AXIS[letter])
        m = r if m is None else r @ m
    return m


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
    return 2 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))
