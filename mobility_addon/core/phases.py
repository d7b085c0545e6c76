"""Foot phases and the leg IK weight each implies (paper, "Enforcement of Feet Constraints").

Per foot and frame: Transitioning (in the air; IK eases in over a window before the next
contact), Landing (from contact until the foot is fixed, a short window; IK on, the target still
follows the deformation), Supporting (fixed at the plant; IK on) and Departing (from release over
the ease-out window; IK eases out to the original data). Weights blend with a smoothstep, so they
are 1 on every contact frame and fall smoothly to 0 in the air.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from .contacts import SIDE_NAMES, FootContacts, Interval, contact_mask
from .errors import MobilityError

TRANSITIONING, LANDING, SUPPORTING, DEPARTING = 0, 1, 2, 3
PHASE_LETTERS = "TLSD"  # indexed by phase code


@dataclass(frozen=True)
class PhaseSettings:
    """Blend lengths in seconds; None derives them from the clip's own timing.

    Defaults scale with the gait: 30 % of the mean swing to ease IK in before a contact and out
    after a release leaves the middle of the swing to the original motion, and 15 % of the mean
    swing after contact (3 frames of an ACCAD walk) covers the ball settling on the floor.
    """

    landing: float | None = None  # s after contact until the foot is fixed
    ease_in: float | None = None  # s before contact over which IK blends in
    ease_out: float | None = None  # s after release over which IK blends out
    landing_fraction: float = 0.15  # of the mean swing, when landing is None
    ease_fraction: float = 0.3  # of the mean swing, when ease_in or ease_out is None

    def __post_init__(self):
        given = [v for v in (self.landing, self.ease_in, self.ease_out) if v is not None]
        if min([*given, self.landing_fraction, self.ease_fraction]) < 0:
            raise MobilityError("phase blend lengths and fractions cannot be negative")


@dataclass(frozen=True)
class PhaseTiming:
    """Resolved blend lengths in seconds."""

    landing: float
    ease_in: float
    ease_out: float
    mean_swing: float  # s, over both feet; 0 when no foot lifts


@dataclass(frozen=True)
class ClipPhases:
    """Phases and IK weights of both feet of one clip."""

    timing: PhaseTiming
    codes: Mapping[str, np.ndarray]  # side -> (N,) int8 phase codes
    weights: Mapping[str, np.ndarray]  # side -> (N,) IK weight in [0, 1]

    def strip(self, step: int = 1) -> str:
        """Report lines, e.g. ``left  TTLLSSSSDDT``, one letter per ``step`` frames."""
        return "\n".join(
            "%-5s %s" % (SIDE_NAMES[side], phase_strip(codes, step))
            for side, codes in self.codes.items()
        )


def phase_strip(codes: np.ndarray, step: int = 1) -> str:
    """One letter (T, L, S, D) per ``step`` frames: the phase at the first frame of each block."""
    return "".join(PHASE_LETTERS[c] for c in codes[::step])


def swing_lengths(intervals: tuple[Interval, ...], n: int, cyclic: bool) -> list[int]:
    """Frames in the air between consecutive contacts of one foot (and across the seam)."""
    gaps = [b[0] - a[1] - 1 for a, b in pairwise(intervals)]
    if cyclic and intervals:
        gaps.append((intervals[0][0] - intervals[-1][1] - 1) % n)
    return [g for g in gaps if g > 0]


def phase_timing(contacts: FootContacts, settings: PhaseSettings = PhaseSettings()) -> PhaseTiming:
    """Blend lengths: the given ones, the others as fractions of the mean swing."""
    swings = [
        g
        for found in contacts.intervals.values()
        for g in swing_lengths(found, contacts.frame_count, contacts.cyclic)
    ]
    mean_swing = float(np.mean(swings)) / contacts.fps if swings else 0.0

    def pick(value, fraction):
        return fraction * mean_swing if value is None else value

    return PhaseTiming(
        landing=pick(settings.landing, settings.landing_fraction),
        ease_in=pick(settings.ease_in, settings.ease_fraction),
        ease_out=pick(settings.ease_out, settings.ease_fraction),
        mean_swing=mean_swing,
    )


def smoothstep(t: float | np.ndarray) -> np.ndarray:
    t = np.minimum(np.maximum(t, 0.0), 1.0)  # (np.clip's values, without its wrappers' cost)
    return t * t * (3.0 - 2.0 * t)


def hermite_basis(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The cubic Hermite basis (h00, h10, h01, h11) at `t`: a curve from p0 to p1 with
    tangents m0, m1 is h00 p0 + h10 m0 + h01 p1 + h11 m1."""
    t2, t3 = t**2, t**3
    return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2


def _frames(seconds: float, fps: float) -> int:
    return int(np.floor(seconds * fps + 0.5))


def foot_phases(
    intervals: tuple[Interval, ...], n: int, fps: float, timing: PhaseTiming, cyclic: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) int8 phase codes and (N,) IK weights of one foot."""
    frames = np.arange(n)
    in_contact = contact_mask(intervals, n)
    starts = np.array([s for s, _ in intervals], dtype=float)
    ends = np.array([e for _, e in intervals], dtype=float)
    if cyclic:
        # Seen from the seam, a wrapping contact started one clip earlier.
        starts = np.where(starts > ends, starts - n, starts)
        starts = np.concatenate([starts - n, starts, starts + n])
        ends = np.concatenate([ends - n, ends, ends + n])
    else:
        # A contact under way at frame 0 is a plant already made: no landing.
        starts = np.where(starts == 0, -np.inf, starts)
    starts, ends = np.sort(starts), np.sort(ends)
    last_start = _previous(starts, frames, inclusive=True)
    last_release = _previous(ends, frames, inclusive=False)
    next_contact = _next(starts, frames)

    since_contact = frames - last_start
    since_release = frames - last_release
    until_contact = next_contact - frames
    landing = in_contact & (since_contact < _frames(timing.landing, fps))
    ease_out = _frames(timing.ease_out, fps)
    departing = ~in_contact & (since_release <= ease_out)

    codes = np.full(n, TRANSITIONING, dtype=np.int8)
    codes[in_contact] = SUPPORTING
    codes[landing] = LANDING
    codes[departing] = DEPARTING
    out = 1.0 - smoothstep(since_release / (ease_out + 1))
    into = 1.0 - smoothstep(until_contact / (_frames(timing.ease_in, fps) + 1))
    weights = np.where(in_contact, 1.0, np.maximum(out, into))
    return codes, weights


def _previous(sorted_values: np.ndarray, frames: np.ndarray, inclusive: bool) -> np.ndarray:
    """The last value at (or before) each frame; -inf when there is none."""
    k = np.searchsorted(sorted_values, frames, side="right" if inclusive else "left") - 1
    padded = np.concatenate([[-np.inf], sorted_values])
    return padded[k + 1]


def _next(sorted_values: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """The first value after each frame; inf when there is none."""
    k = np.searchsorted(sorted_values, frames, side="right")
    padded = np.concatenate([sorted_values, [np.inf]])
    return padded[k]


def clip_phases(contacts: FootContacts, settings: PhaseSettings = PhaseSettings()) -> ClipPhases:
    """Phases and IK weights of both feet."""
    timing = phase_timing(contacts, settings)
    codes, weights = {}, {}
    for side, found in contacts.intervals.items():
        codes[side], weights[side] = foot_phases(
            found, contacts.frame_count, contacts.fps, timing, contacts.cyclic
        )
    return ClipPhases(timing=timing, codes=codes, weights=weights)
