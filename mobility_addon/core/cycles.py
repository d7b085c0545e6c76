"""Clip kinds and cycle extraction: the part of a take a mobility controller is built from.

A CYCLE is one full gait cycle, same-foot contact to same-foot contact (left contact, right
contact, next left contact); its end frame is the pose that repeats its start, as in a Blender
cyclic action. A STEP goes from rest to rest (both feet planted, root nearly still): its ends are
the two rest poses. A START step goes from a rest to the start of the first steady cycle after
it, a STOP step from the end of the last steady cycle before a rest to that rest's end; they
chain start -> cycle -> stop. Poses are compared without the ground trajectory, in each
frame's ground frame (``G_i^-1 W_i``), so a cycle that matches concatenates onto itself.

How a take is read:

- a cyclic clip is a CYCLE as it is;
- rest, then steps that hold no full gait cycle, then rest again is a STEP from the first rest's
  start to the second rest's end (a side step from standing); it wins over cycles elsewhere in
  the take, since a single step between rests is what such a take is captured for;
- otherwise the best-matching steady full gait cycle is a CYCLE; steady means that none of its
  contacts is part of a rest, so the steps from rest and the steps to rest are skipped
  (stand-to-walk, walk-to-stand, turns: their steady part). Its end may move a little from the
  contact (``match_window``) to the frame that best matches its start;
- a take with neither raises MobilityError: set the range by hand (``evaluate_range``).

``controllers`` lists every kind the take holds; ``extract_cycle(..., kind=...)`` takes the one
the user picked instead of the default above.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from itertools import pairwise
from typing import ClassVar

import numpy as np

from .clip import Clip, Skeleton
from .contacts import SIDE_NAMES, FootContacts, Interval, runs, velocity
from .errors import MobilityError
from .rotations import affine_inverse
from .trajectory import GroundTrajectory

CYCLE, START, STOP, STEP = "CYCLE", "START", "STOP", "STEP"
KINDS = (CYCLE, START, STOP, STEP)
KIND_NAMES = {CYCLE: "cycle", START: "start step", STOP: "stop step", STEP: "step"}


@dataclass(frozen=True)
class CycleSettings:
    """Rest and matching settings.

    Standing double supports of the shipped takes move the hips at 0.06-0.12 m/s on average,
    walking ones at 0.57 m/s and more, a stop's last shuffle at 0.3 m/s. A stand shorter than
    a quarter second is a hesitation, unless the take was cut there.
    """

    LENGTHS: ClassVar[tuple[str, ...]] = ("rest_speed", "loop_feet", "loop_joints")  # size.py
    rest_speed: float = 0.22  # m/s, mean horizontal hips speed of a rest
    loop_feet: float = 0.05  # m: a clip whose end feet match its start this well loops...
    loop_joints: float = 0.03  # m: ...and its joints on average this well
    min_rest: float = 0.25  # s; shorter double supports rest only at the clip start or end
    match_window: float = 0.1  # s a cycle's end may move from the contact to match its start
    velocity_weight: float = 0.1  # s; score = feet + joints (m) + this * velocities (m/s)
    velocity_window: float = 1.0 / 15.0  # s, central-difference span of the velocities

    def __post_init__(self):
        values = (self.rest_speed, self.min_rest, self.match_window, self.velocity_weight)
        if min(values) < 0 or self.velocity_window <= 0:
            raise MobilityError("cycle settings cannot be negative")


@dataclass(frozen=True)
class LocalPose:
    """Joint positions and velocities in each frame's ground frame: the pose without the
    trajectory, the thing that must match for a clip to concatenate onto itself."""

    positions: np.ndarray  # (N, B, 3) m
    velocities: np.ndarray  # (N, B, 3) m/s
    feet: tuple[int, ...]  # the foot and toe joints, compared as "the feet"
    root_speed: np.ndarray  # (N,) horizontal world hips speed, m/s
    frames: np.ndarray  # (N,) scene frame numbers, for messages
    fps: float


@dataclass(frozen=True)
class CycleChoice:
    """The range a controller is built from, how well its ends match, and why it was chosen."""

    kind: str  # one of KINDS
    start: int  # frame index, inclusive
    end: int  # frame index, inclusive; a CYCLE's end repeats its start
    foot_mismatch: float  # m, worst foot or toe joint between the start and end poses
    joint_mismatch: float  # m, mean over all joints
    velocity_mismatch: float  # m/s, mean over all joints
    contacts: Mapping[str, tuple[Interval, ...]]  # side -> contacts inside the range
    reason: str


def local_pose(
    world: np.ndarray,
    skeleton: Skeleton,
    bone_map: Mapping[str, str],
    trajectory: GroundTrajectory,
    fps: float,
    frames: np.ndarray | None = None,
    settings: CycleSettings = CycleSettings(),
) -> LocalPose:
    """The pose of world matrices (N, B, 4, 4) in the ground frames of ``trajectory``."""
    ground = trajectory.matrices()
    inverse = affine_inverse(ground)
    heads = world[..., :3, 3]
    positions = np.einsum("nij,nbj->nbi", inverse[:, :3, :3], heads) + inverse[:, None, :3, 3]
    world_velocity = velocity(heads, fps, settings.velocity_window)
    # Velocities turn with the ground frame but do not move with it: rotate, do not translate.
    velocities = np.einsum("nji,nbj->nbi", ground[:, :3, :3], world_velocity)
    feet = tuple(
        skeleton.index(bone_map[role + side])
        for side in ("_l", "_r")
        for role in ("foot", "toe")
        if bone_map.get(role + side)
    )
    hips = skeleton.index(bone_map["hips"])
    return LocalPose(
        positions=positions,
        velocities=velocities,
        feet=feet,
        root_speed=np.linalg.norm(world_velocity[:, hips, :2], axis=-1),
        frames=np.arange(len(world)) if frames is None else np.asarray(frames),
        fps=float(fps),
    )


def loops(pose: LocalPose, settings: CycleSettings = CycleSettings()) -> bool:
    """The clip's last frame repeats its first while walking: a one-loop export (one gait
    cycle, contacts wrapping around its ends), not a take from rest to rest."""
    feet, joints, _ = pose_mismatch(pose, 0, len(pose.positions) - 1)
    moving = min(pose.root_speed[0], pose.root_speed[-1]) > settings.rest_speed
    return bool(moving and feet < settings.loop_feet and joints < settings.loop_joints)


# An open loop's wrap (last frame -> first) is a step like the clip's others: between these
# shares of the steps beside it (a loop resampled at another frame rate wraps in part of a
# frame), and heading the same way (the cosine of the whole pose's motion, joints stacked:
# 0.75 on the glTF game loop of the tests; at most 0.37 on the takes' ends, and below 0 on
# closed loops, whose last frame steps back onto the first).
OPEN_LOOP_STEP = (0.2, 2.0)
OPEN_LOOP_HEADING = 0.5


def open_loop(pose: LocalPose) -> bool:
    """The clip loops without repeating its first frame at its end, as game engines play a
    loop (it closes between the last frame and the first): the pose runs on across the wrap as
    it runs between the frames beside it. A take's ends jump; a closed loop (``loops``) stalls
    there, its last frame being its first."""
    p = pose.positions
    if len(p) < 4:
        return False
    wrap, before, after = p[0] - p[-1], p[-1] - p[-2], p[1] - p[0]
    size = np.linalg.norm(wrap, axis=-1).mean()
    beside = (np.linalg.norm(before, axis=-1).mean() + np.linalg.norm(after, axis=-1).mean()) / 2
    if not beside > 0:
        return False  # a still pose repeats whatever its ends
    heading = min(
        float((wrap * other).sum() / (np.linalg.norm(wrap) * np.linalg.norm(other) + 1e-12))
        for other in (before, after)
    )
    low, high = OPEN_LOOP_STEP
    return bool(low * beside <= size <= high * beside and heading >= OPEN_LOOP_HEADING)


def closed_loop(clip: Clip) -> Clip:
    """An open loop's clip with its first frame repeated after its last (a one-loop clip, as
    ``loops`` reads it): every bone as on the first frame, the root bones' locations and the
    object's run on by one more step, so a loop that travels keeps travelling."""
    roots = clip.skeleton.parents < 0

    def ahead(values):
        return values[-1] + (values[-1] - values[-2] + values[1] - values[0]) / 2

    location = clip.location[0].copy()
    location[roots] = ahead(clip.location)[roots]
    obj = clip.object_matrix[0].copy()
    obj[:3, 3] = ahead(clip.object_matrix[:, :3, 3])
    step = clip.frames[-1] - clip.frames[-2]
    return replace(
        clip,
        frames=np.append(clip.frames, clip.frames[-1] + step),
        location=np.concatenate([clip.location, location[None]]),
        rotation=np.concatenate([clip.rotation, clip.rotation[:1]]),
        scale=np.concatenate([clip.scale, clip.scale[:1]]),
        object_matrix=np.concatenate([clip.object_matrix, obj[None]]),
    )


