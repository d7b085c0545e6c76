"""Quality of deformations (paper, "Coverage-Quality Maps"): IK reach error, continuity, leg
self-collision and foot skate per parameter sample, and the map class of each sample.

Everything is vectorised over samples (S) and frames (N), in chunks of samples to bound memory.

The legs-only route. Every metric here is invariant under the rigid ground delta
``D_i = G'_i G_i^-1`` of its frame (a turn about Z and a floor translation, shared by both
legs): distances, shortfalls, joint-local rotations. So the legs are solved in the *body frame*
(``D_i^-1`` applied), where the rigidly carried leg is the original one, constant over samples,
and only the ankle target moves: the plant ``D_a P`` becomes ``E_i P`` with the planar motion
``E_i = D_i^-1 D_a`` (``a`` = the plant's contact frame), computed with complex numbers. The IK
is the one of ``legs.solve_leg``/``ik.solve_two_bone`` (same formulas, checked against it in the
tests), without building 4x4 world matrices of every bone of every sample.

Metrics (defaults in ``QualitySettings``):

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
  of support time the foot slides relative to its plant faster than ``skate_speed`` (m/s).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import numpy as np

from .clip import ClipError
from .deform import deform_trajectory
from .ik import leg_plane_normal, solve_two_bone
from .phases import LANDING, SUPPORTING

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
NOT_COVERED_COLOUR = np.array((0.0, 0.0, 0.0, 0.0))


@dataclass(frozen=True)
class QualitySettings:
    """Thresholds of the quality metrics. Lengths in metres, angles in radians.

    Defaults, checked on every sample clip (the undeformed cycle is fully valid on all):

    - ``ik_tolerance`` 1 mm: far above the IK's numerical error (1e-9 m), below what shows;
      the same tolerance the deform operator reports shortfalls with.
    - ``continuity_margin`` 180 deg/s (6 deg per frame at 30 fps): the original joints change
      by up to 5-17 deg per frame at 30 fps (hip 5-7, knee 11-17, ankle 6-12); IK flips or
      stretched knees jump by tens of degrees in one frame.
    - Capsule radii (fractions of the thigh length, 0.44 m on the ACCAD rig): thigh 0.12
      (5 cm), shin 0.08 (3.5 cm), foot 0.08. The original clips come as close as 0.29 thigh
      to thigh (CMU walk), 0.21 shin to shin and shin to foot (CMU walk), 0.23 foot to foot
      (ACCAD turn): the sums of radii (0.24, 0.16, 0.16) leave about 2 cm of clearance there.
    - ``skate_speed`` 0.1 m/s: a planted foot drifting 3 mm per frame at 30 fps.
    """

    ik_tolerance: float = 1e-3
    continuity_margin: float = np.radians(180.0)  # rad/s above the original's largest change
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
    chunk: int = 512  # samples evaluated at once (about 60 MB per 512 samples of 40 frames)
    workers: int = 0  # threads over chunks; 0 = min(2, CPU count)

    def __post_init__(self):
        values = [self.ik_tolerance, self.continuity_margin, self.skate_speed]
        values += [self.thigh_radius, self.shin_radius, self.foot_radius, *(self.radii or ())]
        if min(values) < 0 or not np.all(np.isfinite(values)):
            raise ClipError("quality thresholds and radii must be finite and not negative")
        if self.radii is not None and len(self.radii) != 3:
            raise ClipError("radii are (thigh, shin, foot) in metres")
        bad = [s for pair in self.collision_pairs for s in pair if s not in SEGMENTS]
        if bad:
            raise ClipError("unknown leg segments in collision pairs: " + ", ".join(bad))
        if self.chunk < 1 or self.workers < 0:
            raise ClipError("chunk must be at least 1 and workers not negative")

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
    continuity_frames: np.ndarray  # int: frames where a leg joint jumps
    continuity_excess: np.ndarray  # rad: largest change beyond the original's (0 if none)
    error_frames: np.ndarray  # int: frames with an IK or a continuity error (either)
    collision_frames: np.ndarray  # int: frames where the legs' capsules intersect
    collision_depth: np.ndarray  # m: deepest capsule overlap (0 if none)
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


# --- geometry -------------------------------------------------------------------------------


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance between segments p1-q1 and p2-q2, points (3, ...) component-first (SoA), any
    broadcastable trailing shape. Closest points by clamped line parameters (Ericson, RTCD 5.1.9),
    degenerate segments (points) included."""
    eps = 1e-12
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    a_ok, e_ok = a > eps, e > eps
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > eps * a_safe * e_safe, (b * f - c * e) / np.where(denom > 0, denom, 1), 0)
    s = np.clip(s, 0.0, 1.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1, (b - c) / a_safe, s))
    s = np.where(a_ok, np.clip(s, 0.0, 1.0), 0.0)
    t = np.where(e_ok, np.clip(t, 0.0, 1.0), 0.0)
    s = np.where(~e_ok & a_ok, np.clip(-c / a_safe, 0.0, 1.0), s)
    gap = r + d1 * s - d2 * t
    return np.sqrt(_dot(gap, gap))


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _normalize(v):
    n = np.sqrt(_dot(v, v))
    return v / np.where(n > 1e-12, n, 1.0)


