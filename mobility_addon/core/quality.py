"""Quality of deformations (paper, "Coverage-Quality Maps"): the metric functions (IK reach
error, continuity, leg self-collision, foot skate), their settings, the per-sample results and
the map class of each sample. The legs they measure come from ``sampling.QualityModel`` (the
legs-only route); the class colours are in ``png``.

Everything is vectorised over samples (S) and frames (N); there is no Python loop over samples
or frames.

Metrics (defaults and their calibration in ``QualitySettings``):

- IK: per sample the sum of both ankles' shortfalls over the cycle (m) and the frames where
  either ankle misses its target by more than ``ik_tolerance``.
- Continuity: per leg joint (hip = thigh in its parent, knee = shin in the thigh, ankle = foot
  in the shin) the rotation change from frame to frame of the deformed result, against the
  original cycle's own largest change of that joint; a frame jumps when any joint's change
  exceeds that by more than ``continuity_margin`` (an angular speed, so the margin per frame
  scales with the frame rate as the changes do).
- Self-collision: a capsule per segment (thigh hip-knee, shin knee-ankle, foot ankle-toe tip),
  radii as fractions of each leg's thigh length; left against right for ``collision_pairs``;
  a frame collides when any pair's segment distance is below the sum of the radii.
- Foot skate: on contact frames (Landing and Supporting), the horizontal distance between the
  achieved ankle and its plant target (zero when the IK reaches); ``skate_ratio`` is the share
  of support time the foot slides relative to its plant faster than ``skate_speed`` (m/s),
  which does not depend on the frame rate.

Classes (paper, Figure 3): ``VALID`` (0, dark blue); ``ERRORS_1..3`` = 1, 2, 3 or more frames
with IK or continuity errors (lighter blues); collisions take precedence: ``COLLISIONS_1..4`` =
for map cells no sample reaches. ``png.CLASS_COLOURS`` holds their RGBA.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from . import kernels
from ._cf import dot, stacked
from .errors import MobilityError
from .lean import check_lean

SEGMENTS = ("thigh", "shin", "foot")
JOINTS = ("hip", "knee", "ankle")

# Map classes (paper, Figure 3). Collisions take precedence over IK and continuity errors.
NOT_COVERED = -1
VALID = 0  # dark blue: no frame with an IK, continuity or collision error
ERRORS_1, ERRORS_2, ERRORS_3 = 1, 2, 3  # lighter blues: frames with IK or continuity errors
COLLISIONS_1, COLLISIONS_2, COLLISIONS_3, COLLISIONS_4 = 4, 5, 6, 7  # green .. red
ERROR_CAP = 3  # ERRORS_3 means "3 or more"
COLLISION_CAP = 4  # COLLISIONS_4 means "4 or more"
CLASS_LABELS = (
    "fully valid",
    "1 frame with IK or continuity errors",
    "2 frames with IK or continuity errors",
    "3 or more frames with IK or continuity errors",
    "1 frame with leg collisions",
    "2 frames with leg collisions",
    "3 frames with leg collisions",
    "4 or more frames with leg collisions",
)
IK_TOLERANCE = 1e-3  # m for a 0.9 m leg: frames whose IK misses by more count as IK errors


@dataclass(frozen=True)
class QualitySettings:
    """Thresholds of the quality metrics. Lengths in metres for a 0.9 m leg, scaled to the
    character's (size.py); angles in radians; capsule radii relative to the thigh already.

    Defaults, measured on the 11 sample clips (the undeformed cycle is fully valid on all):

    - ``ik_tolerance`` 1 mm (``IK_TOLERANCE``, also what the deform operator reports): with
      the heel roll the leg IK either reaches or misses by far more, so 1 mm and 1 cm give the
      same dark-blue region on the ACCAD walk (241 of its 2023 covered planar cells).
    - ``continuity_margin`` 240 deg/s (8 deg per frame at 30 fps, 2 at 120 fps) above each
      joint's own largest change: the ACCAD joints change by up to 4.5-9.6 (hip), 6.4-13.6
      (knee), 5.2-12.4 (ankle) deg per frame at 30 fps. Smooth deformations stay mostly within
      180 deg/s of that; the jumps it is there to catch (an ankle flicking as a rolled foot
      eases out at release, a knee snapping) reach 360-1200 deg/s.
    - Capsule radii as fractions of the thigh length (0.44 m on the ACCAD rig): thigh 0.12
      (5.3 cm), shin 0.08 (3.5 cm), foot 0.08. The originals come as close as 0.29 thigh to
      thigh and 0.21 shin to shin (CMU walk at 120 fps), 0.23 foot to foot (ACCAD turn, side
      steps 0.25): the sums of radii (0.24, 0.16, 0.16) leave 2.2 cm of clearance or more.
    - ``skate_speed`` 0.1 m/s: a planted foot drifting 3 mm per frame at 30 fps.

    Motion an animator rejects although the IK reaches (issues 12 and 24). Each counts as a
    continuity error in the paper's classes (lighter blues) and has its own count
    (``speed_frames``, ..., face attributes and JSON). Each measures the pose as baked (the
    sampled legs, feet pivoted on the ball as Deform bakes them) against the capture's own range
    over its cycle, plus a margin; nothing is subtracted for what the deformation means to do,
    so a foot left behind while the body turns away from it is seen:

    - ``speed_factor`` 1.5: a frame where a leg joint (hip, knee, ankle) turns faster than 1.5
      times that joint's own fastest turn in the capture (a foot snapping at release).
    - ``heading_margin`` 20 deg: a contact frame where the pelvis heading against the planted
      foot's (its ankle-to-ball line on the floor) is outside the capture's own range over that
      foot's contact frames by more (ACCAD walk: 18 and 9 deg wide; right side step 22 and 27;
      issue 24's side step at -75 deg without the pivot: 101 deg from the pelvis).
    - ``knee_margin`` 30 deg: a contact frame where the knee points away from its foot (its
      offset from the hip-ankle line on the floor against the foot's heading) outside the
      capture's own range over contact frames by more (a stance leg wound up).
    - ``yaw_margin`` 20 deg: a frame held on one plant where the pelvis has turned over the foot
      since the contact outside the capture's own range of such turns by more.
    - ``heel_margin`` 20 deg: a contact frame where the heel is lifted (the foot's pitch about
      its ball) above the capture's own highest heel lift on contact frames by more.
    - ``crouch_margin`` 25 deg: a contact frame where the knee bends (the angle between thigh
      and shin) beyond the capture's own largest bend on contact frames by more (the walk at
      -0.75 m: 55-58 deg against the capture's 24-25, a shuffle).
    - ``balance_tolerance`` 2 cm (for a 0.9 m leg): a frame of a rest (both feet down and the
      capture slower than ``rest_speed``, 0.2 m/s for a 0.9 m leg, over the floor, or the
      double support a step starts from or ends in) where the centre of mass (``balance``:
      Winter's segment masses over the mapped bones) is further outside the support polygon of
      both planted feet than the capture's own worst over that rest by more (issue 24: the stop
      step compressed by 81 % stood with it 14.9 cm outside; the capture keeps it 3-4 cm
      inside). Counted as ``balance_frames``.
    - ``gait_balance_tolerance`` 13.5 cm (0.15 of a 0.9 m leg): the same in every other double
      support (walking), for the extrapolated centre of mass (``balance.extrapolated_centre``,
      Hof et al. 2005: the centre of mass plus its velocity over ``sqrt(g / 0.9 m)``), which is
      what says whether the feet can still catch a moving body; the centre of mass itself
      passes over a walk's double support (the ACCAD walk's is 1.4 cm outside it). Walking is
      a controlled fall: the capture's own extrapolated centre runs 18-25 cm (0.22-0.30 of its
      leg; ACCAD walk, CMU walk, ACCAD turns) outside its support in single stance, and its
      next step catches it; a double support may be further out than the capture's own by
      less than that. A walk turned along its path keeps within 1 cm of the capture's (turn 45
      deg); one turning its facing off its path (orientation) does not: its feet step where it
      faces while its body goes on along the path, 8-11 cm further out at 25 deg (kept), 16-23
      at 50, 24-29 at 75 (beyond; the ACCAD walk's dark-blue steps).
      Counted in ``balance_frames`` too.

    Collisions are judged against the capture's own clearance too: a capsule pair the capture
    itself overlaps (legs that pass close) collides only where a deformation brings it closer
    than the capture's own closest by more than ``collision_slack`` (5 mm for a 0.9 m leg;
    issue 25). Pairs the capture keeps apart collide as before, at any overlap.

    ``lean`` measures the deformations banked into their turns (``lean``, 0 = as captured),
    as Deform and Steps bake them with the same lean: the plants seen from the banked body.
    """

    LENGTHS: ClassVar[tuple[str, ...]] = (
        "ik_tolerance",
        "skate_speed",
        "balance_tolerance",
        "gait_balance_tolerance",
        "rest_speed",
        "collision_slack",
    )
    ik_tolerance: float = IK_TOLERANCE
    continuity_margin: float = np.radians(240.0)  # rad/s above the original's largest change
    thigh_radius: float = 0.12  # capsule radii as fractions of the leg's thigh length
    shin_radius: float = 0.08
    foot_radius: float = 0.08
    radii: tuple[float, float, float] | None = None  # (thigh, shin, foot) in m: overrides
    collision_pairs: tuple[tuple[str, str], ...] = (  # (left segment, right segment)
        ("thigh", "thigh"),
        ("shin", "shin"),
        ("foot", "foot"),
        ("thigh", "shin"),
        ("shin", "thigh"),
        ("shin", "foot"),
        ("foot", "shin"),
    )
    skate_speed: float = 0.1  # m/s of the foot relative to its plant
    speed_factor: float = 1.5  # times each joint's own fastest turn in the capture
    heading_margin: float = np.radians(20.0)  # planted foot against the pelvis, rad
    knee_margin: float = np.radians(30.0)  # knee-from-foot angle beyond the capture's range
    yaw_margin: float = np.radians(20.0)  # pelvis turn over a plant beyond the capture's range
    heel_margin: float = np.radians(20.0)  # heel lift above the capture's highest
    crouch_margin: float = np.radians(25.0)  # stance knee bend beyond the capture's largest
    balance_tolerance: float = 0.02  # m for a 0.9 m leg beyond the capture's worst at rest
    gait_balance_tolerance: float = 0.135  # m for a 0.9 m leg (0.15 of it), the XCoM in gait
    rest_speed: float = 0.2  # m/s for a 0.9 m leg: slower double support is a rest
    collision_slack: float = 0.005  # m for a 0.9 m leg closer than a capture's own overlap
    lean: float = 0.0  # the lean into turns the measured deformations have (``lean``)
    pivot_feet: bool = True  # the measured deformations pivot planted feet on the ball
    chunk: int = 1024  # samples per chunk (about 100 MB for 1024 samples of 40 frames)
    workers: int = 0  # threads over chunks; 0 = min(2, CPU count)

    def __post_init__(self):
        values = [self.ik_tolerance, self.continuity_margin, self.skate_speed, self.knee_margin]
        values += [self.speed_factor, self.heel_margin, self.yaw_margin, self.crouch_margin]
        values += [self.heading_margin, self.balance_tolerance, self.collision_slack]
        values += [self.gait_balance_tolerance]
        values += [self.rest_speed]
        values += [self.thigh_radius, self.shin_radius, self.foot_radius, *(self.radii or ())]
        if min(values) < 0 or not np.all(np.isfinite(values)):
            raise MobilityError("quality thresholds and radii must be finite and not negative")
        if self.radii is not None and len(self.radii) != 3:
            raise MobilityError("radii are (thigh, shin, foot) in metres")
        bad = [s for pair in self.collision_pairs for s in pair if s not in SEGMENTS]
        if bad:
            raise MobilityError("unknown leg segments in collision pairs: " + ", ".join(bad))
        check_lean(self.lean)
        if self.chunk < 1 or self.workers < 0:
            raise MobilityError("chunk must be at least 1 and workers not negative")

    def thread_count(self) -> int:
        return self.workers or min(2, os.cpu_count() or 1)

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = (
                [list(p) for p in value]
                if f.name == "collision_pairs"
                else (list(value) if isinstance(value, tuple) else value)
            )
        return out

    @classmethod
    def from_dict(cls, data: dict) -> QualitySettings:
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        if kwargs.get("radii") is not None:
            kwargs["radii"] = tuple(kwargs["radii"])
        if "collision_pairs" in kwargs:
            kwargs["collision_pairs"] = tuple(tuple(p) for p in kwargs["collision_pairs"])
        return cls(**kwargs)


@dataclass(frozen=True)
class SampleQuality:
    """Per-sample results, arrays of the parameters' common shape."""

    ik_frames: np.ndarray  # int: frames where an ankle misses its target by > ik_tolerance
    ik_error_sum: np.ndarray  # m: sum of both ankles' shortfalls over the frames
    ik_error_max: np.ndarray  # m: the largest shortfall
    continuity_frames: np.ndarray  # int: frames with any continuity error (the seven below too)
    continuity_excess: np.ndarray  # rad: largest change beyond the original's (0 if none)
    speed_frames: np.ndarray  # int: frames where a leg joint turns > speed_factor x capture's
    knee_frames: np.ndarray  # int: frames where a knee points away from its foot (knee_margin)
    heel_frames: np.ndarray  # int: contact frames with the heel lifted beyond the capture's
    yaw_frames: np.ndarray  # int: frames where the pelvis turns over a planted foot too far
    crouch_frames: np.ndarray  # int: contact frames with a knee bent beyond the capture's
    heading_frames: np.ndarray  # int: contact frames with the foot turned from the pelvis
    balance_frames: np.ndarray  # int: double-support frames off balance (rest or gait)
    speed_ratio: np.ndarray  # largest joint speed over that joint's fastest in the capture
    error_frames: np.ndarray  # int: frames with an IK or a continuity error (either)
    collision_frames: np.ndarray  # int: frames where the legs' capsules intersect
    clearance: np.ndarray  # m: smallest capsule distance over frames and pairs (< 0: overlap)
    skate_max: np.ndarray  # m: largest horizontal slide of a foot from its plant on contact
    skate_ratio: np.ndarray  # share of support time sliding faster than skate_speed
    classes: np.ndarray  # int8 class codes

    def __getitem__(self, index) -> SampleQuality:
        return SampleQuality(*(getattr(self, f.name)[index] for f in fields(self)))

    def as_arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