def pose_mismatch(pose: LocalPose, start, end) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(feet max, joints mean, velocities mean) between the poses at start and end; both may
    be index arrays that broadcast."""
    start, end = np.asarray(start), np.asarray(end)
    offset = np.linalg.norm(pose.positions[start] - pose.positions[end], axis=-1)
    speed = np.linalg.norm(pose.velocities[start] - pose.velocities[end], axis=-1)
    return offset[..., pose.feet].max(axis=-1), offset.mean(axis=-1), speed.mean(axis=-1)


def rest_segments(
    contacts: FootContacts, pose: LocalPose, settings: CycleSettings = CycleSettings()
) -> list[Interval]:
    """Both feet planted, hips nearly still; a short one counts at the clip ends (the take
    was cut there, not the rest)."""
    n = contacts.frame_count
    starts, ends = runs(contacts.mask("l") & contacts.mask("r"))
    shortest = settings.min_rest * contacts.fps - 1e-6
    return [
        (int(s), int(e))
        for s, e in zip(starts, ends)
        if pose.root_speed[s : e + 1].mean() < settings.rest_speed
        and (e - s + 1 >= shortest or s == 0 or e == n - 1)
    ]


def contacts_inside(contacts: FootContacts, start: int, end: int) -> dict:
    """Side -> contact intervals clipped to [start, end]; seam-crossing ones split in two."""
    n = contacts.frame_count
    inside = {}
    for side, found in contacts.intervals.items():
        pieces = []
        for s, e in found:
            pieces += [(s, e)] if s <= e else [(0, e), (s, n - 1)]
        inside[side] = tuple(
            (max(s, start), min(e, end)) for s, e in sorted(pieces) if s <= end and e >= start
        )
    return inside


def _score(pose: LocalPose, start, end, settings: CycleSettings) -> np.ndarray:
    feet, joints, speeds = pose_mismatch(pose, start, end)
    return feet + joints + settings.velocity_weight * speeds


def _overlaps(a: Interval, b: Interval) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]


@dataclass(frozen=True)
class _Candidate:
    kind: str
    start: int
    end: int
    score: float
    detail: str  # what the range is, for the reason sentence


def _gait_cycles(
    contacts: FootContacts, pose: LocalPose, rests: list[Interval], settings: CycleSettings
) -> list[_Candidate]:
    """Steady full gait cycles: from a contact of one foot to its next contact, with one
    contact of the other foot in between, and no contact of either foot that is part of a rest
    (that excludes the steps from rest and the steps to rest). The end may move by
    ``match_window`` to the frame that best matches the start."""
    n = contacts.frame_count
    reach = round(settings.match_window * contacts.fps)
    walking = [
        c
        for found in contacts.intervals.values()
        for c in found
        if not any(_overlaps(c, r) for r in rests)
    ]
    resting = [c for found in contacts.intervals.values() for c in found if c not in walking]
    found = []
    for side, other in (("l", "r"), ("r", "l")):
        # A contact under way at frame 0 started before the take: not a contact event.
        starts = [s for s, e in contacts.intervals[side] if 0 < s <= e]
        others = [s for s, _ in contacts.intervals[other]]
        for first, second in pairwise(starts):
            if sum(first < s < second for s in others) != 1:
                continue
            ends = np.arange(max(first + 1, second - reach), min(second + reach, n - 1) + 1)
            if any(_overlaps((first, int(ends[-1])), c) for c in resting):
                continue
            scores = _score(pose, first, ends, settings)
            best = int(np.argmin(scores))
            detail = "%s contact to the next %s contact" % (SIDE_NAMES[side], SIDE_NAMES[side])
            found.append(_Candidate(CYCLE, first, int(ends[best]), float(scores[best]), detail))
    return found


def _steps(contacts: FootContacts, pose: LocalPose, start: int, end: int) -> str:
    """'left step 34-57, right step 61-76': each flight inside the range, in scene frames."""
    flights = []
    for side, found in contacts.intervals.items():
        for a, b in pairwise(found):
            if start <= a[1] and b[0] <= end:
                flights.append((a[1], b[0], SIDE_NAMES[side]))
    return ", ".join(
        "%s step %d-%d" % (name, pose.frames[lift], pose.frames[land])
        for lift, land, name in sorted(flights)
    )


def _rest_steps(
    contacts: FootContacts,
    pose: LocalPose,
    rests: list[Interval],
    cycles: list[_Candidate],
    settings: CycleSettings,
) -> list[_Candidate]:
    """Rest, steps holding no steady gait cycle, rest again: the whole range of both rests."""
    found = []
    for first, second in pairwise(rests):
        if any(first[1] <= c.start and c.end <= second[0] for c in cycles):
            continue
        start, end = first[0], second[1]
        detail = "rest %d-%d, %s, rest %d-%d" % (
            pose.frames[first[0]],
            pose.frames[first[1]],
            _steps(contacts, pose, start, end),
            pose.frames[second[0]],
            pose.frames[second[1]],
        )
        score = float(_score(pose, start, end, settings))
        found.append(_Candidate(STEP, start, end, score, detail))
    return found


def _start_stop_steps(
    contacts: FootContacts, pose: LocalPose, rests: list[Interval], cycles: list[_Candidate]
) -> list[_Candidate]:
    """From each rest to the start of the first steady cycle after it (START), and from the end
    of the last steady cycle before a rest to that rest's end (STOP), with no rest in between."""
    found = []
    for rest in rests:
        after = [c for c in cycles if c.start >= rest[1]]
        if after:
            start = min(c.start for c in after)
            if not any(rest[1] < r[0] <= start for r in rests):
                detail = "rest %d-%d, %s, to the start of the first steady cycle" % (
                    pose.frames[rest[0]],
                    pose.frames[rest[1]],
                    _steps(contacts, pose, rest[0], start),
                )
                found.append(_Candidate(START, rest[0], start, 0.0, detail))
        before = [c for c in cycles if c.end <= rest[0]]
        if before:
            end = max(c.end for c in before)
            if not any(end <= r[1] < rest[0] for r in rests):
                detail = "from the end of the last steady cycle, %s, rest %d-%d" % (
                    _steps(contacts, pose, end, rest[1]),
                    pose.frames[rest[0]],
                    pose.frames[rest[1]],
                )
                found.append(_Candidate(STOP, end, rest[1], 0.0, detail))
    return found


