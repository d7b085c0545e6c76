"""Feet constraint enforcement: plant targets carried by the deformed ground frames, blended by
each foot's IK weight, solved with the analytic leg IK. Vectorised over samples and frames.

A plant keeps the foot's pose relative to the ground frame at its contact, carried by the
deformed ground frame there: ``P' = G'_c (G_c^-1 P) = D_c P``, with ``D = G' G^-1``. The whole
leg otherwise rides on the deformed body (``D_i P``); the IK target blends between the two with
the phase weight, so weight 0 reproduces the rigidly carried leg exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ik import (
    SOFT_ZONE,
    _cross,
    _length,
    _normalize,
    aligning_rotation,
    leg_plane_normal,
    solve_two_bone,
)

LEG_BONES = ("thigh", "shin", "foot", "toe")
MAX_ROLL = np.radians(50)  # the most a planted foot turns heel up over its ball


@dataclass(frozen=True)
class LegChain:
    side: str
    thigh: int
    shin: int
    foot: int
    toe: int  # -1 without a toe bone

    @property
    def bones(self) -> tuple[int, ...]:
        return tuple(b for b in (self.thigh, self.shin, self.foot, self.toe) if b >= 0)


def leg_chains(skeleton, bone_map) -> tuple[LegChain, LegChain]:
    def idx(role):
        name = bone_map.get(role)
        return skeleton.index(name) if name else -1

    return tuple(
        LegChain(s, idx("thigh_" + s), idx("shin_" + s), idx("foot_" + s), idx("toe_" + s))
        for s in ("l", "r")
    )


def plant_anchors(contacts: list[tuple[int, int]], n: int) -> np.ndarray:
    """For every frame, the contact frame whose plant the foot answers to: the current plant;
    in the air, the nearer of the previous release and the next contact."""
    frames = np.arange(n)
    if not contacts:
        return np.zeros(n, dtype=int)
    starts = np.array([c for c, _ in contacts])
    ends = np.array([r for _, r in contacts])
    nxt = np.searchsorted(starts, frames, side="right")  # first contact starting after frame
    prev = nxt - 1  # the last contact starting at or before the frame
    inside = (prev >= 0) & (frames <= ends[np.maximum(prev, 0)])
    since_release = np.where(prev >= 0, frames - ends[np.maximum(prev, 0)], np.inf)
    until_contact = np.where(
        nxt < len(starts), starts[np.minimum(nxt, len(starts) - 1)] - frames, np.inf
    )
    use_prev = inside | (since_release <= until_contact)
    return np.where(use_prev, starts[np.maximum(prev, 0)], starts[np.minimum(nxt, len(starts) - 1)])


def partial_rotation(rot: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The rotation `rot` (..., 3, 3) taken only `weight` (...,) of the way from identity
    (Rodrigues on its axis and angle; the turns blended here stay well below 180 degrees)."""
    skew = 0.5 * np.stack(
        [
            rot[..., 2, 1] - rot[..., 1, 2],
            rot[..., 0, 2] - rot[..., 2, 0],
            rot[..., 1, 0] - rot[..., 0, 1],
        ],
        axis=-1,
    )  # sin(angle) * axis
    sin = np.sqrt(np.einsum("...i,...i->...", skew, skew))
    angle = np.arctan2(sin, 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)) * weight
    axis = skew / np.maximum(sin, 1e-12)[..., None]
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    k = np.zeros(axis.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = axis[..., 2], -axis[..., 1], axis[..., 0]
    outer = axis[..., :, None] * axis[..., None, :]
    return c * np.eye(3) + s * k + (1.0 - c) * outer


def _inverse_rotation(m: np.ndarray) -> np.ndarray:
    """Inverse of uniformly scaled rotations (..., 3, 3): the transpose over the scale squared."""
    scale2 = np.sum(m[..., :, 0] ** 2, axis=-1)[..., None, None]
    return np.swapaxes(m, -1, -2) / scale2


def similarity_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of bone world matrices (..., 4, 4): rotation, uniform scale and translation."""
    out = np.zeros_like(m)
    out[..., :3, :3] = _inverse_rotation(m[..., :3, :3])
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", out[..., :3, :3], m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


@dataclass(frozen=True)
class EnforcedLeg:
    world: np.ndarray  # (..., N, len(chain.bones), 4, 4) world matrices after IK
    shortfall: np.ndarray  # (..., N) metres
    target: np.ndarray  # (..., N, 3) where the plant wants the ankle (reached at weight 1)


def solve_leg(
    chain: LegChain, carried: np.ndarray, plant: np.ndarray, weight: np.ndarray
) -> EnforcedLeg:
    """IK for one leg from its rigidly carried bones (..., k, 4, 4) toward the planted foot
    matrix `plant` (..., 4, 4), applied `weight` (...,) of the way in joint space: weight 0
    keeps the carried leg exactly, 1 is the full solution. Blending the joints, not the target,
    keeps the knee smooth when a departing plant is out of reach (a target sliding in from
    beyond full extension would snap the knee). The shortfall counts with the weight."""
    thigh, shin, foot = carried[..., 0, :, :], carried[..., 1, :, :], carried[..., 2, :, :]
    hip, knee0, ankle0 = thigh[..., :3, 3], shin[..., :3, 3], foot[..., :3, 3]
    forward = foot[..., :3, 1] if chain.toe < 0 else carried[..., 3, :3, 3] - ankle0
    if chain.toe >= 0:
        ball = np.einsum(
            "...ij,...j->...i",
            similarity_inverse(foot)[..., :3, :],
            np.append(carried[..., 3, :3, 3], np.ones(hip.shape[:-1] + (1,)), -1),
        )
        full = _length(knee0 - hip) + _length(ankle0 - knee0)
        limit = np.maximum(_length(ankle0 - hip), (1.0 - SOFT_ZONE) * full)
        plant = roll_over_ball(plant, ball, hip, limit)
    target = plant[..., :3, 3]
    solution = solve_two_bone(hip, knee0, ankle0, target, forward)
    n0 = leg_plane_normal(hip, knee0, ankle0, forward)
    q_thigh = aligning_rotation(knee0 - hip, n0, solution.knee - hip, solution.normal)
    q_shin = aligning_rotation(ankle0 - knee0, n0, solution.ankle - solution.knee, solution.normal)
    p_thigh = partial_rotation(q_thigh, weight)
    p_shin = p_thigh @ partial_rotation(np.swapaxes(q_thigh, -1, -2) @ q_shin, weight)
    knee = hip + np.einsum("...ij,...j->...i", p_thigh, knee0 - hip)
    ankle = knee + np.einsum("...ij,...j->...i", p_shin, ankle0 - knee0)
    turn = plant[..., :3, :3] @ _inverse_rotation(foot[..., :3, :3])

    out = carried.copy()
    out[..., 0, :3, :3] = p_thigh @ thigh[..., :3, :3]
    out[..., 1, :3, :3] = p_shin @ shin[..., :3, :3]
    out[..., 1, :3, 3] = knee
    out[..., 2, :3, :3] = partial_rotation(turn, weight) @ foot[..., :3, :3]
    out[..., 2, :3, 3] = ankle
    if chain.toe >= 0:
        out[..., 3, :, :] = out[..., 2, :, :] @ similarity_inverse(foot) @ carried[..., 3, :, :]
    return EnforcedLeg(world=out, shortfall=solution.shortfall * weight, target=target)


def roll_over_ball(plant, ball_local, hip, limit, most=MAX_ROLL):
    """The planted foot `plant` (..., 4, 4) turned about the ball of the foot (`ball_local`, in
    the foot's space) around the horizontal axis across the foot, heel up, just enough that
    the ankle comes within `limit` of the hip (at most `most` radians). A stretched step
    thus lifts the heel earlier, as people do, instead of tearing the ball off its plant."""
    ball = np.einsum("...ij,...j->...i", plant[..., :3, :3], ball_local) + plant[..., :3, 3]
    ankle = plant[..., :3, 3]
    r = ankle - ball
    axis = _normalize(_cross(r, np.broadcast_to([0.0, 0.0, 1.0], r.shape)))
    along = np.einsum("...i,...i->...", r, axis)[..., None] * axis
    perp = r - along
    b = ball - hip
    base = (
        np.einsum("...i,...i->...", b, b)
        + np.einsum("...i,...i->...", r, r)
        + 2 * (np.einsum("...i,...i->...", b, along))
    )
    cos_part = 2 * np.einsum("...i,...i->...", b, perp)
    sin_part = 2 * np.einsum("...i,...i->...", b, _cross(axis, perp))
    amplitude = np.maximum(np.hypot(cos_part, sin_part), 1e-12)
    phase = np.arctan2(sin_part, cos_part)
    # |ankle(a) - hip|^2 = base + amplitude cos(a - phase); want it at limit^2
    wanted = np.clip((limit**2 - base) / amplitude, -1.0, 1.0)
    options = np.stack([phase + np.arccos(wanted), phase - np.arccos(wanted)], axis=-1)
    options = np.angle(np.exp(1j * options))
    angle = np.take_along_axis(options, np.argmin(np.abs(options), -1)[..., None], -1)[..., 0]
    needed = _length(ankle - hip) > limit
    angle = np.where(needed, np.clip(angle, -most, most), 0.0)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    turn = _rodrigues(axis, c, s)
    out = plant.copy()
    out[..., :3, :3] = turn @ plant[..., :3, :3]
    out[..., :3, 3] = ball + along + c * perp + s * _cross(axis, perp)
    return out


def _rodrigues(axis, c, s):
    k = np.zeros(axis.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = axis[..., 2], -axis[..., 1], axis[..., 0]
    outer = axis[..., :, None] * axis[..., None, :]
    return c[..., None] * np.eye(3) + s[..., None] * k + (1.0 - c[..., None]) * outer


def enforce_leg(
    world: np.ndarray, delta: np.ndarray, chain: LegChain, anchors: np.ndarray, weight: np.ndarray
) -> EnforcedLeg:
    """IK for one leg over a deformed clip.

    world: original world matrices (N, B, 4, 4); delta: ground deltas D (..., N, 4, 4);
    anchors: (N,) plant contact frame per frame; weight: (N,) IK weight in [0, 1].
    """
    carried = delta[..., :, None, :, :] @ world[:, list(chain.bones)]  # (..., N, k, 4, 4)
    plant = delta[..., anchors, :, :] @ world[:, chain.foot]  # (..., N, 4, 4)
    return solve_leg(chain, carried, plant, np.broadcast_to(weight, plant.shape[:-2]))