FIELDS = tuple(f.name for f in fields(SampleQuality))


def classify(error_frames, collision_frames) -> np.ndarray:
    """Class codes (int8): collisions first (1, 2, 3, >= 4 frames), then IK or continuity error
    frames (0, 1, 2, >= 3)."""
    error_frames = np.asarray(error_frames)
    collision_frames = np.asarray(collision_frames)
    errors = np.minimum(error_frames, ERROR_CAP)
    collisions = COLLISIONS_1 - 1 + np.minimum(collision_frames, COLLISION_CAP)
    return np.where(collision_frames > 0, collisions, errors).astype(np.int8)


def _clip01(x):
    return np.minimum(np.maximum(x, 0.0), 1.0)


# --- metrics --------------------------------------------------------------------------------


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance between segments p1-q1 and p2-q2, points component-first (3, ...) with any
    broadcastable trailing shape. Closest points by clamped line parameters (Ericson, Real-Time
    Collision Detection 5.1.9), degenerate segments (points) included."""
    return _segment_distance(q1 - p1, q2 - p2, p1 - p2)


def _segment_distance(d1, d2, r, a=None, e=None):
    """Distance of segments p1 + s d1 and p2 + t d2 (s, t in [0, 1]) with r = p1 - p2; the
    squared lengths a = |d1|^2, e = |d2|^2 may be passed when shared between pairs."""
    eps = 1e-12
    a = dot(d1, d1) if a is None else a
    e = dot(d2, d2) if e is None else e
    if (kernel := kernels.get("segment_distance")) is not None:
        return kernels.segment_distance(kernel, d1, d2, r, a, e)
    b, c, f = dot(d1, d2), dot(d1, r), dot(d2, r)
    a_ok, e_ok = a > eps, e > eps
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    general = denom > eps * a_safe * e_safe
    s = np.where(general, _clip01((b * f - c * e) / np.where(general, denom, 1.0)), 0.0)
    t = (b * s + f) / e_safe
    t_clamped = _clip01(t)
    s = np.where(t != t_clamped, _clip01((b * t_clamped - c) / a_safe), s)  # t clamped: new s
    s = np.where(a_ok, s, 0.0)  # first segment a point
    t = np.where(e_ok, t_clamped, 0.0)  # second a point: s from the first's projection
    s = np.where(e_ok | ~a_ok, s, _clip01(-c / a_safe))
    g0 = r[0] + d1[0] * s - d2[0] * t
    g1 = r[1] + d1[1] * s - d2[1] * t
    g2 = r[2] + d1[2] * s - d2[2] * t
    return np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


def ik_errors(shortfall, tolerance: float):
    """(bad (S, N) frames where an ankle (last axis) misses by more than `tolerance`, sum (S,)
    of the shortfalls, largest shortfall (S,)) of shortfalls (S, N, legs) in m."""
    shortfall = np.asarray(shortfall, dtype=float)
    bad = (shortfall > tolerance).any(axis=-1)
    return bad, shortfall.sum(axis=(-2, -1)), shortfall.max(axis=(-2, -1), initial=0.0)


def continuity_errors(changes, limits):
    """(jump (S, N), excess (S,)): frames where any joint's change from the previous frame,
    `changes` (S, N-1) per joint, is over that joint's limit (rad), and the largest excess."""
    first = np.asarray(changes[0])
    jump = np.zeros(first.shape[:-1] + (first.shape[-1] + 1,), dtype=bool)
    excess = np.zeros(first.shape[:-1])
    for change, limit in zip(changes, limits):
        over = np.asarray(change) - limit
        jump[..., 1:] |= over > 0
        excess = np.maximum(excess, over.max(axis=-1, initial=0.0))
    return jump, excess


