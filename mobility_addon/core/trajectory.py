"""Ground trajectory M = {(x_i, y_i, theta_i)} of a clip, its carrier and its start frame.

theta is the yaw of the facing ``normalize(Z x (right_hip - left_hip))`` measured from +Y,
counter-clockwise seen from above; the ground frame ``G = T(x, y, 0) Rz(theta)`` thus has +Y
forward and +X to the character's right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import steady_arctan2

CARRIERS = ("HIPS", "ROOT_BONE", "OBJECT")


@dataclass(frozen=True)
class GroundTrajectory:
    xy: np.ndarray  # (..., N, 2) world floor position of the root
    theta: np.ndarray  # (..., N) yaw, unwrapped

    @property
    def frame_count(self) -> int:
        return self.theta.shape[-1]

    def matrices(self) -> np.ndarray:
        return ground_matrices(self.xy, self.theta)

    def in_start_frame(self) -> np.ndarray:
        """(..., N, 3) placements (x right, y forward, theta) relative to the first frame."""
        return relative_placement(self.xy[..., :1, :], self.theta[..., :1], self.xy, self.theta)

    def path_length(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.xy, axis=-2), axis=-1).sum(axis=-1)


def ground_matrices(xy: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """G = T(x, y, 0) Rz(theta) as (..., 4, 4)."""
    c, s = np.cos(theta), np.sin(theta)
    g = np.zeros(theta.shape + (4, 4))
    g[..., 0, 0], g[..., 0, 1] = c, -s
    g[..., 1, 0], g[..., 1, 1] = s, c
    g[..., 2, 2] = g[..., 3, 3] = 1.0
    g[..., :2, 3] = xy
    return g


def relative_placement(origin_xy, origin_theta, xy, theta) -> np.ndarray:
    """Placements (x, y, theta) in the ground frame at (origin_xy, origin_theta); broadcasts."""
    d = xy - origin_xy
    c, s = np.cos(origin_theta), np.sin(origin_theta)
    local_x = c * d[..., 0] + s * d[..., 1]
    local_y = -s * d[..., 0] + c * d[..., 1]
    return np.stack([local_x, local_y, theta - origin_theta], axis=-1)


def facing_yaw(left_hip: np.ndarray, right_hip: np.ndarray) -> np.ndarray:
    """Unwrapped yaw (N,) of ``Z x (right - left)``; 0 faces +Y."""
    across = right_hip - left_hip
    forward = np.stack([-across[..., 1], across[..., 0]], axis=-1)  # Z x (ax, ay, az)
    return np.unwrap(steady_arctan2(-forward[..., 0], forward[..., 1]))


def extract_trajectory(
    world: np.ndarray, hips: int, thigh_l: int, thigh_r: int
) -> GroundTrajectory:
    """Ground trajectory from world bone matrices (N, B, 4, 4)."""
    return GroundTrajectory(
        xy=world[:, hips, :2, 3].copy(),
        theta=facing_yaw(world[:, thigh_l, :3, 3], world[:, thigh_r, :3, 3]),
    )


def detect_carrier(
    object_path: float, root_bone_path: float, hips_path: float, still: float = 1e-3
) -> str:
    """Which part of the chain moves the hips over the floor: the object, a bone above the hips,
    or the hips themselves. Paths are world floor path lengths in metres; the object's and the
    root bone's include everything above them, so the outermost mover that carries at least
    half of the hips' travel wins. Hips travelling less than `still` metres are carried by
    themselves."""
    if object_path >= 0.5 * hips_path > still:
        return "OBJECT"
    if root_bone_path >= 0.5 * hips_path > still:
        return "ROOT_BONE"
    return "HIPS"


def floor_path(points: np.ndarray) -> float:
    """Horizontal path length of (N, 3) world points."""
    return float(np.linalg.norm(np.diff(points[:, :2], axis=0), axis=-1).sum())


@dataclass(frozen=True)
class TrajectorySummary:
    frames: int
    path_length: float  # metres
    displacement: tuple[float, float]  # (right, forward) metres in the start frame
    yaw_change: float  # radians, + = left
    start_xy: tuple[float, float]
    start_theta: float


def summarize(traj: GroundTrajectory) -> TrajectorySummary:
    end = traj.in_start_frame()[-1]
    return TrajectorySummary(
        frames=traj.frame_count,
        path_length=float(traj.path_length()),
        displacement=(float(end[0]), float(end[1])),
        yaw_change=float(end[2]),
        start_xy=(float(traj.xy[0, 0]), float(traj.xy[0, 1])),
        start_theta=float(traj.theta[0]),
    )