def _choice(
    contacts: FootContacts, pose: LocalPose, start: int, end: int, kind: str, reason: str
) -> CycleChoice:
    feet, joints, speeds = pose_mismatch(pose, start, end)
    return CycleChoice(
        kind=kind,
        start=start,
        end=end,
        foot_mismatch=float(feet),
        joint_mismatch=float(joints),
        velocity_mismatch=float(speeds),
        contacts=contacts_inside(contacts, start, end),
        reason=reason,
    )


def evaluate_range(
    contacts: FootContacts,
    pose: LocalPose,
    start: int,
    end: int,
    kind: str | None = None,
    settings: CycleSettings = CycleSettings(),
) -> CycleChoice:
    """Mismatch and contacts of a range the user set (frame indices, inclusive). Without
    ``kind``, a range from rest to rest is a STEP, from rest a START, to rest a STOP, any other
    a CYCLE."""
    n = contacts.frame_count
    if not (0 <= start < end < n):
        raise MobilityError(
            "the range %d-%d is not inside the clip (frame indices 0-%d, start before end)"
            % (start, end, n - 1)
        )
    if kind is None:
        rests = rest_segments(contacts, pose, settings)
        starts, ends = (any(r[0] <= f <= r[1] for r in rests) for f in (start, end))
        kind = {(True, True): STEP, (True, False): START, (False, True): STOP}.get(
            (starts, ends), CYCLE
        )
    if kind not in KINDS:
        raise MobilityError("unknown clip kind %r; use one of %s" % (kind, ", ".join(KINDS)))
    choice = _choice(contacts, pose, start, end, kind, "")
    reason = "%s frames %d-%d, set by hand; %s" % (
        kind.capitalize(),
        pose.frames[start],
        pose.frames[end],
        _numbers(choice),
    )
    return replace(choice, reason=reason)