def collisions(left: dict, right: dict, radii, pairs, allowance=None):
    """(collide (S, N), clearance (S,)) of capsules around the segments of two legs.

    left, right: segment name -> (start, end) points (3, S, N); radii (2, 3) per leg and
    segment (SEGMENTS order); pairs: (left segment, right segment) names; allowance (pairs,)
    m: how far each pair's capsules may overlap before a frame collides (the capture's own
    overlap, ``QualityModel``; 0 by default). The clearance is the smallest distance minus the
    sum of radii over frames and pairs (negative = overlap)."""
    allowance = np.zeros(len(pairs)) if allowance is None else np.asarray(allowance, dtype=float)
    collide, clearance = None, None
    for margin, room in zip(_pair_margins(left, right, radii, pairs), allowance):
        bad = margin < -room
        collide = bad if collide is None else collide | bad
        low = margin.min(axis=-1)
        clearance = low if clearance is None else np.minimum(clearance, low)
    if collide is None or clearance is None:  # no pairs: nothing collides
        shape = np.broadcast_shapes(*(np.shape(p)[1:] for s in (left, right) for p in s["shin"]))
        return np.zeros(shape, dtype=bool), np.full(shape[:-1], np.inf)
    return collide, clearance


def pair_clearances(left: dict, right: dict, radii, pairs) -> np.ndarray:
    """(pairs, S) each pair's smallest distance minus the sum of radii over the frames."""
    return np.stack([m.min(axis=-1) for m in _pair_margins(left, right, radii, pairs)])


