"""Analytic two-bone arm IK (shoulder, elbow, wrist), the leg's solver on the arm: the elbow
stays in the plane of the clip's own arm (its pole from the clip's elbow), the hand keeps its
pose in the forearm, and the joints turn `weight` of the way (0 = the clip's arm exactly), so a
reach eases in and out over a window and the arm plays the clip elsewhere. No iteration.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ._cf import aos, mm, mtm, mv, partial_rotation_cf, soa, soa_matrix
from .clip import Skeleton
from .ik import _aligning_rotation_cf, _leg_plane_normal_cf, _solve_two_bone_cf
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
        names = [bone_map.get("%s_%s" % (role, side)) for role in ARM_ROLES]
        if all(names):
            upper, fore, hand = (sk.index(n) for n in names)
            below = tuple(b for b in range(len(sk.names)) if sk.is_ancestor(hand, b))
            out[side] = ArmChain(side, upper, fore, hand, below)
    return out


def arm_length(chain: ArmChain, world: np.ndarray) -> float:
    """Shoulder to elbow plus elbow to wrist (m), the median over frames (N, B, 4, 4)."""
    p = world[:, list(chain.bones)][..., :3, 3]
    return float(np.median(np.linalg.norm(np.diff(p, axis=1), axis=-1).sum(axis=-1)))


def reach_weights(frames: int, hold: tuple[int, int], ease: int) -> np.ndarray:
    """(frames,) IK weight: 1 on the held frames hold[0]..hold[1], eased in over the `ease`
    frames before and out over the `ease` after (smoothstep), 0 elsewhere."""
    t = np.arange(frames, dtype=float)
    ease = max(ease, 1)
    rise = smoothstep((t - (hold[0] - ease)) / ease)
    fall = smoothstep(((hold[1] + ease) - t) / ease)
    return np.minimum(rise, fall)


@dataclass(frozen=True)
class SolvedArm:
    world: np.ndarray  # (N, B, 4, 4) every bone, the arm's solved
    wrist: np.ndarray  # (N, 3) where the wrist ends
    shortfall: np.ndarray  # (N,) m the wrist misses its target by at full weight


def solve_arm(
    chain: ArmChain, world: np.ndarray, target: np.ndarray, weight: np.ndarray
) -> SolvedArm:
    """The arm of world bone matrices (N, B, 4, 4) bent toward wrist targets (N, 3), `weight`
    (N,) of the way in joint space. A target beyond the arm's reach is reached for (fully
    extended) and the miss is the shortfall."""
    weight = np.asarray(weight, dtype=float)
    joints = soa(world[:, list(chain.bones)][..., :3, 3])  # (3, N, 3 joints)
    shoulder, elbow, wrist = joints[..., 0], joints[..., 1], joints[..., 2]
    upper = np.linalg.norm(aos(elbow - shoulder), axis=-1)
    lower = np.linalg.norm(aos(wrist - elbow), axis=-1)
    straight = np.linalg.norm(aos(wrist - shoulder), axis=-1)
    # an arm straight in the clip bends its elbow back, away from the hand's facing
    hand_axis = soa(world[:, chain.hand, :3, 2])
    normal = _leg_plane_normal_cf(shoulder, elbow, wrist, -hand_axis)
    new_elbow, new_wrist, shortfall, new_normal = _solve_two_bone_cf(
        shoulder, upper, lower, straight, normal, soa(np.asarray(target, dtype=float))
    )
    turns = _aligning_rotation_cf(
        np.stack([elbow - shoulder, wrist - elbow], 1),
        normal[:, None],
        np.stack([new_elbow - shoulder, new_wrist - new_elbow], 1),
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
    return SolvedArm(world=out, wrist=aos(wrist_new).copy(), shortfall=shortfall)