def _numbers(choice: CycleChoice) -> str:
    return (
        "its end poses differ by %.1f cm at the feet, %.1f cm on average over the joints, "
        "%.2f m/s in velocity"
        % (100 * choice.foot_mismatch, 100 * choice.joint_mismatch, choice.velocity_mismatch)
    )


def _chosen(contacts: FootContacts, pose: LocalPose, best: _Candidate, why: str) -> CycleChoice:
    choice = _choice(contacts, pose, best.start, best.end, best.kind, "")
    reason = "%s frames %d-%d: %s; %s" % (
        best.kind.capitalize(),
        pose.frames[best.start],
        pose.frames[best.end],
        why,
        _numbers(choice),
    )
    return replace(choice, reason=reason)


def controllers(
    contacts: FootContacts, pose: LocalPose, settings: CycleSettings = CycleSettings()
) -> list[CycleChoice]:
    """One controller of each kind the take holds, in KINDS order: the best-matching steady
    cycle (a cyclic clip: all of it), the first start step, the last stop step, the
    best-matching step from rest to rest."""
    n = contacts.frame_count
    if contacts.cyclic:
        choice = _choice(contacts, pose, 0, n - 1, CYCLE, "")
        return [replace(choice, reason="Cycle: the clip is cyclic, all of it; " + _numbers(choice))]
    rests = rest_segments(contacts, pose, settings)
    cycles = _gait_cycles(contacts, pose, rests, settings)
    steps = _rest_steps(contacts, pose, rests, cycles, settings)
    ends = _start_stop_steps(contacts, pose, rests, cycles)
    found = []
    if cycles:
        best = min(cycles, key=lambda c: c.score)
        why = "a full gait cycle, %s, the best-matching of %d steady ones" % (
            best.detail,
            len(cycles),
        )
        if rests:
            why += ", away from rest (frames %s)" % ", ".join(
                "%d-%d" % (pose.frames[a], pose.frames[b]) for a, b in rests
            )
        found.append(_chosen(contacts, pose, best, why))
    starts = [c for c in ends if c.kind == START]
    if starts:
        found.append(_chosen(contacts, pose, starts[0], "a start step (%s)" % starts[0].detail))
    stops = [c for c in ends if c.kind == STOP]
    if stops:
        found.append(_chosen(contacts, pose, stops[-1], "a stop step (%s)" % stops[-1].detail))
    if steps:
        best = min(steps, key=lambda c: c.score)
        why = "a step from rest to rest (%s)" % best.detail
        if len(steps) > 1:
            why += ", the best-matching of %d" % len(steps)
        found.append(_chosen(contacts, pose, best, why))
    return found