def _perpendicular(v, axis):
    return v - _dot(v, axis) * axis


def _frame(x, z):
    """Rotation (..., 3, 3) with columns (x, z cross x, z) of unit orthogonal x, z (3, ...):
    the frames of ``ik.aligning_rotation``, whose normals are already perpendicular here."""
    return np.moveaxis(np.stack([x, _cross(z, x), z], axis=1), (0, 1), (-2, -1))


def _original_frame(direction, normal):
    x = _normalize(direction)
    return _frame(x, _normalize(_perpendicular(normal, x)))


def _turned(angle: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``Rz(angle) @ rot``: angles (S, N), rotations (N, 3, 3) -> (S, N, 3, 3)."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    out = np.empty(angle.shape + (3, 3))
    out[..., 0, :] = c * rot[:, 0] - s * rot[:, 1]
    out[..., 1, :] = s * rot[:, 0] + c * rot[:, 1]
    out[..., 2, :] = rot[:, 2]
    return out


def _soa(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (3, 1, N): component-first, broadcasting over a sample axis."""
    return np.ascontiguousarray(np.moveaxis(v, -1, 0)[:, None, :])


def _rotations(m: np.ndarray) -> np.ndarray:
    """Rotation part (N, 3, 3) of world matrices, columns normalised (object scale removed)."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def _change_angles(local: np.ndarray) -> np.ndarray:
    """Rotation angle between consecutive frames (..., N-1) of rotations (..., N, 3, 3):
    ``|A - B|_F = 2 sqrt(2) sin(angle / 2)``, accurate for small angles too."""
    diff = np.sqrt(((local[..., 1:, :, :] - local[..., :-1, :, :]) ** 2).sum(axis=(-2, -1)))
    return 2.0 * np.arcsin(np.clip(diff / (2.0 * np.sqrt(2.0)), 0.0, 1.0))


# --- the legs-only route --------------------------------------------------------------------


@dataclass(frozen=True)
class _Leg:
    """One leg's constants in the body frame: the original cycle's joints (SoA (3, 1, N))."""

    side: str
    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    forward: np.ndarray
    normal: np.ndarray  # original leg plane normal
    tip: np.ndarray  # toe tip (or foot tail) minus ankle
    joints: tuple  # (hip, knee, ankle, forward) (N, 3) each, for ik.solve_two_bone
    anchors: np.ndarray  # (N,) plant contact frame per frame
    weight: np.ndarray  # (N,) IK weight
    contact: np.ndarray  # (N,) bool, Landing or Supporting
    plant_u: np.ndarray  # (N,) complex: the foot's floor position in the anchor's ground frame
    plant_z: np.ndarray  # (N,) the foot's height
    hip_in: np.ndarray  # (N, 3, 3) parent^T: thigh-local = parent^T q_thigh thigh0
    thigh_out: np.ndarray  # (N, 3, 3) F0_thigh^T thigh0
    knee_in: np.ndarray  # (N, 3, 3) thigh0^T F0_thigh
    shin_out: np.ndarray  # (N, 3, 3) F0_shin^T shin0
    ankle_in: np.ndarray  # (N, 3, 3) shin0^T F0_shin
    foot0: np.ndarray  # (N, 3, 3) original foot rotation
    original: tuple  # the original joint-local rotations (hip, knee, ankle), (N, 3, 3) each
    knee_trace: np.ndarray  # (N-1, 3, 3): trace(Kp_{i-1}^T Kq_i), Kp = knee_in Ep shin_out
    thigh_length: float


@dataclass(frozen=True)
class SolvedLeg:
    """One leg after IK in the body frame (``D_i^-1`` world): points component-first (3, S, N),
    the rest (S, N)."""

    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    tip: np.ndarray  # toe tip (or foot tail)
    target: np.ndarray  # the ankle target
    shortfall: np.ndarray
    thigh_frame: np.ndarray  # (S, N, 3, 3) columns: thigh direction, in-plane normal, plane normal
    shin_frame: np.ndarray  # (S, N, 3, 3) the same for the shin
    knee_cos: np.ndarray  # the knee angle between the thigh and shin frames
    knee_sin: np.ndarray
    foot_turn: np.ndarray  # rad about Z: the foot's turn toward its plant (weight * twist)


@dataclass(frozen=True)
class LegSamples:
    legs: tuple[SolvedLeg, SolvedLeg]  # left, right
    yaw: np.ndarray  # (S, N) the delta's yaw alpha_i: body frame -> world

    @property
    def shortfall(self) -> np.ndarray:
        return np.stack([leg.shortfall for leg in self.legs], axis=-1)  # (S, N, 2)


class QualityModel:
    """Everything the metrics need of a controller, computed once."""

    def __init__(self, controller, settings: QualitySettings = QualitySettings()):
        self.controller = controller
        self.settings = settings
        self.shape = controller.shape
        traj = controller.trajectory
        self.ground_xy = traj.xy[:, 0] + 1j * traj.xy[:, 1]  # (N,)
        self.ground_turn = np.exp(1j * traj.theta)  # (N,)
        self.ground_theta = traj.theta
        self.fps = float(controller.clip.fps)
        self.frame_count = controller.frame_count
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
            raise ClipError("the legs must ride with the trajectory's carrier to be measured")
        hip, knee, ankle = (w[:, b, :3, 3] for b in (chain.thigh, chain.shin, chain.foot))
        if chain.toe >= 0:
            forward = w[:, chain.toe, :3, 3] - ankle
            tip = _bone_tail(w[:, chain.toe], sk.lengths[chain.toe], fallback=0.0)
        else:
            forward = w[:, chain.foot, :3, 1]
            tip = _bone_tail(w[:, chain.foot], sk.lengths[chain.foot], fallback=0.15)
        normal = _soa(leg_plane_normal(hip, knee, ankle, forward))
        anchors = controller.anchors[chain.side]
        codes = controller.phases.codes[chain.side]
        g_xy = self.ground_xy[anchors]
        foot_xy = ankle[:, 0] + 1j * ankle[:, 1]
        plant_u = np.conj(self.ground_turn[anchors]) * (foot_xy - g_xy)

        par = _rotations(w[:, parent]) if parent >= 0 else _rotations(controller.clip.object_matrix)
        thigh0, shin0, foot0 = (_rotations(w[:, b]) for b in (chain.thigh, chain.shin, chain.foot))
        f_thigh = _original_frame(_soa(knee - hip), normal)[0]  # (N, 3, 3)
        f_shin = _original_frame(_soa(ankle - knee), normal)[0]
        t = np.swapaxes
        upper = np.linalg.norm(knee - hip, axis=-1)
        return _Leg(
            side=chain.side,
            hip=_soa(hip),
            knee=_soa(knee),
            ankle=_soa(ankle),
            forward=_soa(forward),
            normal=normal,
            tip=_soa(tip - ankle),
            joints=(hip, knee, ankle, forward),
            anchors=anchors,
            weight=controller.phases.weights[chain.side],
            contact=(codes == SUPPORTING) | (codes == LANDING),
            plant_u=plant_u,
            plant_z=ankle[:, 2],
            hip_in=t(par, -1, -2),
            thigh_out=t(f_thigh, -1, -2) @ thigh0,
            knee_in=t(thigh0, -1, -2) @ f_thigh,
            shin_out=t(f_shin, -1, -2) @ shin0,
            ankle_in=t(shin0, -1, -2) @ f_shin,
            foot0=foot0,
            original=(t(par, -1, -2) @ thigh0, t(thigh0, -1, -2) @ shin0, t(shin0, -1, -2) @ foot0),
            knee_trace=_knee_trace(t(thigh0, -1, -2) @ f_thigh, t(f_shin, -1, -2) @ shin0),
            thigh_length=float(upper.mean()),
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
        """The legs of flat parameter arrays (S,) after IK, in the body frame."""
        traj = deform_trajectory(self.shape, stretch, turn, orientation)
        xy = traj.xy[..., 0] + 1j * traj.xy[..., 1]  # (S, N)
        turn_d = np.exp(1j * traj.theta)  # (S, N)
        yaw = traj.theta - self.ground_theta  # alpha_i, (S, N)
        # body frame of frame i: z -> conj(e^{i theta'_i}) e^{i theta_i} (z - p'_i) + p_i
        to_body = np.conj(turn_d) * self.ground_turn
        solved = []
        for leg in self.legs:
            a = leg.anchors
            plant = self.ground_xy + to_body * (turn_d[:, a] * leg.plant_u + xy[:, a] - xy)
            w = leg.weight
            target = np.stack(
                [
                    leg.ankle[0] + w * (plant.real - leg.ankle[0]),
                    leg.ankle[1] + w * (plant.imag - leg.ankle[1]),
                    np.broadcast_to(leg.ankle[2] + w * (leg.plant_z - leg.ankle[2]), plant.shape),
                ]
            )
            twist = yaw[:, a] - yaw
            foot_turn = w * ((twist + np.pi) % (2 * np.pi) - np.pi)
            solution = solve_two_bone(
                leg.joints[0],
                leg.joints[1],
                leg.joints[2],
                np.moveaxis(target, 0, -1),
                leg.joints[3],
            )
            knee, ankle, normal = (
                np.ascontiguousarray(np.moveaxis(v, -1, 0))
                for v in (solution.knee, solution.ankle, solution.normal)
            )
            short = solution.shortfall
            c, s = np.cos(foot_turn), np.sin(foot_turn)
            tip = np.stack(
                [
                    ankle[0] + c * leg.tip[0] - s * leg.tip[1],
                    ankle[1] + s * leg.tip[0] + c * leg.tip[1],
                    ankle[2] + leg.tip[2],
                ]
            )
            x_thigh, x_shin = _normalize(knee - leg.hip), _normalize(ankle - knee)
            solved.append(
                SolvedLeg(
                    hip=np.broadcast_to(leg.hip, knee.shape),
                    knee=knee,
                    ankle=ankle,
                    tip=tip,
                    target=target,
                    shortfall=short,
                    thigh_frame=_frame(x_thigh, normal),
                    shin_frame=_frame(x_shin, normal),
                    knee_cos=_dot(x_thigh, x_shin),
                    knee_sin=_dot(normal, _cross(x_thigh, x_shin)),
                    foot_turn=foot_turn,
                )
            )
        return LegSamples(legs=tuple(solved), yaw=yaw)

    def joint_rotations(self, legs: LegSamples, k: int) -> tuple[np.ndarray, ...]:
        """Joint-local rotations (hip, knee, ankle), (S, N, 3, 3) each, of leg k."""
        leg, got = self.legs[k], legs.legs[k]
        knee = np.zeros(got.knee_cos.shape + (3, 3))
        knee[..., 0, 0] = knee[..., 1, 1] = got.knee_cos
        knee[..., 0, 1], knee[..., 1, 0] = -got.knee_sin, got.knee_sin
        knee[..., 2, 2] = 1.0
        return (
            leg.hip_in @ got.thigh_frame @ leg.thigh_out,
            leg.knee_in @ knee @ leg.shin_out,
            leg.ankle_in @ np.swapaxes(got.shin_frame, -1, -2) @ _turned(got.foot_turn, leg.foot0),
        )

    def joint_changes(self, legs: LegSamples, k: int) -> tuple[np.ndarray, ...]:
        """Rotation change from frame to frame (hip, knee, ankle), (S, N-1) each, of leg k."""
        leg, got = self.legs[k], legs.legs[k]
        hip = _change_angles(leg.hip_in @ got.thigh_frame @ leg.thigh_out)
        ankle = _change_angles(
            (leg.ankle_in @ np.swapaxes(got.shin_frame, -1, -2)) @ _turned(got.foot_turn, leg.foot0)
        )
        # knee = knee_in Rz(kappa) shin_out = K0 + cos K1 + sin K2: trace(L_{i-1}^T L_i) is a
        # quadratic form of (1, cos, sin) at both frames with constant coefficients.
        c = (None, got.knee_cos, got.knee_sin)
        trace = 0.0
        for p in range(3):
            for q in range(3):
                term = leg.knee_trace[:, p, q]
                if p:
                    term = term * c[p][:, :-1]
                if q:
                    term = term * c[q][:, 1:]
                trace = trace + term
        knee = 2.0 * np.arcsin(np.sqrt(np.clip(6.0 - 2.0 * trace, 0.0, 8.0) / 8.0))
        return hip, knee, ankle

    def measure(self, stretch, turn, orientation) -> SampleQuality:
        """Quality of flat parameter arrays (S,) in one go (see ``evaluate`` for chunks)."""
        st = self.settings
        legs = self.solve(stretch, turn, orientation)

        short = legs.shortfall  # (S, N, 2)
        ik_bad = (short > st.ik_tolerance).any(axis=-1)  # (S, N)

        jump = np.zeros(ik_bad.shape, dtype=bool)
        excess = np.full(ik_bad.shape[:1], -np.inf)
        for k in range(2):
            for j, change in enumerate(self.joint_changes(legs, k)):
                over = change - self.change_limit[k, j]  # (S, N-1)
                jump[:, 1:] |= over > 0
                excess = np.maximum(excess, over.max(axis=-1, initial=-np.inf))

        collide = np.zeros(ik_bad.shape, dtype=bool)
        depth = np.zeros(ik_bad.shape[:1])
        ends = [
            {"thigh": (g.hip, g.knee), "shin": (g.knee, g.ankle), "foot": (g.ankle, g.tip)}
            for g in legs.legs
        ]
        for left, right in st.collision_pairs:
            i, j = SEGMENTS.index(left), SEGMENTS.index(right)
            gap = segment_distance(*ends[0][left], *ends[1][right])
            overlap = self.radii[0, i] + self.radii[1, j] - gap
            collide |= overlap > 0
            depth = np.maximum(depth, overlap.max(axis=-1))

        skate_max = np.zeros(ik_bad.shape[:1])
        fast = np.zeros(ik_bad.shape[:1])
        pairs = 0
        c, s = np.cos(legs.yaw), np.sin(legs.yaw)
        for k, leg in enumerate(self.legs):
            if not leg.contact.any():
                continue
            got = legs.legs[k]
            dx = got.ankle[0] - got.target[0]
            dy = got.ankle[1] - got.target[1]
            skate_max = np.maximum(skate_max, np.hypot(dx, dy)[:, leg.contact].max(axis=-1))
            wx, wy = c * dx - s * dy, s * dx + c * dy  # the slide in world axes
            held = leg.contact[1:] & leg.contact[:-1] & (leg.anchors[1:] == leg.anchors[:-1])
            speed = np.hypot(np.diff(wx, axis=-1), np.diff(wy, axis=-1)) * self.fps
            fast += (speed[:, held] > st.skate_speed).sum(axis=-1)
            pairs += int(held.sum())
        skate_ratio = fast / pairs if pairs else np.zeros_like(fast)

        error_frames = (ik_bad | jump).sum(axis=-1)
        collision_frames = collide.sum(axis=-1)
        return SampleQuality(
            ik_frames=ik_bad.sum(axis=-1),
            ik_error_sum=short.sum(axis=(-2, -1)),
            ik_error_max=short.max(axis=(-2, -1)),
            continuity_frames=jump.sum(axis=-1),
            continuity_excess=np.maximum(excess, 0.0),
            error_frames=error_frames,
            collision_frames=collision_frames,
            collision_depth=np.maximum(depth, 0.0),
            skate_max=skate_max,
            skate_ratio=skate_ratio,
            classes=classify(error_frames, collision_frames),
        )

    def evaluate(self, stretch=0.0, turn=0.0, orientation=0.0) -> SampleQuality:
        """Quality of parameter arrays of any common shape, in chunks of samples (threads)."""
        stretch, turn, orientation = np.broadcast_arrays(
            *(np.asarray(p, dtype=float) for p in (stretch, turn, orientation))
        )
        shape = stretch.shape
        flat = [np.ascontiguousarray(p).reshape(-1) for p in (stretch, turn, orientation)]
        count = flat[0].size
        chunk = self.settings.chunk
        starts = range(0, count, chunk)

        def run(a):
            return self.measure(*(p[a : a + chunk] for p in flat))

        threads = min(self.settings.thread_count(), len(starts))
        if threads > 1:
            with ThreadPoolExecutor(threads) as pool:
                parts = list(pool.map(run, starts))
        else:
            parts = [run(a) for a in starts]
        if not parts:
            parts = [self.measure(*(p[:0] for p in flat))]
        joined = {
            name: np.concatenate([getattr(p, name) for p in parts]).reshape(shape)
            for name in FIELDS
        }
        return SampleQuality(**joined)


def _knee_trace(knee_in: np.ndarray, shin_out: np.ndarray) -> np.ndarray:
    """Coefficients of ``trace(L_{i-1}^T L_i)`` for ``L = knee_in Rz(k) shin_out``, with
    ``Rz(k) = E0 + cos(k) E1 + sin(k) E2``: (N-1, 3, 3) indexed by (term at i-1, term at i)."""
    basis = np.zeros((3, 3, 3))
    basis[0, 2, 2] = 1.0
    basis[1, 0, 0] = basis[1, 1, 1] = 1.0
    basis[2, 1, 0], basis[2, 0, 1] = 1.0, -1.0
    k = knee_in[:, None] @ basis @ shin_out[:, None]  # (N, 3, 3, 3)
    return np.einsum("npij,nqij->npq", k[:-1], k[1:])


def _bone_tail(m: np.ndarray, length: float, fallback: float) -> np.ndarray:
    """World tail (N, 3) of a bone of world matrices m (N, 4, 4) and rest `length`."""
    if not np.isfinite(length) or length <= 0:
        length = fallback
    return m[:, :3, 3] + length * m[:, :3, 1]


def evaluate(
    controller,
    stretch=0.0,
    turn=0.0,
    orientation=0.0,
    settings: QualitySettings = QualitySettings(),
) -> SampleQuality:
    """Quality of a controller's deformations for parameter arrays of a common shape."""
    return QualityModel(controller, settings).evaluate(stretch, turn, orientation)
