"""Foot contacts: when the ball of each foot is planted on the floor.

Contact is the frame the ball of the foot (the toe bone's head, or the foot bone's tail without
toes) reaches stable ground support, release is the last frame it has it (paper, "Enforcement
of Feet Constraints"). Support means low and slow: height above the clip's own floor estimate and
horizontal speed, with hysteresis (strict to enter, looser to stay), so that a foot rolling over
its ball stays planted. Thresholds are in metres, metres per second and seconds, and the speed
is a difference over a fixed time window, so 30 and 120 fps takes of one motion agree.

Intervals are inclusive 0-based frame indices ``(contact, release)``. In a cyclic clip, frame
``N - 1`` is followed by frame 0, and a contact across that seam is one interval whose contact
is after its release (``start > end``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .bonemap import SIDES
from .clip import Skeleton
from .errors import MobilityError

Interval = tuple[int, int]
SIDE_NAMES = {"l": "left", "r": "right"}


@dataclass(frozen=True)
class ContactSettings:
    """Contact thresholds. Lengths and speeds are given for a 0.9 m leg (size.REFERENCE_LEG)
    and scaled to the character's (``size.scaled``); the ACCAD takes' legs are 0.80 m, CMU's
    0.84 m, so there they are about 0.89 and 0.93 times these.

    Planted balls of ACCAD takes sit up to 8 cm above the clip's floor estimate (their floor
    is slightly tilted), swinging balls skim it, so height only rejects raised feet and speed
    decides. 0.3 m/s (ACCAD size) is the speed the shipped clips' reference plants were cut at;
    a swinging ball moves at 1-4 m/s. Exiting at 0.4 m/s keeps a rolling ball planted, yet
    still releases a shuffle closing step (about 0.45 m/s, walk_back_to_stand).
    """

    LENGTHS: ClassVar[tuple[str, ...]] = (
        "enter_height",
        "exit_height",
        "enter_speed",
        "exit_speed",
        "max_floor_offset",
    )
    enter_height: float = 0.13  # m above the floor estimate to make contact
    exit_height: float = 0.17  # m above the floor estimate to release
    enter_speed: float = 0.34  # m/s horizontal ball speed to make contact
    exit_speed: float = 0.45  # m/s horizontal ball speed to release
    speed_window: float = 1.0 / 15.0  # s, central-difference span of the speed
    min_contact: float = 0.08  # s; shorter contacts are blips and dropped
    min_gap: float = 0.05  # s; shorter releases are blips and bridged
    floor_percentile: float = 5.0  # of both balls' heights, the floor estimate
    max_floor_offset: float = 0.28  # m; a floor estimate further from z = 0 means no contact

    def __post_init__(self):
        if not (0 < self.enter_height <= self.exit_height):
            raise MobilityError("contact heights need 0 < enter_height <= exit_height")
        if not (0 < self.enter_speed <= self.exit_speed):
            raise MobilityError("contact speeds need 0 < enter_speed <= exit_speed")
        if min(self.speed_window, self.min_contact, self.min_gap, self.max_floor_offset) < 0:
            raise MobilityError("contact durations and the floor offset cannot be negative")
        if not (0 <= self.floor_percentile <= 100):
            raise MobilityError("the floor percentile must be within 0-100")


@dataclass(frozen=True)
class FootContacts:
    """Contact intervals of both feet of one clip."""

    fps: float
    frame_count: int
    floor: float  # world height of the floor the heights were measured from
    cyclic: bool
    intervals: Mapping[str, tuple[Interval, ...]]  # side ('l', 'r') -> intervals

    def mask(self, side: str) -> np.ndarray:
        return contact_mask(self.intervals[side], self.frame_count)


def velocity(points: np.ndarray, fps: float, window: float) -> np.ndarray:
    """Velocity of (N, ...) points per second: a central difference over ``window`` seconds
    (one-sided at the clip ends), at least one frame each way."""
    n = len(points)
    half = max(1, round(0.5 * window * fps))
    i = np.arange(n)
    before, after = np.maximum(i - half, 0), np.minimum(i + half, n - 1)
    span = np.maximum(after - before, 1).reshape((n,) + (1,) * (points.ndim - 1))
    return (points[after] - points[before]) * fps / span


def horizontal_speed(points: np.ndarray, fps: float, window: float) -> np.ndarray:
    """(N,) floor-plane speed of (N, 3) points."""
    return np.linalg.norm(velocity(points[:, :2], fps, window), axis=-1)


def estimate_floor(balls: Sequence[np.ndarray], percentile: float) -> float:
    """World floor height: a low percentile of both balls' heights (robust to a stray frame)."""
    return float(np.percentile(np.concatenate([b[:, 2] for b in balls]), percentile))


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of each run of True in a 1-D mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1