def describe(found: list[CycleChoice], frames: np.ndarray) -> str:
    """'cycle frames 98-141, start step frames 1-52' (``frames``: scene frame of each index)."""
    return ", ".join(
        "%s frames %d-%d" % (KIND_NAMES[c.kind], frames[c.start], frames[c.end]) for c in found
    )


def pick(
    found: list[CycleChoice], contacts: FootContacts, pose: LocalPose, kind: str | None = None
) -> CycleChoice:
    """The controller of ``kind`` among ``found``; without one, a step from rest to rest, else
    the cycle (see the module doc)."""
    if kind is not None and kind not in KINDS:
        raise MobilityError("unknown controller kind %r; use one of %s" % (kind, ", ".join(KINDS)))
    by_kind = {c.kind: c for c in found}
    if kind is None:
        chosen = by_kind.get(STEP) or by_kind.get(CYCLE)
        if chosen is None:
            raise MobilityError(
                "no steady gait cycle (contact to next contact of one foot, one contact of the "
                "other in between, away from rest) and no step from rest to rest in this clip "
                "(%d left and %d right contacts); check the contacts, or set the range by hand"
                % (len(contacts.intervals["l"]), len(contacts.intervals["r"]))
            )
        return chosen
    if kind not in by_kind:
        raise MobilityError(
            "this clip holds no %s (it holds %s); pick another controller, or set the range "
            "by hand" % (KIND_NAMES[kind], describe(found, pose.frames) or "none")
        )
    return by_kind[kind]


def extract_cycle(
    contacts: FootContacts,
    pose: LocalPose,
    settings: CycleSettings = CycleSettings(),
    kind: str | None = None,
) -> CycleChoice:
    """The controller of ``kind``, or by default the kind of the clip (see the module doc)."""
    return pick(controllers(contacts, pose, settings), contacts, pose, kind)