# numbers (pairs x points) up to which ``_pair_margins`` measures every pair in one numpy call:
# a Deform's one sample, where the calls are what cost; above, pair by pair (a map's chunk)
PAIRS_TOGETHER = 1 << 12


def _pair_margins(left: dict, right: dict, radii, pairs):
    """Per pair, the distance of the two segments minus the sum of their radii (S, N)."""
    radii = np.asarray(radii, dtype=float)
    spans = [{}, {}]  # per leg and segment: (direction, squared length), shared between pairs
    for k, side in enumerate((left, right)):
        for name in {pair[k] for pair in pairs}:
            d = side[name][1] - side[name][0]
            spans[k][name] = (d, dot(d, d))
    shape = np.broadcast_shapes(*(np.shape(p)[1:] for side in (left, right) for p in side["shin"]))
    radius = [radii[0, SEGMENTS.index(a)] + radii[1, SEGMENTS.index(b)] for a, b in pairs]
    if len(pairs) > 1 and len(pairs) * int(np.prod(shape)) <= PAIRS_TOGETHER:
        vectors = (3,) + shape  # the same numbers on a new axis of pairs
        gaps = _segment_distance(
            stacked([spans[0][a][0] for a, _ in pairs], 1, vectors),
            stacked([spans[1][b][0] for _, b in pairs], 1, vectors),
            stacked([left[a][0] - right[b][0] for a, b in pairs], 1, vectors),
            stacked([spans[0][a][1] for a, _ in pairs], 0, shape),
            stacked([spans[1][b][1] for _, b in pairs], 0, shape),
        )
        yield from (gap - r for gap, r in zip(gaps, radius))
        return
    for (a, b), r in zip(pairs, radius):
        (d1, aa), (d2, ee) = spans[0][a], spans[1][b]
        gap = _segment_distance(d1, d2, left[a][0] - right[b][0], aa, ee)
        yield np.broadcast_to(gap - r, shape)


def foot_skate(ankle_xy, target_xy, yaw, contact, anchors, fps: float, speed: float):
    """One foot's slide from its plant on contact frames: (largest horizontal distance (S,),
    count of frame steps (S,) sliding faster than `speed` m/s, frame steps held on one plant).

    ankle_xy, target_xy: (2, S, N) in the body frame; yaw (S, N) turns the body frame into the
    world (the slide's speed is measured in the world); contact (N,) bool; anchors (N,)."""
    contact = np.asarray(contact, dtype=bool)
    anchors = np.asarray(anchors)
    dx, dy = ankle_xy[0] - target_xy[0], ankle_xy[1] - target_xy[1]
    count = dx.shape[0]
    if not contact.any():
        return np.zeros(count), np.zeros(count), 0
    worst = np.hypot(dx, dy)[:, contact].max(axis=-1)
    c, s = np.cos(yaw), np.sin(yaw)
    wx, wy = c * dx - s * dy, s * dx + c * dy
    held = contact[1:] & contact[:-1] & (anchors[1:] == anchors[:-1])
    step = np.hypot(np.diff(wx, axis=-1), np.diff(wy, axis=-1))[:, held] * fps
    return worst, (step > speed).sum(axis=-1).astype(float), int(held.sum())
