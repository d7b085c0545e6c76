"""Quality of deformations (paper, "Coverage-Quality Maps"): IK reach error, continuity, leg
self-collision and foot skate per parameter sample, and the map class of each sample.

Everything is vectorised over samples (S) and frames (N), in chunks of samples (threads over
chunks) to bound memory; there is no Python loop over samples or frames.

The legs-only route. Every metric here is invariant under the rigid ground delta
``D_i = G'_i G_i^-1`` of its frame (a turn about Z and a floor translation, shared by both
legs): distances, shortfalls, joint-local rotations. So the legs are solved in the *body frame*
(``D_i^-1`` applied), where the rigidly carried leg is the original one, constant over samples,
and only the plant moves: ``D_a P`` becomes ``E_i P`` with the planar motion ``E_i = D_i^-1 D_a``
(``a`` = the plant's contact frame), computed with complex numbers. ``QualityModel.solve``
hands that to the controller's own leg IK, ``legs._solve_joints_cf``, component-first: the
original leg as constants (3, 1, N), the plants (3, S, N); each leg comes back as a
``legs.SolvedLeg`` (S, N, 3).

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
1, 2, 3, 4 or more frames with collisions (green, yellow, orange, red); ``NOT_COVERED`` (-1)
for map cells no sample reaches. ``CLASS_COLOURS`` holds their RGBA.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields, replace
from typing import ClassVar

import numpy as np

from ._cf import aos, aos_matrix, dot, mm, mtm, mv, soa, soa_matrix
from .deform import deform_trajectory
from .errors import MobilityError
from .lean import check_lean
from .legs import SolvedLeg, _solve_joints_cf, similarity_inverse
from .phases import LANDING, SUPPORTING
from .size import scaled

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
# RGBA in [0, 1], indexed by class code: the paper's dark blue, lighter blues, green, yellow,
# orange, red.
CLASS_COLOURS = np.array(
    [
        (0.02, 0.11, 0.50, 1.0),
        (0.13, 0.38, 0.82, 1.0),
        (0.38, 0.62, 0.95, 1.0),
        (0.66, 0.82, 1.00, 1.0),
        (0.16, 0.70, 0.22, 1.0),
        (1.00, 0.88, 0.10, 1.0),
        (1.00, 0.55, 0.05, 1.0),
        (0.86, 0.06, 0.06, 1.0),
    ]
)
NOT_COVERED_COLOUR = np.array((1.0, 1.0, 1.0, 0.0))  # white, see-through (PNG and scene alike)
STRAIGHT = 0.05  # of the thigh: a knee closer to the hip-ankle line on the floor has no direction
STEEP = np.radians(60.0)  # a foot's ankle-to-ball line steeper than this has no heading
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

    Motion an animator rejects although the IK reaches (issue 12). Each counts as a continuity
    error in the paper's classes (lighter blues) and has its own count (``speed_frames``, ...,
    face attributes and JSON). All are relative to the capture's own motion:

    - ``speed_factor`` 1.5: a frame where a leg joint (hip, knee, ankle) turns faster than 1.5
      times that joint's own fastest turn in the capture (a foot snapping at release).
    - ``knee_margin`` 30 deg: a contact frame where the knee points further from its foot than
      in the capture at that frame by more, beyond the turn the deformation means to put
      between them (a stance leg wound up by the body turning over a planted foot while it
      barely moves; a knee swinging sideways off the plant is a joint too fast, above); the
      knee's direction is its offset from the hip-ankle line, the foot's heading its
      ankle-to-ball line, both on the floor.
    - ``heel_factor`` 1.5: a contact frame where the heel is lifted (the foot's pitch about its
      ball) above the capture's at that frame by more than 1.5 times the capture's own range of
      heel lift over that foot's contact frames (ACCAD walk: 24 and 35 deg, so 36 and 53; right
      side step: 16 and 14 deg, so 23 and 21). A body turned over its plant by a large
      orientation lifts the heel a little to keep the ball planted (the side step at -75 deg:
      14-15 deg above the capture over its final rest); issue 12's wound-up stance leg stood
      30-44 deg above it.
    - ``crouch_factor`` 1.5: a contact frame where the knee bends (the angle between thigh and
      shin) beyond the capture's at that frame by more than 1.5 times the capture's own largest
      knee bend over that foot's contact frames (ACCAD walk: 24 and 25 deg, so 36 and 38). A
      compression keeps the hips at the capture's height and folds the stance leg: the walk at
      -0.75 m bends 55-58 deg, 42 more than the capture (issue 12: a shuffle); at -0.3 m 32
      more, at +0.6 m 27 more.
    - ``yaw_factor`` 1: a frame held on one plant where the pelvis has turned over the foot
      since its contact, beyond the turn the deformation means to put there, by more than the
      capture's own turn at that frame plus the capture's own largest such turn of that foot
      (ACCAD walk: 18 and 4 deg; right side step: 13 and 21 deg).

    The turn a deformation means to put over a plant is measured in the deformed trajectory's
    frame: the turn turns the body by ``phi`` times the share of the path walked since the
    plant's contact, the way the default ``DISPLACEMENT`` weighting distributes it, and the
    orientation by ``psi`` times the share of the frames since then (``intended_turns``, as
    ``deform.TrajectoryShape`` spreads it). An orientation change is meant to turn the body over
    its plants (the paper's Figure 4 has cells where all of -75..75 deg are valid); turning a
    body that stands still over its foot while the path turns (``UNIFORM`` weights on a step to
    rest, the defect of issue 12) is not: that excess is what the two checks see. Compared with
    the capture alone, the checks would reject every large orientation.

    ``lean`` measures the deformations banked into their turns (``lean``, 0 = as captured),
    as Deform and Steps bake them with the same lean: the plants seen from the banked body.
    """

    LENGTHS: ClassVar[tuple[str, ...]] = ("ik_tolerance", "skate_speed")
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
    knee_margin: float = np.radians(30.0)  # knee-from-foot angle beyond the capture's
    heel_factor: float = 1.5  # times the capture's own heel-lift range on contact frames
    yaw_factor: float = 1.0  # times the capture's own largest pelvis turn over a plant
    crouch_factor: float = 1.5  # times the capture's own largest stance knee bend
    lean: float = 0.0  # the lean into turns the measured deformations have (``lean``)
    chunk: int = 1024  # samples per chunk (about 100 MB for 1024 samples of 40 frames)
    workers: int = 0  # threads over chunks; 0 = min(2, CPU count)

    def __post_init__(self):
        values = [self.ik_tolerance, self.continuity_margin, self.skate_speed, self.knee_margin]
        values += [self.speed_factor, self.heel_factor, self.yaw_factor, self.crouch_factor]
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
    continuity_frames: np.ndarray  # int: frames with any continuity error (the four below too)
    continuity_excess: np.ndarray  # rad: largest change beyond the original's (0 if none)
    speed_frames: np.ndarray  # int: frames where a leg joint turns > speed_factor x capture's
    knee_frames: np.ndarray  # int: frames where a knee points away from its foot (knee_margin)
    heel_frames: np.ndarray  # int: contact frames with the heel lifted beyond the capture's
    yaw_frames: np.ndarray  # int: frames where the pelvis turns over a planted foot too far
    crouch_frames: np.ndarray  # int: contact frames with a knee bent beyond the capture's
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