def contact_mask(intervals: Sequence[Interval], n: int) -> np.ndarray:
    """(N,) bool, True on contact frames; wrapping intervals cover both clip ends."""
    mask = np.zeros(n, dtype=bool)
    for start, end in intervals:
        if start <= end:
            mask[start : end + 1] = True
        else:
            mask[start:] = mask[: end + 1] = True
    return mask


def _hysteresis(hold: np.ndarray, enter: np.ndarray) -> list[list[int]]:
    """Contacts start on an ``enter`` frame and last while ``hold`` (enter implies hold)."""
    starts, ends = runs(hold)
    entries = np.flatnonzero(enter)
    if not len(entries):
        return []
    k = np.searchsorted(entries, starts)
    first = entries[np.minimum(k, len(entries) - 1)]
    keep = (k < len(entries)) & (first <= ends)
    return [[int(s), int(e)] for s, e in zip(first[keep], ends[keep])]


def _without_blips(intervals: list[list[int]], fps: float, s: ContactSettings) -> list[Interval]:
    merged: list[list[int]] = []
    for interval in intervals:
        if merged and interval[0] - merged[-1][1] - 1 < s.min_gap * fps:
            merged[-1][1] = interval[1]
        else:
            merged.append(interval)
    # The epsilon keeps a contact of exactly min_contact seconds.
    shortest = s.min_contact * fps - 1e-6
    return [(a, b) for a, b in merged if b - a + 1 >= shortest]


def detect_contacts(
    ball: np.ndarray,
    fps: float,
    floor: float,
    settings: ContactSettings = ContactSettings(),
    cyclic: bool = False,
) -> list[Interval]:
    """Contact intervals of one foot from its ball's world positions (N, 3)."""
    s = settings
    n = len(ball)
    height = ball[:, 2] - floor
    speed = horizontal_speed(ball, fps, s.speed_window)
    hold = (speed < s.exit_speed) & (height < s.exit_height)
    enter = hold & (speed < s.enter_speed) & (height < s.enter_height)
    shift = 0
    if cyclic and not hold.all():
        # Scan from the start of the longest flight, so a contact across the seam is one run.
        starts, ends = runs(~hold)
        shift = int(starts[np.argmax(ends - starts)])
        hold, enter = np.roll(hold, -shift), np.roll(enter, -shift)
    found = _without_blips(_hysteresis(hold, enter), fps, s)
    return sorted(((a + shift) % n, (b + shift) % n) for a, b in found)


