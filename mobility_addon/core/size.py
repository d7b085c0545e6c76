"""The character's size. Every length threshold (and speed: lengths per second) has its default
given for a 0.9 m leg and is scaled to the character's own leg, measured on the clip's frames,
so that the same clip at any scale gets the same decisions."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from .clip import Skeleton
from .errors import MobilityError

REFERENCE_LEG = 0.9  # m, hip to ankle: the leg every default threshold is given for


def leg_length(world: np.ndarray, sk: Skeleton, bone_map: Mapping[str, str]) -> float:
    """Hip-to-knee plus knee-to-ankle (metres, world), the median over the frames (N, B, 4, 4),
    mean of both legs: the rest pose may be anything, the animated legs are the character's."""
    legs = []
    for side in ("l", "r"):
        hip, knee, ankle = (
            world[:, sk.index(bone_map[role + "_" + side]), :3, 3]
            for role in ("thigh", "shin", "foot")
        )
        legs.append(np.linalg.norm(knee - hip, axis=-1) + np.linalg.norm(ankle - knee, axis=-1))
    length = float(np.median(np.mean(legs, axis=0)))
    if not np.isfinite(length) or length <= 0:
        raise MobilityError(
            "the legs have no length on the clip's frames (%s, %s); check the bone map"
            % (bone_map["thigh_l"], bone_map["foot_l"])
        )
    return length


def scaled(settings, factor: float):
    """`settings` (a frozen dataclass listing its length fields in ``LENGTHS``) for a character
    `factor` times the reference size."""
    return replace(
        settings, **{name: getattr(settings, name) * factor for name in settings.LENGTHS}
    )