def class_colours(classes) -> np.ndarray:
    """RGBA (..., 4) of class codes; NOT_COVERED is transparent."""
    classes = np.asarray(classes)
    table = np.vstack([CLASS_COLOURS, NOT_COVERED_COLOUR])  # index -1 = not covered
    return table[np.where(classes < 0, -1, classes)]


# Points are component-first (3, ...) and rotations (3, 3, ...), as in ``_cf``.


def _clip01(x):
    return np.minimum(np.maximum(x, 0.0), 1.0)


def _rz(c, s):
    """Rotations about Z (3, 3, ...) of cosines and sines (...)."""
    out = np.zeros((3, 3) + np.shape(c))
    out[0, 0] = out[1, 1] = c
    out[0, 1], out[1, 0] = -s, s
    out[2, 2] = 1.0
    return out


def _rotations(m: np.ndarray) -> np.ndarray:
    """Rotation part (N, 3, 3) of world matrices, columns normalised (object scale removed)."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def _change_angles(local: np.ndarray) -> np.ndarray:
    """Rotation angle between consecutive frames (..., N-1) of rotations (3, 3, ..., N):
    ``|A - B|_F = 2 sqrt(2) sin(angle / 2)``, accurate for small angles too."""
    d = local[..., 1:] - local[..., :-1]
    norm = np.sqrt(np.einsum("ij...,ij...->...", d, d))
    return 2.0 * np.arcsin(np.minimum(norm / (2.0 * np.sqrt(2.0)), 1.0))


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


def collisions(left: dict, right: dict, radii, pairs):
    """(collide (S, N), clearance (S,)) of capsules around the segments of two legs.

    left, right: segment name -> (start, end) points (3, S, N); radii (2, 3) per leg and
    segment (SEGMENTS order); pairs: (left segment, right segment) names. The clearance is the
    smallest distance minus the sum of radii over frames and pairs (negative = overlap)."""
    radii = np.asarray(radii, dtype=float)
    shape = np.broadcast_shapes(*(np.shape(p)[1:] for side in (left, right) for p in side["shin"]))
    collide = np.zeros(shape, dtype=bool)
    clearance = np.full(shape[:-1], np.inf)
    spans = [{}, {}]  # per leg and segment: (direction, squared length), shared between pairs
    for k, side in enumerate((left, right)):
        for name in {pair[k] for pair in pairs}:
            d = side[name][1] - side[name][0]
            spans[k][name] = (d, dot(d, d))
    for a, b in pairs:
        (d1, aa), (d2, ee) = spans[0][a], spans[1][b]
        gap = _segment_distance(d1, d2, left[a][0] - right[b][0], aa, ee)
        margin = gap - (radii[0, SEGMENTS.index(a)] + radii[1, SEGMENTS.index(b)])
        collide |= margin < 0
        clearance = np.minimum(clearance, margin.min(axis=-1))
    return collide, clearance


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


# --- the legs-only route --------------------------------------------------------------------


@dataclass(frozen=True)
class _Leg:
    """One leg's constants: the original cycle's joints, which are the rigidly carried leg in
    the body frame, points (3, 1, N) and rotations (3, 3, N), scale removed."""

    side: str
    hip: np.ndarray  # (3, 1, N) each
    knee: np.ndarray
    ankle: np.ndarray
    forward: np.ndarray  # the foot's forward direction given to the IK
    ball: np.ndarray | None  # the ball of the foot (toe head); None without a toe
    tip: np.ndarray  # toe tip (or foot tail) minus ankle, in the foot's frame
    anchors: np.ndarray  # (N,) plant contact frame per frame
    weight: np.ndarray  # (N,) IK weight
    contact: np.ndarray  # (N,) bool, Landing or Supporting
    plant_u: np.ndarray  # (N,) complex: the foot's floor position in the anchor's ground frame
    plant_z: np.ndarray  # (N,) the foot's height
    parent_t: np.ndarray  # (3, 3, N) the thigh's parent transposed; the thigh, shin, foot
    thigh: np.ndarray
    shin: np.ndarray
    foot: np.ndarray
    original: tuple  # the original joint-local rotations (hip, knee, ankle), (3, 3, N) each
    thigh_length: float
    held: np.ndarray  # (N,) bool: contact frames on the same plant as the frame before
    ball_local: np.ndarray  # (3, 1, 1) the ball of the foot minus the ankle, foot's frame
    pose: tuple = ()  # the capture's (knee-from-foot angle, heel lift, pelvis over foot) (N,)
    heel_margin: float = 0.0  # rad: the capture's own range of heel lift on contact frames
    yaw_margin: float = 0.0  # rad: the capture's own largest pelvis turn over a plant
    bend_margin: float = 0.0  # rad: the capture's own largest knee bend on contact frames


@dataclass(frozen=True)
class LegSamples:
    legs: tuple[SolvedLeg, SolvedLeg]  # left, right, in the body frame (``D_i^-1`` world)
    yaw: np.ndarray  # (S, N) the delta's yaw alpha_i: body frame -> world
    turn: np.ndarray | None = None  # (S,) the samples' turn and orientation, rad
    orientation: np.ndarray | None = None

    @property
    def shortfall(self) -> np.ndarray:
        return np.stack([leg.shortfall for leg in self.legs], axis=-1)  # (S, N, 2)


class QualityModel:
    """Everything the metrics need of a controller, computed once."""

    def __init__(self, controller, settings: QualitySettings = QualitySettings()):
        self.controller = controller
        self.settings = settings = scaled(settings, controller.analysis.size_factor)
        self.shape = controller.shape
        traj = controller.trajectory
        self.ground_xy = traj.xy[:, 0] + 1j * traj.xy[:, 1]  # (N,)
        self.ground_turn = np.exp(1j * traj.theta)  # (N,)
        self.ground_theta = traj.theta
        self.fps = float(controller.clip.fps)
        self.frame_count = controller.frame_count
        step = np.abs(np.diff(self.ground_xy))
        walked = np.concatenate([[0.0], np.cumsum(step)])
        # k_i of the DISPLACEMENT weighting: the share of the path walked by frame i
        moved = walked[-1] > 1e-6
        self.even_share = np.linspace(0.0, 1.0, len(walked))  # the orientation's i / M
        self.motion_share = walked / walked[-1] if moved else self.even_share
        self.legs = tuple(self._leg(controller, ch) for ch in controller.chains)
        self.radii = self._radii()
        original = self.original_changes()  # (2, 3, N-1)
        self.original_max_change = original.max(axis=-1)  # (2, 3) per leg and joint, rad
        self.change_limit = self.original_max_change + settings.continuity_margin / self.fps

    def _leg(self, controller, chain) -> _Leg:
        w = controller.world
        sk = controller.clip.skeleton
        parent = int(sk.parents[chain.thigh])
        if not controller.moved[chain.thigh] or (parent >= 0 and not controller.moved[parent]):
            raise MobilityError("the legs must ride with the trajectory's carrier to be measured")
        hip, knee, ankle = (w[:, b, :3, 3] for b in (chain.thigh, chain.shin, chain.foot))
        if chain.toe >= 0:
            ball = w[:, chain.toe, :3, 3]
            forward = ball - ankle
            tip = ball + _length_or(sk.lengths[chain.toe], 0.0) * w[:, chain.toe, :3, 1]
        else:
            ball = None
            forward = w[:, chain.foot, :3, 1]
            tip = ankle + _length_or(sk.lengths[chain.foot], 0.15) * w[:, chain.foot, :3, 1]
        anchors = controller.anchors[chain.side]
        codes = controller.phases.codes[chain.side]
        foot_xy = ankle[:, 0] + 1j * ankle[:, 1]
        plant_u = np.conj(self.ground_turn[anchors]) * (foot_xy - self.ground_xy[anchors])
        par = _rotations(w[:, parent]) if parent >= 0 else _rotations(controller.clip.object_matrix)
        foot_rot = _rotations(w[:, chain.foot])
        thigh, shin = (soa_matrix(_rotations(w[:, b])) for b in (chain.thigh, chain.shin))
        foot = soa_matrix(foot_rot)
        parent_t = soa_matrix(np.swapaxes(par, -1, -2))

        def points(v):
            return None if v is None else soa(v)[:, None]

        contact = (codes == SUPPORTING) | (codes == LANDING)
        tip_world = ball if ball is not None else tip
        ball_local = np.linalg.solve(foot_rot, (tip_world - ankle)[..., None])[..., 0]
        leg = _Leg(
            side=chain.side,
            hip=points(hip),
            knee=points(knee),
            ankle=points(ankle),
            forward=points(forward),
            ball=points(ball),
            tip=points(np.linalg.solve(foot_rot, (tip - ankle)[..., None])[..., 0]),
            anchors=anchors,
            weight=np.asarray(controller.phases.weights[chain.side], dtype=float),
            contact=(codes == SUPPORTING) | (codes == LANDING),
            plant_u=plant_u,
            plant_z=ankle[:, 2],
            parent_t=parent_t,
            thigh=thigh,
            shin=shin,
            foot=foot,
            original=(mm(parent_t, thigh), mtm(thigh, shin), mtm(shin, foot)),
            thigh_length=float(np.linalg.norm(knee - hip, axis=-1).mean()),
            held=np.concatenate(
                [[False], contact[1:] & contact[:-1] & (anchors[1:] == anchors[:-1])]
            ),
            ball_local=soa(ball_local.mean(axis=0))[:, None, None],
        )
        pose = self._pose_angles(leg, leg.hip, leg.knee, leg.ankle, leg.foot)
        lift, bend = pose[1][0][contact], pose[3][0][contact]
        return replace(
            leg,
            pose=tuple(p[0] for p in pose),
            heel_margin=float(np.ptp(lift)) if lift.size else 0.0,
            bend_margin=float(bend.max(initial=0.0)),
            yaw_margin=float(np.nan_to_num(np.abs(pose[2][0][leg.held])).max(initial=0.0)),
        )

    def _pose_angles(self, leg: _Leg, hip, knee, ankle, foot):
        """(knee-from-foot angle, heel lift, pelvis turn over the plant since its contact, knee
        bend: the angle between thigh and shin), each (S, N) rad, of a leg's joints (3, S, N)
        and foot rotations (3, 3, S, N) in the body frame. The knee's direction is its offset
        from the hip-ankle line, the foot's heading the ankle-to-ball line; both on the floor (a
        heel roll turns the foot about an axis across that line, so it never changes the
        heading). A leg almost straight (that offset
        under ``STRAIGHT`` of the thigh on the floor) has no knee direction, and a foot standing
        on its toes (that line steeper than ``STEEP``) no heading: NaN, never an error (their
        directions would be rounding noise)."""
        axis = ankle - hip
        axis = axis / np.sqrt(np.maximum(dot(axis, axis), 1e-18))
        bend = knee - hip
        bend = bend - dot(bend, axis) * axis
        ball = mv(foot, leg.ball_local)
        steep = np.abs(ball[2]) > np.sin(STEEP) * np.sqrt(dot(ball, ball))
        foot_yaw = np.where(steep, np.nan, np.arctan2(ball[1], ball[0]))
        straight = np.hypot(bend[0], bend[1]) < STRAIGHT * leg.thigh_length
        knee_angle = _wrap_angle(np.arctan2(bend[1], bend[0]) - foot_yaw)
        knee_angle = np.where(straight, np.nan, knee_angle)
        lift = np.arctan2(-ball[2], np.hypot(ball[0], ball[1]))
        over = _wrap_angle(self.ground_theta - foot_yaw)
        turn = _wrap_angle(over - over[..., leg.anchors])
        thigh, shin = knee - hip, ankle - knee
        cos = dot(thigh, shin) / np.sqrt(np.maximum(dot(thigh, thigh) * dot(shin, shin), 1e-18))
        bent = np.arccos(np.clip(cos, -1.0, 1.0))
        return knee_angle, lift, np.where(leg.held, turn, 0.0), bent

    def intended_turns(self, leg: _Leg, turn, orientation) -> np.ndarray:
        """The turn of the body over leg's plant the deformation means (S, N), rad, for
        samples' turn and orientation (S,): ``turn (k_i - k_a) + orientation (i - a) / M`` with
        k the share of the path walked (``motion_share``) and a the plant's contact; 0 off the
        plant."""

        def since_contact(k):
            return np.where(leg.held, k - k[leg.anchors], 0.0)

        turn = np.asarray(turn, dtype=float)[:, None]
        orientation = np.asarray(orientation, dtype=float)[:, None]
        return turn * since_contact(self.motion_share) + orientation * since_contact(
            self.even_share
        )

    def _radii(self) -> np.ndarray:
        """(2, 3) capsule radii per leg and segment, m."""
        s = self.settings
        if s.radii is not None:
            return np.tile(np.asarray(s.radii, dtype=float), (2, 1))
        fractions = np.array([s.thigh_radius, s.shin_radius, s.foot_radius])
        return np.array([leg.thigh_length * fractions for leg in self.legs])

    def original_changes(self) -> np.ndarray:
        """(2, 3, N-1) joint rotation changes of the original cycle, per leg and joint."""
        return np.stack([[_change_angles(m) for m in leg.original] for leg in self.legs])

    # -- per sample --

    def solve(self, stretch, turn, orientation) -> LegSamples:
        """The legs of flat parameter arrays (S,) after IK (``legs._solve_joints_cf``), in the
        body frame: the carried leg is the original (3, 1, N), only the plant moves (3, S, N)."""
        traj = deform_trajectory(self.shape, stretch, turn, orientation)
        xy = traj.xy[..., 0] + 1j * traj.xy[..., 1]  # (S, N)
        turn_d = np.exp(1j * traj.theta)  # (S, N)
        yaw = traj.theta - self.ground_theta  # alpha_i, (S, N)
        # body frame of frame i: z -> conj(e^{i theta'_i}) e^{i theta_i} (z - p'_i) + p_i
        to_body = np.conj(turn_d) * self.ground_turn
        unbank = self._unbank(traj) if self.settings.lean else None
        solved = []
        for leg in self.legs:
            a = leg.anchors
            plant = self.ground_xy + to_body * (turn_d[:, a] * leg.plant_u + xy[:, a] - xy)
            twist = yaw[:, a] - yaw  # the plant's yaw in the body frame
            ankle = np.stack([plant.real, plant.imag, np.broadcast_to(leg.plant_z, plant.shape)])
            spin = _rz(np.cos(twist), np.sin(twist))  # the plant's turn from the carried foot
            if unbank is not None:
                ankle, spin = mv(unbank[0], ankle) + unbank[1], mm(unbank[0], spin)
            thigh, shin, foot, knee, ankle, target, shortfall = _solve_joints_cf(
                leg.hip,
                leg.knee,
                leg.ankle,
                leg.forward,
                leg.ball,
                ankle,
                spin,
                leg.weight,
                self.controller.timing[leg.side],
            )
            solved.append(
                SolvedLeg(
                    knee=aos(knee),
                    ankle=aos(ankle),
                    target=aos(target),
                    shortfall=shortfall,
                    thigh=aos_matrix(mm(thigh, leg.thigh)),  # body-frame rotations
                    shin=aos_matrix(mm(shin, leg.shin)),
                    foot=aos_matrix(mm(foot, leg.foot)),
                )
            )
        turn, orientation = (np.broadcast_to(p, yaw.shape[:1]) for p in (turn, orientation))
        return LegSamples(legs=tuple(solved), yaw=yaw, turn=turn, orientation=orientation)

    def _unbank(self, traj) -> tuple[np.ndarray, np.ndarray]:
        """The lean's banks undone in the body frame, ``(L D)^-1 D``: rotations (3, 3, S, N)
        and translations (3, S, N) that take a plant from the unbanked body frame to the
        banked one (``Controller.banked``)."""
        c = self.controller
        delta = traj.matrices() @ c.ground_inverse
        banked = c.banked(delta, traj, self.settings.lean, 1.0, False)
        undo = similarity_inverse(banked) @ delta
        return soa_matrix(undo[..., :3, :3]), soa(undo[..., :3, 3])

    def segments(self, legs: LegSamples, k: int) -> dict:
        """Segment end points of leg k by segment name, component-first (3, S, N), as
        ``collisions`` takes them."""
        leg, got = self.legs[k], legs.legs[k]
        knee, ankle = soa(got.knee), soa(got.ankle)
        tip = ankle + mv(soa_matrix(got.foot), leg.tip)
        hip = np.broadcast_to(leg.hip, ankle.shape)
        return {"thigh": (hip, knee), "shin": (knee, ankle), "foot": (ankle, tip)}

    def local_rotations(self, legs: LegSamples, k: int) -> tuple[np.ndarray, ...]:
        """Joint-local rotations (hip, knee, ankle) of leg k, component-first (3, 3, S, N): the
        thigh in its parent, the shin in the thigh, the foot in the shin."""
        got = legs.legs[k]
        thigh, shin, foot = (soa_matrix(m) for m in (got.thigh, got.shin, got.foot))
        return mm(self.legs[k].parent_t, thigh), mtm(thigh, shin), mtm(shin, foot)

    def joint_changes(self, legs: LegSamples, k: int) -> tuple[np.ndarray, ...]:
        """Rotation change from frame to frame (hip, knee, ankle), (S, N-1) each, of leg k."""
        return tuple(_change_angles(m) for m in self.local_rotations(legs, k))

    def measure(self, stretch, turn, orientation) -> SampleQuality:
        """Quality of flat parameter arrays (S,) in one go (see ``evaluate`` for chunks)."""
        st = self.settings
        legs = self.solve(stretch, turn, orientation)
        ik_bad, error_sum, error_max = ik_errors(legs.shortfall, st.ik_tolerance)
        changes = [c for k in range(2) for c in self.joint_changes(legs, k)]
        jump, excess = continuity_errors(changes, self.change_limit.ravel())
        collide, clearance = collisions(
            self.segments(legs, 0), self.segments(legs, 1), self.radii, st.collision_pairs
        )
        slides = [
            foot_skate(
                soa(got.ankle)[:2],
                soa(got.target)[:2],
                legs.yaw,
                leg.contact,
                leg.anchors,
                self.fps,
                st.skate_speed,
            )
            for leg, got in zip(self.legs, legs.legs)
        ]
        pairs = sum(sl[2] for sl in slides)
        fast = sum(sl[1] for sl in slides)
        fastest = self.original_max_change.ravel()
        speed, _ = continuity_errors(changes, st.speed_factor * fastest)
        ratio = np.max(
            [np.max(c, axis=-1, initial=0.0) / max(f, 1e-9) for c, f in zip(changes, fastest)],
            axis=0,
        )
        knee = np.zeros_like(jump)
        heel = np.zeros_like(jump)
        twist = np.zeros_like(jump)
        crouch = np.zeros_like(jump)
        for leg, got in zip(self.legs, legs.legs):
            angles = self._pose_angles(
                leg,
                leg.hip,
                soa(got.knee),
                soa(got.ankle),
                soa_matrix(got.foot),
            )
            captured = leg.pose
            meant = self.intended_turns(leg, legs.turn, legs.orientation)
            off = _wrap_angle(angles[0] - captured[0] - meant)
            knee |= leg.contact & (np.abs(off) > st.knee_margin)
            heel |= leg.contact & (angles[1] - captured[1] > st.heel_factor * leg.heel_margin)
            over = np.abs(_wrap_angle(angles[2] - meant)) - np.abs(captured[2])
            twist |= over > st.yaw_factor * leg.yaw_margin
            crouch |= leg.contact & (angles[3] - captured[3] > st.crouch_factor * leg.bend_margin)
        jump = jump | speed | knee | heel | twist | crouch
        error_frames = (ik_bad | jump).sum(axis=-1)
        collision_frames = collide.sum(axis=-1)
        return SampleQuality(
            ik_frames=ik_bad.sum(axis=-1),
            ik_error_sum=error_sum,
            ik_error_max=error_max,
            continuity_frames=jump.sum(axis=-1),
            continuity_excess=excess,
            speed_frames=speed.sum(axis=-1),
            knee_frames=knee.sum(axis=-1),
            heel_frames=heel.sum(axis=-1),
            yaw_frames=twist.sum(axis=-1),
            crouch_frames=crouch.sum(axis=-1),
            speed_ratio=ratio,
            error_frames=error_frames,
            collision_frames=collision_frames,
            clearance=clearance,
            skate_max=np.maximum(slides[0][0], slides[1][0]),
            skate_ratio=fast / pairs if pairs else np.zeros(len(error_frames)),
            classes=classify(error_frames, collision_frames),
        )

    def evaluate(self, stretch=0.0, turn=0.0, orientation=0.0, progress=None) -> SampleQuality:
        """Quality of parameter arrays of any common shape, in chunks of samples over threads.

        `progress(done, total)` is called from the calling thread after each chunk; an
        exception raised there cancels the rest.
        """
        stretch, turn, orientation = np.broadcast_arrays(
            *(np.asarray(p, dtype=float) for p in (stretch, turn, orientation))
        )
        shape = stretch.shape
        flat = [np.ascontiguousarray(p).reshape(-1) for p in (stretch, turn, orientation)]
        count = flat[0].size
        if count == 0:
            return SampleQuality(
                **{
                    name: np.zeros(shape, dtype=np.int8 if name == "classes" else float)
                    for name in FIELDS
                }
            )
        chunk = self.settings.chunk
        starts = range(0, count, chunk)

        def run(a):
            return self.measure(*(p[a : a + chunk] for p in flat))

        parts = []
        threads = min(self.settings.thread_count(), len(starts))
        pool = ThreadPoolExecutor(threads) if threads > 1 else None
        try:
            results = pool.map(run, starts) if pool else map(run, starts)
            for part in results:
                parts.append(part)
                if progress is not None:
                    progress(min(count, len(parts) * chunk), count)
        finally:
            if pool:
                pool.shutdown(cancel_futures=True)
        joined = {
            name: np.concatenate([getattr(p, name) for p in parts]).reshape(shape)
            for name in FIELDS
        }
        return SampleQuality(**joined)


def _wrap_angle(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _length_or(length: float, fallback: float) -> float:
    return float(length) if np.isfinite(length) and length > 0 else fallback


def evaluate(
    controller,
    stretch=0.0,
    turn=0.0,
    orientation=0.0,
    settings: QualitySettings = QualitySettings(),
) -> SampleQuality:
    """Quality of a controller's deformations for parameter arrays of a common shape."""
    return QualityModel(controller, settings).evaluate(stretch, turn, orientation)
