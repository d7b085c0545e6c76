"""Body capsules for collision tests with the scene: one capsule per segment of the legs, the
trunk, the head, the shoulders and the arms, from joint to joint (bone head to the next head) on
any baked frame, radii given for a 0.9 m leg and scaled to the character.

Capsules are sampled as spheres along their axis (``sphere_centres``) so that a scene query
(nearest surface point) tells the penetration depth of every sphere at once; with spheres
spaced by half the radius the union misses the capsule's surface by 3 % of the radius at most.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .clip import Skeleton
from .errors import MobilityError

# Radii in metres for a 0.9 m leg (REFERENCE_LEG), about a slim adult's: thigh 8 cm at the hip,
# trunk 13 cm (shoulders are the clavicle and arm capsules), head 10 cm.
RADII = {
    "thigh": 0.075,
    "shin": 0.05,
    "foot": 0.04,
    "trunk": 0.13,
    "head": 0.1,
    "shoulder": 0.05,
    "upper_arm": 0.045,
    "forearm": 0.04,
    "hand": 0.035,
}
HEAD_LENGTH = 0.12  # m for a 0.9 m leg, up the head bone from its head (tails are made up)
HAND_LENGTH = 0.15  # m for a 0.9 m leg, along the hand bone from the wrist
SIDES = ("l", "r")


@dataclass(frozen=True)
class Capsule:
    name: str  # e.g. "shin_l", "trunk"
    start: int  # bone whose head starts the axis
    end: int  # bone whose head ends it, or -1: `length` along the start bone's Y axis
    length: float  # m, when `end` is -1
    radius: float  # m


@dataclass(frozen=True)
class BodyCapsules:
    capsules: tuple[Capsule, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.capsules)

    @property
    def radii(self) -> np.ndarray:
        return np.array([c.radius for c in self.capsules])

    def index(self, name: str) -> int:
        return self.names.index(name)

    def segments(self, world: np.ndarray) -> np.ndarray:
        """Capsule axes (..., C, 2, 3) of world bone matrices (..., B, 4, 4)."""
        starts = np.array([c.start for c in self.capsules])
        ends = np.array([max(c.end, 0) for c in self.capsules])
        free = np.array([c.end < 0 for c in self.capsules])
        lengths = np.array([c.length for c in self.capsules])
        bones = world[..., starts, :, :]
        head = bones[..., :3, 3]
        axis = bones[..., :3, 1]
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        tail = np.where(
            free[:, None], head + lengths[:, None] * axis, world[..., ends, :, :][..., :3, 3]
        )
        return np.stack([head, tail], axis=-2)

    def spheres(
        self, world: np.ndarray, spacing: float = 0.5
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (..., P, 3), radii (P,), capsule of each sphere (P,)) of spheres along every
        capsule, at most `spacing` radii apart."""
        seg = self.segments(world)
        radii = self.radii
        span = np.linalg.norm(seg[..., 1, :] - seg[..., 0, :], axis=-1)  # (..., C)
        longest = span.reshape(-1, len(radii)).max(axis=0) if span.size else np.zeros_like(radii)
        counts = np.maximum(np.ceil(longest / (spacing * radii)).astype(int), 1) + 1
        t = np.concatenate([np.linspace(0.0, 1.0, k) for k in counts])
        owner = np.repeat(np.arange(len(radii)), counts)
        a, b = seg[..., owner, 0, :], seg[..., owner, 1, :]
        return a + t[:, None] * (b - a), radii[owner], owner


def body_capsules(sk: Skeleton, bone_map: Mapping[str, str], size_factor: float) -> BodyCapsules:
    """The capsules of a character from its bone map (legs required; trunk, head and arms where
    the map has them), radii scaled by `size_factor` (its leg over 0.9 m)."""

    def bone(role):
        name = bone_map.get(role)
        return sk.index(name) if name else -1

    def add(name, start, end, kind, length=0.0):
        if start >= 0 and (end >= 0 or length > 0):
            out.append(Capsule(name, start, end, length * size_factor, RADII[kind] * size_factor))

    out: list[Capsule] = []
    for s in SIDES:
        thigh, shin, foot, toe = (bone(r + "_" + s) for r in ("thigh", "shin", "foot", "toe"))
        if min(thigh, shin, foot) < 0:
            raise MobilityError("the body capsules need both legs mapped (thigh, shin, foot)")
        add("thigh_" + s, thigh, shin, "thigh")
        add("shin_" + s, shin, foot, "shin")
        add("foot_" + s, foot, toe, "foot", 0.0 if toe >= 0 else 0.15)
    hips, neck, head = bone("hips"), bone("neck"), bone("head")
    add("trunk", hips, neck if neck >= 0 else head, "trunk")
    add("head", head, -1, "head", HEAD_LENGTH)
    for s in SIDES:
        upper, fore, hand = (bone(r + "_" + s) for r in ("upper_arm", "forearm", "hand"))
        if min(upper, fore, hand) < 0:
            continue
        add("shoulder_" + s, int(sk.parents[upper]), upper, "shoulder")
        add("upper_arm_" + s, upper, fore, "upper_arm")
        add("forearm_" + s, fore, hand, "forearm")
        add("hand_" + s, hand, -1, "hand", HAND_LENGTH)
    return BodyCapsules(tuple(out))


def penetration(distance: np.ndarray, inside: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """How deep spheres of `radii` enter a surface whose nearest point is `distance` away, on
    its inner side where `inside`: the radius minus the signed distance, 0 when clear."""
    signed = np.where(inside, -distance, distance)
    return np.maximum(radii - signed, 0.0)