def ball_positions(
    world: np.ndarray,
    skeleton: Skeleton,
    bone_map: Mapping[str, str],
    bone_lengths: Mapping[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """Side -> (N, 3) world ball positions: the toe bone's head, else the foot bone's tail.

    ``bone_lengths`` (bone name -> Blender bone length) is needed only for feet without toes;
    the world matrix carries the armature's scale, so the tail is ``head + length * Y``.
    """
    balls = {}
    for side in SIDES:
        toe = bone_map.get("toe_" + side)
        if toe:
            balls[side] = world[:, skeleton.index(toe), :3, 3]
            continue
        foot = bone_map["foot_" + side]
        if bone_lengths is None or foot not in bone_lengths:
            raise MobilityError(
                "the %s foot '%s' has no toe bone, so its tail marks the ball of the foot, but "
                "its length is unknown; map a toe bone or pass the bone lengths"
                % (SIDE_NAMES[side], foot)
            )
        m = world[:, skeleton.index(foot)]
        balls[side] = m[:, :3, 3] + bone_lengths[foot] * m[:, :3, 1]
    return balls


def foot_contacts(
    world: np.ndarray,
    skeleton: Skeleton,
    bone_map: Mapping[str, str],
    fps: float,
    settings: ContactSettings = ContactSettings(),
    cyclic: bool = False,
    floor: float | None = None,
    bone_lengths: Mapping[str, float] | None = None,
) -> FootContacts:
    """Contacts of both feet from world matrices (N, B, 4, 4); raises MobilityError when a foot
    never touches the floor. ``floor`` (world height) overrides the clip's own estimate."""
    balls = ball_positions(world, skeleton, bone_map, bone_lengths)
    if floor is None:
        floor = estimate_floor(list(balls.values()), settings.floor_percentile)
        if abs(floor) > settings.max_floor_offset:
            raise MobilityError(
                "no foot contact: the balls of the feet stay %.2f m %s the floor (z = 0), as in "
                "a jump or a pose held in the air; move the armature so that its feet touch "
                "the floor" % (abs(floor), "above" if floor > 0 else "below")
            )
    intervals = {}
    for side, ball in balls.items():
        found = detect_contacts(ball, fps, floor, settings, cyclic)
        if not found:
            raise MobilityError(_no_contact_message(side, ball, fps, floor, settings))
        intervals[side] = tuple(found)
    return FootContacts(
        fps=float(fps),
        frame_count=len(world),
        floor=float(floor),
        cyclic=cyclic,
        intervals=intervals,
    )


def wrap_intervals(intervals: Sequence[Interval], n: int) -> tuple[Interval, ...]:
    """A cyclic clip's contact held across its end (one interval ending on the last frame and
    one starting on the first) as one wrapping interval (start > end)."""
    found = sorted(intervals)
    if len(found) > 1 and found[0][0] == 0 and found[-1][1] == n - 1:
        found = [(found[-1][0], found[0][1])] + found[1:-1]
    return tuple(found)


def marked_contacts(
    world: np.ndarray,
    skeleton: Skeleton,
    bone_map: Mapping[str, str],
    fps: float,
    intervals: Mapping[str, Sequence[Interval]],
    settings: ContactSettings = ContactSettings(),
    cyclic: bool = False,
    bone_lengths: Mapping[str, float] | None = None,
) -> FootContacts:
    """Contacts the user marked, taken as they are: no detection runs (it may be what failed),
    only the floor is estimated."""
    balls = ball_positions(world, skeleton, bone_map, bone_lengths)
    n = len(world)
    found = {s: tuple(intervals.get(s, ())) for s in SIDES}
    empty = [s for s, f in found.items() if not f]
    if empty:
        raise MobilityError(
            "the pose markers give the %s foot no contact; add %s markers or re-detect the "
            "contacts"
            % (
                " and ".join(SIDE_NAMES[s] for s in empty),
                " and ".join("%s_contact/%s_release" % (s.upper(), s.upper()) for s in empty),
            )
        )
    return FootContacts(
        fps=float(fps),
        frame_count=n,
        floor=estimate_floor(list(balls.values()), settings.floor_percentile),
        cyclic=cyclic,
        intervals={s: wrap_intervals(f, n) if cyclic else f for s, f in found.items()},
    )


def _no_contact_message(side, ball, fps, floor, s: ContactSettings) -> str:
    height = ball[:, 2] - floor
    speed = horizontal_speed(ball, fps, s.speed_window)
    low = height < s.enter_height
    detail = (
        "its ball is never within %.3g m of the floor (lowest %.3g m)"
        % (s.enter_height, height.min())
        if not low.any()
        else "near the floor its ball is never slower than %.3g m/s for %.2g s (slowest %.3g m/s)"
        % (s.enter_speed, s.min_contact, speed[low].min())
    )
    return (
        "no contact found for the %s foot: %s, floor at z = %.3g m; check the floor and the "
        "bone map, or raise the Contact Height or Contact Speed (Mobility panel > Analysis; "
        "--contact-height, --contact-speed on the command line)" % (SIDE_NAMES[side], detail, floor)
    )


def intervals_from_events(
    contacts: Sequence[int], releases: Sequence[int], n: int
) -> list[Interval]:
    """Contact intervals from contact and release frame indices (pose markers): each contact
    holds until the next release; a release before any contact closes a plant held from the
    start, and a contact with no release holds to the end. Indices outside the clip are dropped."""
    events = sorted(
        [(f, 0) for f in contacts if 0 <= f < n] + [(f, 1) for f in releases if 0 <= f < n]
    )
    intervals, start = [], None
    for frame, is_release in events:
        if is_release and start is None and not intervals:
            intervals.append((0, frame))
        elif is_release and start is not None:
            intervals.append((start, frame))
            start = None
        elif not is_release and start is None:
            start = frame
    if start is not None:
        intervals.append((start, n - 1))
    return intervals
