"""Analytic two-bone arm IK (shoulder, elbow, wrist), the leg's solver on the arm: the elbow
stays in the plane of the clip's own arm (its pole from the clip's elbow), the hand keeps its
pose in the forearm, and the joints turn `weight` of the way (0 = the clip's arm exactly), so a
reach eases in and out over a window and the arm plays the clip elsewhere. No iteration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ._cf import aos, mm, mtm, mv, partial_rotation_cf, soa, soa_matrix
from .clip import Skeleton
from .ik import aligning_rotation_cf, leg_plane_normal_cf, solve_two_bone_cf
from .phases import smoothstep

ARM_ROLES = ("upper_arm", "forearm", "hand")


@dataclass(frozen=True)
class ArmChain:
    side: str
    upper: int
    fore: int
    hand: int
    below: tuple[int, ...]  # bones under the hand (fingers), carried with it

    @property
    def bones(self) -> tuple[int, int, int]:
        return self.upper, self.fore, self.hand


def arm_chains(sk: Skeleton, bone_map: Mapping[str, str]) -> dict[str, ArmChain]:
    """side -> the arm of every side whose upper arm, forearm and hand are mapped."""
    out = {}
    for side in ("l", "r"):
        names = [bone_map.get("%s_%s" % (role, side), "") for role in ARM_ROLES]
        if all(names):
            upper, fore, hand = (sk.index(n) for n in names)
            below = tuple(b for b in range(len(sk.names)) if sk.is_ancestor(hand, b))
            out[side] = ArmChain(side, upper, fore, hand, below)
    return out


def arm_length(chain: ArmChain, world: np.ndarray, grip: float = 0.0) -> float:
    """Shoulder to elbow plus elbow to the grip point (m), the median over frames (N, B, 4, 4)."""
    shoulder, elbow = (world[:, b, :3, 3] for b in (chain.upper, chain.fore))
    end = grip_points(chain, world, grip)
    upper = np.linalg.norm(elbow - shoulder, axis=-1)
    return float(np.median(upper + np.linalg.norm(end - elbow, axis=-1)))


def reach_weights(frames: int, hold: tuple[int, int], ease: int) -> np.ndarray:
    """(frames,) IK weight: 1 on the held frames hold[0]..hold[1], eased in over the `ease`
    frames before and out over the `ease` after (smoothstep), 0 elsewhere."""
    t = np.arange(frames, dtype=float)
    ease = max(ease, 1)
    rise = smoothstep((t - (hold[0] - ease)) / ease)
    fall = smoothstep(((hold[1] + ease) - t) / ease)
    return np.minimum(rise, fall)


def leaned_points(
    points: np.ndarray,
    pivot: np.ndarray,
    toward: np.ndarray,
    angle: float,
    weight: np.ndarray | float = 1.0,
) -> np.ndarray:
    """(N, 3) points (N, 3) turned about `pivot` (N, 3) toward `toward` (N or 1, 3): in the
    plane of the three, by `angle` (rad; no further than onto the line to `toward`) times
    `weight` (N,): where the shoulder goes as the trunk leans into a reach."""
    axis, theta = lean_axis_angle(points, pivot, toward, angle, weight)
    return pivot + turned_vectors(points - pivot, axis, theta)


def turned_vectors(v: np.ndarray, axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(N, 3) vectors (N, 3) turned by `theta` (N,) about unit axes (N, 3) (Rodrigues)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    along = np.sum(axis * v, axis=-1, keepdims=True) * axis
    return v * c + _cross(axis, v) * s + along * (1 - c)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3) a x b of vectors (N, 3) (``np.cross`` costs several times more on few)."""
    ax, ay, az, bx, by, bz = a[:, 0], a[:, 1], a[:, 2], b[:, 0], b[:, 1], b[:, 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def lean_axis_angle(points, pivot, toward, angle, weight: np.ndarray | float = 1.0):
    """(axis (N, 3), angle (N,)) of the turns of `leaned_points`."""
    a = points - pivot
    b = np.broadcast_to(toward, a.shape) - pivot
    axis = _cross(a, b)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    cos = np.sum(a * b, axis=-1) / np.maximum(
        np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12
    )
    between = np.arccos(np.clip(cos, -1.0, 1.0))
    theta = np.minimum(between, angle) * np.broadcast_to(weight, between.shape)
    return axis / np.where(norm > 1e-12, norm, 1.0), theta


def lean_rotation(points, pivot, toward, angle, weight: np.ndarray | float = 1.0) -> np.ndarray:
    """(N, 3, 3) the turns of `leaned_points` (about `pivot`)."""
    k, theta = lean_axis_angle(points, pivot, toward, angle, weight)
    cross = np.zeros(k.shape + (3,))
    cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    cross -= np.swapaxes(cross, -1, -2)
    s, c = np.sin(theta)[..., None, None], np.cos(theta)[..., None, None]
    return np.eye(3) + s * cross + (1 - c) * cross @ cross


def lean_trunk(
    world: np.ndarray,
    trunk: Sequence[int],
    pivot: int,
    shoulder: int,
    toward: np.ndarray,
    angle: float,
    weight: np.ndarray,
) -> np.ndarray:
    """World bones (N, B, 4, 4) with the bones `trunk` (the pivot bone and all it carries: the
    spine, arms and head) turned about the pivot's head so that the `shoulder` bone's head
    leans toward `toward` (N or 1, 3), as ``leaned_points``: a reach that bends the trunk."""
    at = world[:, pivot, :3, 3]
    turn = lean_rotation(world[:, shoulder, :3, 3], at, toward, angle, weight)
    move = np.tile(np.eye(4), (len(world), 1, 1))
    move[:, :3, :3] = turn
    move[:, :3, 3] = at - np.einsum("nij,nj->ni", turn, at)
    out = world.copy()
    out[:, list(trunk)] = move[:, None] @ world[:, list(trunk)]
    return out


@dataclass(frozen=True)
class SolvedArm:
    world: np.ndarray  # (N, B, 4, 4) every bone, the arm's solved
    grip: np.ndarray  # (N, 3) where the gripping point ends
    shortfall: np.ndarray  # (N,) m the grip misses its target by at full weight


def grip_points(chain: ArmChain, world: np.ndarray, grip: float) -> np.ndarray:
    """(N, 3) the point `grip` metres along the hand bone from the wrist: the palm, which holds
    a handle (the wrist is a hand's length short of it)."""
    axis = world[:, chain.hand, :3, 1]
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return world[:, chain.hand, :3, 3] + grip * axis


def solve_arm(
    chain: ArmChain, world: np.ndarray, target: np.ndarray, weight: np.ndarray, grip: float = 0.0
) -> SolvedArm:
    """The arm of world bone matrices (N, B, 4, 4) bent so that its grip point (``grip_points``,
    rigid in the forearm as the hand keeps its pose there) goes to targets (N, 3), `weight` (N,)
    of the way in joint space. A target beyond the arm's reach is reached for (fully extended)
    and the miss is the shortfall."""
    weight = np.asarray(weight, dtype=float)
    joints = soa(world[:, list(chain.bones)][..., :3, 3])  # (3, N, 3 joints)
    shoulder, elbow, wrist = joints[..., 0], joints[..., 1], joints[..., 2]
    end = soa(grip_points(chain, world, grip))
    upper = np.linalg.norm(aos(elbow - shoulder), axis=-1)
    lower = np.linalg.norm(aos(end - elbow), axis=-1)
    straight = np.linalg.norm(aos(end - shoulder), axis=-1)
    # an arm straight in the clip bends its elbow back, away from the hand's facing
    hand_axis = soa(world[:, chain.hand, :3, 2])
    normal = leg_plane_normal_cf(shoulder, elbow, end, -hand_axis)
    new_elbow, new_end, shortfall, new_normal = solve_two_bone_cf(
        shoulder, upper, lower, straight, normal, soa(np.asarray(target, dtype=float))
    )
    turns = aligning_rotation_cf(
        np.stack([elbow - shoulder, end - elbow], 1),
        normal[:, None],
        np.stack([new_elbow - shoulder, new_end - new_elbow], 1),
        new_normal[:, None],
    )
    upper_turn, fore_turn = turns[:, :, 0], turns[:, :, 1]
    # part of the way: the upper arm, then the forearm in the upper arm
    blended = partial_rotation_cf(np.stack([upper_turn, mtm(upper_turn, fore_turn)], 2), weight)
    upper_turn = blended[:, :, 0]
    fore_turn = mm(upper_turn, blended[:, :, 1])
    out = world.copy()
    rot = soa_matrix(world[:, list(chain.bones)][..., :3, :3])  # (3, 3, N, 3)
    elbow_new = shoulder + mv(upper_turn, elbow - shoulder)
    wrist_new = elbow_new + mv(fore_turn, wrist - elbow)
    for k, (b, turn, head) in enumerate(
        ((chain.upper, upper_turn, shoulder), (chain.fore, fore_turn, elbow_new))
    ):
        out[:, b, :3, :3] = np.einsum("ijn,jkn->nik", turn, rot[..., k])
        out[:, b, :3, 3] = aos(head)
    # the hand and what hangs on it turn with the forearm about the new wrist
    carry = np.zeros((len(weight), 4, 4))
    carry[:, :3, :3] = np.moveaxis(fore_turn, -1, 0)
    carry[:, :3, 3] = aos(wrist_new) - np.einsum("nij,nj->ni", carry[:, :3, :3], aos(wrist))
    carry[:, 3, 3] = 1.0
    for b in (chain.hand, *chain.below):
        out[:, b] = carry @ world[:, b]
    grip_new = elbow_new + mv(fore_turn, end - elbow)
    return SolvedArm(world=out, grip=aos(grip_new).copy(), shortfall=shortfall)
