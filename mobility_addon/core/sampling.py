"""The legs-only sampling route of the quality metrics (``quality``): ``QualityModel`` solves
the legs of many parameter samples at once and measures them; ``LegSamples`` holds the solved
legs.

Everything is vectorised over samples (S) and frames (N), in chunks of samples (threads over
chunks) to bound memory; there is no Python loop over samples or frames.

The legs-only route. Every metric here is invariant under the rigid ground delta
``D_i = G'_i G_i^-1`` of its frame (a turn about Z and a floor translation, shared by both
legs): distances, shortfalls, joint-local rotations. So the legs are solved in the *body frame*
(``D_i^-1`` applied), where the rigidly carried leg is the original one, constant over samples,
and only the plant moves: ``D_a P`` becomes ``E_i P`` with the planar motion ``E_i = D_i^-1 D_a``
(``a`` = the plant's contact frame), computed with complex numbers. ``QualityModel.solve``
hands that to the controller's own leg IK, ``legs.solve_joints_cf``, component-first: the
original leg as constants (3, 1, N), the plants (3, S, N); each leg comes back as a
``legs.SolvedLeg`` (S, N, 3).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from . import kernels
from ._cf import aos, aos_matrix, dot, mm, mtm, mv, soa, soa_matrix, stacked
from .balance import extrapolated_centre, leg_centre, support_distance, upper_body_centre
from .cycles import CYCLE, START, STEP, STOP
from .deform import check_parameters, deform_trajectory
from .errors import MobilityError
from .ik import SOFT_ZONE
from .legs import (
    STEEP,
    CarriedLeg,
    SolvedLeg,
    fused_rows,
    similarity_inverse,
    solve_joints_cf,
)
from .phases import LANDING, SUPPORTING
from .quality import (
    FIELDS,
    SEGMENTS,
    QualitySettings,
    SampleQuality,
    classify,
    collisions,
    continuity_errors,
    foot_skate,
    ik_errors,
    pair_clearances,
)
from .rotations import inverse3, steady_arctan2, wrap_angle
from .size import REFERENCE_LEG, scaled

STRAIGHT = 0.05  # of the thigh: a knee closer to the hip-ankle line on the floor has no direction
# rad a pose angle passes its limit by rounding alone, never an error: a deformation leaves
# frames as captured and the pivot brings planted feet back to the capture's heading range, so
# with a margin of 0 they sit on their limit, up to 4e-12 either side (ACCAD and CMU walks)
ROUNDING = 1e-9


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
    # what the leg IK derives of the carried leg alone (its lengths, plane and bone frames, the
    # same joints as above), the same for every solve, so made once
    carried: CarriedLeg
    # the capture's own range over its cycle (``_pose_angles``), rad: (lowest, highest) of the
    # knee-from-foot angle, the pelvis turn over a plant since its contact and the pelvis
    # against the foot on contact frames; the largest heel lift and knee bend on them
    knee_range: tuple = (0.0, 0.0)
    yaw_range: tuple = (0.0, 0.0)
    heading_range: tuple = (0.0, 0.0)
    heel_max: float = 0.0
    bend_max: float = 0.0


@dataclass(frozen=True)
class _Errors:
    """The error frames of samples' legs (``QualityModel._errors``), (S, N) bool each: the IK
    misses (with their sum and largest (S,)), the continuity errors (every kind below
    included; the joints' changes (S, N - 1) each and their largest excess (S,)), each kind of
    them, and the frames with either (``error_frames``)."""

    ik: np.ndarray
    ik_sum: np.ndarray
    ik_max: np.ndarray
    changes: list
    continuity: np.ndarray
    excess: np.ndarray
    speed: np.ndarray
    knee: np.ndarray
    heel: np.ndarray
    yaw: np.ndarray
    crouch: np.ndarray
    heading: np.ndarray
    balance: np.ndarray
    frames: np.ndarray


@dataclass(frozen=True)
class LegSamples:
    legs: tuple[SolvedLeg, SolvedLeg]  # left, right, in the body frame (``D_i^-1`` world)
    yaw: np.ndarray  # (S, N) the delta's yaw alpha_i: body frame -> world
    turn: np.ndarray | None = None  # (S,) the samples' turn and orientation, rad
    orientation: np.ndarray | None = None
    path: np.ndarray | None = None  # (S, N) complex: the deformed ground point p'_i, world
    # the fused leg IK's own arrays (``kernels.leg_solve``), (2, 10, S, N) and (2, 27, S, N),
    # which ``kernels._leg_lanes`` writes; None from the numpy route
    packed: tuple | None = None

    @property
    def shortfall(self) -> np.ndarray:
        return np.stack([leg.shortfall for leg in self.legs], axis=-1)  # (S, N, 2)


def _solved_leg(knee, ankle, target, shortfall, thigh, shin, foot) -> SolvedLeg:
    """A leg's joints (3, S, N) and body-frame rotations (3, 3, S, N) as ``SolvedLeg`` holds
    them (samples first)."""
    return SolvedLeg(
        knee=aos(knee),
        ankle=aos(ankle),
        target=aos(target),
        shortfall=shortfall,
        thigh=aos_matrix(thigh),
        shin=aos_matrix(shin),
        foot=aos_matrix(foot),
    )


class QualityModel:
    """Everything the metrics need of a controller, computed once."""

    @classmethod
    def of(cls, controller, settings: QualitySettings = QualitySettings()) -> QualityModel:
        """The controller's model for `settings`, built the first time it is asked for: a map,
        a Deform's counts or a planner's steps on a controller already judged do not build one
        again (a model costs about a twelfth of a 64 x 64 planar map). Kept on the controller,
        so they go with it (a weak dictionary keyed by it would keep it: a model holds it)."""
        models = vars(controller).setdefault("_quality_models", {})
        if settings not in models:
            models[settings] = cls(controller, settings)
        return models[settings]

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
        self.legs = tuple(self._leg(controller, ch) for ch in controller.chains)
        self._rows = {}  # leg -> what the fused leg IK takes (``_fused_rows``)
        self._metric_args = None  # what the compiled metrics take (``_metric_rows``)
        self._quality = None  # what the compiled pass takes (``_quality_args``), () if none
        self.radii = self._radii()
        original = self.original_changes()  # (2, 3, N-1)
        self.original_max_change = original.max(axis=-1)  # (2, 3) per leg and joint, rad
        self.change_limit = self.original_max_change + settings.continuity_margin / self.fps
        # what the capture itself does is never an error: its own overlap of each capsule pair
        # (issue 25), and its own worst balance
        # (the capture as this route reproduces it, so the undeformed sample is never flagged)
        undeformed = self.solve(np.zeros(1), np.zeros(1), np.zeros(1))
        captured = [self.segments(undeformed, k) for k in range(2)]
        own = pair_clearances(captured[0], captured[1], self.radii, settings.collision_pairs)[:, 0]
        self.collision_allowance = np.where(own < 0, settings.collision_slack - own, 0.0)
        self.upper_body = soa(
            upper_body_centre(
                controller.world, controller.clip.skeleton, controller.analysis.bone_map
            )
        )[:, None]  # (3, 1, N), Winter's fractions summed
        # balance is judged on every double support: statically at rest (both feet down and
        # the capture slower than ``rest_speed`` over the floor, or the double support a step
        # starts from or ends in), by the extrapolated centre of mass in gait
        speed = np.abs(np.gradient(self.ground_xy)) * self.fps
        both = self.legs[0].contact & self.legs[1].contact
        run = np.cumsum(np.diff(np.concatenate([[0], both.astype(np.int8)])) > 0)
        kind = controller.analysis.cycle.kind
        at_rest = [(0, kind in (START, STEP)), (-1, kind in (STOP, STEP))]  # its ends at rest
        ends = [run[i] for i, rest in at_rest if rest and both[i]]
        self.judged = both
        self.at_rest = both & ((speed < settings.rest_speed) | np.isin(run, ends))
        own_balance = self._balance(
            [(leg.knee, leg.ankle, leg.foot[:, :, None]) for leg in self.legs],
            np.zeros((1, self.frame_count)),
            self.ground_xy[None],
        )[0]
        self.balance_limit = balance_limits(
            own_balance,
            self.judged,
            self.at_rest,
            kind == CYCLE,
            settings.balance_tolerance,
            settings.gait_balance_tolerance,
        )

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
        # the constants laid out component-first in memory, not as transposed views: einsum
        # over samples runs several times faster on them (and on the products it makes of them)
        thigh, shin, foot, parent_t = (
            np.ascontiguousarray(soa_matrix(m))
            for m in (_rotations(w[:, chain.thigh]), _rotations(w[:, chain.shin]), foot_rot,
                      np.swapaxes(par, -1, -2))
        )  # fmt: skip

        def points(v: np.ndarray) -> np.ndarray:
            return soa(v)[:, None]

        contact = (codes == SUPPORTING) | (codes == LANDING)
        tip_world = ball if ball is not None else tip
        to_foot = inverse3(foot_rot)
        ball_local = np.einsum("...ij,...j->...i", to_foot, tip_world - ankle)
        leg = _Leg(
            side=chain.side,
            hip=points(hip),
            knee=points(knee),
            ankle=points(ankle),
            forward=points(forward),
            ball=None if ball is None else points(ball),
            tip=points(np.einsum("...ij,...j->...i", to_foot, tip - ankle)),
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
            carried=CarriedLeg.of(chain, w[None][:, :, list(chain.bones)]),  # (3, 1, N) joints
        )
        knee_a, lift, turn, bend, over = (
            p[0] for p in self._pose_angles(leg, leg.hip, leg.knee, leg.ankle, leg.foot)
        )
        return replace(
            leg,
            knee_range=_angle_range(knee_a[contact]),
            yaw_range=_angle_range(turn[leg.held]),
            heading_range=_angle_range(over[contact]),
            heel_max=float(np.nan_to_num(lift[contact], nan=-np.inf).max(initial=0.0)),
            bend_max=float(bend[contact].max(initial=0.0)),
        )

    def _pose_angles(self, leg: _Leg, hip, knee, ankle, foot):
        """(knee-from-foot angle, heel lift, pelvis turn over the plant since its contact, knee
        bend: the angle between thigh and shin, the pelvis heading against the foot's), each
        (S, N) rad, of a leg's joints (3, S, N)
        and foot rotations (3, 3, S, N) in the body frame. The knee's direction is its offset
        from the hip-ankle line, the foot's heading the ankle-to-ball line; both on the floor (a
        heel roll turns the foot about an axis across that line, so it never changes the
        heading). A leg almost straight (that offset
        under ``STRAIGHT`` of the thigh on the floor) has no knee direction, and a foot standing
        on its toes (that line steeper than ``STEEP``) no heading: NaN, never an error (their
        directions would be rounding noise)."""
        if (kernel := kernels.get("pose_angles")) is not None:
            limits = (STRAIGHT * leg.thigh_length, np.sin(STEEP))
            return kernels.pose_angles(
                kernel,
                hip,
                knee,
                ankle,
                foot,
                leg.ball_local,
                self.ground_theta,
                leg.anchors,
                leg.held,
                *limits,
            )
        axis = ankle - hip
        axis = axis / np.sqrt(np.maximum(dot(axis, axis), 1e-18))
        bend = knee - hip
        bend = bend - dot(bend, axis) * axis
        ball = mv(foot, leg.ball_local)
        steep = np.abs(ball[2]) > np.sin(STEEP) * np.sqrt(dot(ball, ball))
        foot_yaw = np.where(steep, np.nan, steady_arctan2(ball[1], ball[0]))
        straight = np.hypot(bend[0], bend[1]) < STRAIGHT * leg.thigh_length
        knee_angle = wrap_angle(steady_arctan2(bend[1], bend[0]) - foot_yaw)
        knee_angle = np.where(straight, np.nan, knee_angle)
        lift = np.arctan2(-ball[2], np.hypot(ball[0], ball[1]))
        over = wrap_angle(self.ground_theta - foot_yaw)
        turn = wrap_angle(over - over[..., leg.anchors])
        thigh, shin = knee - hip, ankle - knee
        cos = dot(thigh, shin) / np.sqrt(np.maximum(dot(thigh, thigh) * dot(shin, shin), 1e-18))
        bent = np.arccos(np.clip(cos, -1.0, 1.0))
        return knee_angle, lift, np.where(leg.held, turn, 0.0), bent, over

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
        """The legs of flat parameter arrays (S,) after IK (``legs.solve_joints_cf``), in the
        body frame: the carried leg is the original (3, 1, N), only the plant moves (3, S, N)."""
        traj = deform_trajectory(self.shape, stretch, turn, orientation)
        xy = traj.xy[..., 0] + 1j * traj.xy[..., 1]  # (S, N)
        turn_d = np.exp(1j * traj.theta)  # (S, N)
        yaw = traj.theta - self.ground_theta  # alpha_i, (S, N)
        unbank = self._unbank(traj) if self.settings.lean else None
        fused = kernels.get("leg_solve") if unbank is None else None
        if any(leg.ball is None for leg in self.legs):
            fused = None
        packed = path = to_body = None
        if fused is not None:  # the fused leg IK's output buffers (``kernels.leg_solve``)
            packed = (np.empty((2, 10) + yaw.shape), np.empty((2, 27) + yaw.shape))
            path = np.stack([xy, turn_d])
        solved = []
        for k, leg in enumerate(self.legs):
            a = leg.anchors
            timing = self.controller.foot_timing(leg.side, self.settings.pivot_feet)
            if fused is not None and packed is not None:  # the same IK, sample by sample
                fixed, ground = self._fused_rows(k, timing)
                knee, ankle, target, shortfall, *rotations = kernels.leg_solve(
                    fused, fixed, timing.joint_rates, ground, path, yaw, packed[0][k], packed[1][k]
                )
                solved.append(_solved_leg(knee, ankle, target, shortfall, *rotations))
                continue
            if to_body is None:  # body frame of frame i: z -> conj(e^{i theta'_i}) e^{i theta_i}
                to_body = np.conj(turn_d) * self.ground_turn  # (z - p'_i) + p_i
            plant = self.ground_xy + to_body * (turn_d[:, a] * leg.plant_u + xy[:, a] - xy)
            twist = yaw[:, a] - yaw  # the plant's yaw in the body frame
            ankle = np.stack([plant.real, plant.imag, np.broadcast_to(leg.plant_z, plant.shape)])
            spin = _rz(np.cos(twist), np.sin(twist))  # the plant's turn from the carried foot
            if unbank is not None:
                ankle, spin = mv(unbank[0], ankle) + unbank[1], mm(unbank[0], spin)
            thigh, shin, foot, knee, ankle, target, shortfall = solve_joints_cf(
                leg.hip,
                leg.knee,
                leg.ankle,
                leg.forward,
                leg.ball,
                ankle,
                spin,
                leg.weight,
                timing,
                leg.carried.normal,
                leg.carried,
            )
            body = (mm(thigh, leg.thigh), mm(shin, leg.shin), mm(foot, leg.foot))  # body frame
            solved.append(_solved_leg(knee, ankle, target, shortfall, *body))
        turn, orientation = (np.broadcast_to(p, yaw.shape[:1]) for p in (turn, orientation))
        return LegSamples(
            legs=tuple(solved),
            yaw=yaw,
            turn=turn,
            orientation=orientation,
            path=xy,
            packed=packed,
        )

    def _fused_rows(self, k: int, timing) -> tuple[tuple, np.ndarray]:
        """What ``kernels.leg_solve`` takes of leg k, made once: ``legs.fused_rows`` and
        ``SOFT_ZONE`` (its fixed arguments), and its ground (3, N)
        complex: the captured ground point and turn, the foot's floor position in its plant's
        ground frame."""
        if k not in self._rows:
            leg = self.legs[k]
            carried = (leg.thigh, leg.shin, leg.foot)
            args = (leg.hip, leg.knee, leg.ankle, leg.forward, leg.ball, leg.weight, timing)
            rows = fused_rows(*args, carried, leg.anchors, leg.plant_z)
            ground = np.stack([self.ground_xy, self.ground_turn, leg.plant_u])
            self._rows[k] = (rows + (SOFT_ZONE,), ground)
        return self._rows[k]

    def _unbank(self, traj) -> tuple[np.ndarray, np.ndarray]:
        """The lean's banks undone in the body frame, ``(L D)^-1 D``: rotations (3, 3, S, N)
        and translations (3, S, N) that take a plant from the unbanked body frame to the
        banked one (``Controller.banked``)."""
        c = self.controller
        delta = traj.matrices() @ c.ground_inverse
        banked = c.banked(delta, traj, self.settings.lean, 1.0, False)
        undo = similarity_inverse(banked) @ delta
        return soa_matrix(undo[..., :3, :3]), soa(undo[..., :3, 3])

    def balance(self, legs: LegSamples) -> np.ndarray:
        """(S, N) m: how far the centre of mass (``balance``, Winter's segment masses) is
        outside the support polygon of both planted feet (heel under the ankle, ball, toe tip)
        on the floor of the body frame, negative inside: at rest the centre of mass itself, in
        a gait's double support the extrapolated one (Hof 2005); -inf off double support."""
        return self._balance(
            [(soa(got.knee), soa(got.ankle), soa_matrix(got.foot)) for got in legs.legs],
            legs.yaw,
            legs.path,
        )

    def _balance(self, joints, yaw, path) -> np.ndarray:
        """``balance`` of each leg's (knee, ankle (3, S, N), foot rotation (3, 3, S, N)), the
        body frame's yaw (S, N) and the deformed ground point (S, N) complex, world; measured
        on the judged frames only (and a gait's neighbours, for the extrapolated centre's
        velocity)."""
        count = np.broadcast_shapes(
            yaw.shape[:-1],
            *(s for k, a, f in joints for s in (k.shape[1:-1], a.shape[1:-1], f.shape[2:-1])),
        )
        away = np.full(count + (self.frame_count,), -np.inf)
        if self._balance_span is None:
            return away
        frames, rest, span, inner, centre, legs = self._balance_span

        def at(v):
            return v[..., span] if v.shape[-1] == self.frame_count else v

        corners = []
        for leg, (hip, tip), (knee, ankle, foot) in zip(self.legs, legs, joints):
            knee, ankle, foot = at(knee), at(ankle), at(foot)
            ball = ankle + mv(foot, leg.ball_local)
            centre = centre + leg_centre(hip, knee, ankle, ball)
            corners += [ankle, ball, ankle + mv(foot, tip)]
        shape = count + (span.size,)
        floor = stacked([c[:2] for c in corners], 1, (2,) + shape)
        centre = np.broadcast_to(centre[0] + 1j * centre[1], shape)  # body frame, complex
        point = centre[..., inner]
        if not rest.all():  # walking
            yaw, path = yaw[..., span], path[..., span]
            velocity = body_velocity(centre, self.ground_xy, yaw, path, self.fps, span, frames)
            # Hof's pendulum is the 0.9 m leg every threshold is given for: gravity scales with
            # the rig as lengths do (size.py), so a rig at any scale is judged the same
            gait = extrapolated_centre(point, velocity, REFERENCE_LEG)
            point = np.where(rest, point, gait)
        away[..., frames] = support_distance(
            np.stack([np.real(point), np.imag(point)]), floor[..., inner]
        )
        return away

    @cached_property
    def _balance_span(self):
        """What ``_balance`` takes of the model alone, made once (None without judged frames):
        the judged frames, which of them are at rest, the frames measured (the judged and a
        gait's neighbours), the judged among them, and over those the upper body and each
        leg's (hip, toe tip in the foot's frame), (3, 1, F) each."""
        frames = np.flatnonzero(self.judged)
        if not frames.size:
            return None
        n = self.frame_count
        moving = frames[~self.at_rest[frames]]
        span = np.union1d(frames, np.clip(np.concatenate([moving - 1, moving + 1]), 0, n - 1))
        inner = np.searchsorted(span, frames)  # the judged frames within span
        legs = tuple((leg.hip[..., span], leg.tip[..., span]) for leg in self.legs)
        return frames, self.at_rest[frames], span, inner, self.upper_body[..., span], legs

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
        got = legs.legs[k]
        solved = (soa_matrix(m) for m in (got.thigh, got.shin, got.foot))
        return joint_changes(self.legs[k].parent_t, *solved)

    def measure(self, stretch, turn, orientation) -> SampleQuality:
        """Quality of flat parameter arrays (S,) in one go (see ``evaluate`` for chunks)."""
        if (kernel := self._compiled()) is not None:
            return self._compiled_measure(kernel, stretch, turn, orientation, False)
        return self.measure_legs(self.solve(stretch, turn, orientation))

    def measure_pose(self, pose, stretch, turn, orientation) -> SampleQuality:
        """``measure`` of the parameters (S,) of a controller's pose of them
        (``Controller.pose`` with the feet fixed, this model's lean and pivot, no Lock Plants,
        no Keep Speed with a lean): the legs measured as the pose's IK solved them, not
        solved again; the compiled kernels solve them in their own pass anyway."""
        if self._compiled() is not None:
            return self.measure(stretch, turn, orientation)
        return self.measure_legs(self.pose_legs(pose))

    def pose_legs(self, pose) -> LegSamples:
        """The legs of a controller's pose (``measure_pose``), samples flattened to (S,), as
        ``solve`` has them: body frame, rotations without their scale."""
        n = self.frame_count

        def flat(leg: SolvedLeg) -> SolvedLeg:
            def rotation(m):
                return _rotations(m).reshape(-1, n, 3, 3)

            return SolvedLeg(
                knee=leg.knee.reshape(-1, n, 3),
                ankle=leg.ankle.reshape(-1, n, 3),
                target=leg.target.reshape(-1, n, 3),
                shortfall=leg.shortfall.reshape(-1, n),
                thigh=rotation(leg.thigh),
                shin=rotation(leg.shin),
                foot=rotation(leg.foot),
            )

        left, right = pose.legs
        theta, xy = pose.trajectory.theta.reshape(-1, n), pose.trajectory.xy.reshape(-1, n, 2)
        return LegSamples(
            legs=(flat(left), flat(right)),
            yaw=theta - self.ground_theta,
            path=xy[..., 0] + 1j * xy[..., 1],
        )

    def measure_legs(self, legs: LegSamples) -> SampleQuality:
        """``measure`` of legs already solved (``solve``, ``pose_legs``)."""
        st = self.settings
        got = self._errors(legs)
        collide, clearance = self._collisions(legs)
        slides = [
            foot_skate(
                soa(solved.ankle)[:2],
                soa(solved.target)[:2],
                legs.yaw,
                leg.contact,
                leg.anchors,
                self.fps,
                st.skate_speed,
            )
            for leg, solved in zip(self.legs, legs.legs)
        ]
        pairs = sum(sl[2] for sl in slides)
        fast = sum(sl[1] for sl in slides)
        fastest = self.original_max_change.ravel()
        ratio = np.max(
            [np.max(c, axis=-1, initial=0.0) / max(f, 1e-9) for c, f in zip(got.changes, fastest)],
            axis=0,
        )
        error_frames = got.frames.sum(axis=-1)
        collision_frames = collide.sum(axis=-1)
        return SampleQuality(
            ik_frames=got.ik.sum(axis=-1),
            ik_error_sum=got.ik_sum,
            ik_error_max=got.ik_max,
            continuity_frames=got.continuity.sum(axis=-1),
            continuity_excess=got.excess,
            speed_frames=got.speed.sum(axis=-1),
            knee_frames=got.knee.sum(axis=-1),
            heel_frames=got.heel.sum(axis=-1),
            yaw_frames=got.yaw.sum(axis=-1),
            crouch_frames=got.crouch.sum(axis=-1),
            heading_frames=got.heading.sum(axis=-1),
            balance_frames=got.balance.sum(axis=-1),
            speed_ratio=ratio,
            error_frames=error_frames,
            collision_frames=collision_frames,
            clearance=clearance,
            skate_max=np.maximum(slides[0][0], slides[1][0]),
            skate_ratio=np.asarray(fast / pairs) if pairs else np.zeros(len(error_frames)),
            classes=classify(error_frames, collision_frames),
        )

    def classes_of_legs(self, legs: LegSamples) -> np.ndarray:
        """``measure_legs(legs).classes`` measuring only what the classes read: the collisions,
        then the error frames unless every sample collides (collisions decide the class)."""
        collision_frames = self._collisions(legs)[0].sum(axis=-1)
        if (collision_frames > 0).all():
            return classify(np.zeros_like(collision_frames), collision_frames)
        return classify(self._errors(legs).frames.sum(axis=-1), collision_frames)

    def _collisions(self, legs: LegSamples) -> tuple[np.ndarray, np.ndarray]:
        """``collisions`` of the legs' capsules: (collide (S, N), clearance (S,))."""
        return collisions(
            self.segments(legs, 0),
            self.segments(legs, 1),
            self.radii,
            self.settings.collision_pairs,
            self.collision_allowance,
        )

    def _errors(self, legs: LegSamples) -> _Errors:
        """The frames of each IK and continuity error of the legs (``_Errors``)."""
        st = self.settings
        ik_bad, error_sum, error_max = ik_errors(legs.shortfall, st.ik_tolerance)
        changes = [c for k in range(2) for c in self.joint_changes(legs, k)]
        jump, excess = continuity_errors(changes, self.change_limit.ravel())
        speed, _ = continuity_errors(changes, st.speed_factor * self.original_max_change.ravel())
        knee = np.zeros_like(jump)
        heel = np.zeros_like(jump)
        twist = np.zeros_like(jump)
        crouch = np.zeros_like(jump)
        heading = np.zeros_like(jump)
        for leg, got in zip(self.legs, legs.legs):
            knee_a, lift, turned, bend, over = self._pose_angles(
                leg,
                leg.hip,
                soa(got.knee),
                soa(got.ankle),
                soa_matrix(got.foot),
            )
            knee |= leg.contact & _beyond(knee_a, leg.knee_range, st.knee_margin)
            heel |= leg.contact & (lift > _ceiling(leg.heel_max, st.heel_margin))
            twist |= leg.held & _beyond(turned, leg.yaw_range, st.yaw_margin)
            crouch |= leg.contact & (bend > _ceiling(leg.bend_max, st.crouch_margin))
            heading |= leg.contact & _beyond(over, leg.heading_range, st.heading_margin)
        balance = self.balance(legs) > self.balance_limit
        jump = jump | speed | knee | heel | twist | crouch | heading | balance
        return _Errors(
            np.asarray(ik_bad),  # (S, N): an array, as the type checker cannot tell
            error_sum,
            error_max,
            changes,
            jump,
            excess,
            speed,
            knee,
            heel,
            twist,
            crouch,
            heading,
            balance,
            ik_bad | jump,
        )

    def measure_classes(self, stretch, turn, orientation) -> np.ndarray:
        """The classes (int8) of flat parameter arrays (S,): ``measure(...).classes``, without
        measuring what the classes do not read (``classes_of_legs``; with the compiled kernels,
        without the errors of samples whose legs collide)."""
        if (kernel := self._compiled()) is not None:
            return self._compiled_measure(kernel, stretch, turn, orientation, True).classes
        return self.classes_of_legs(self.solve(stretch, turn, orientation))

    def _compiled(self):
        """``kernels.quality`` where its one compiled pass applies to this model, else None."""
        kernel = kernels.get("quality")
        return kernel if kernel is not None and self._quality_args() is not None else None

    def _compiled_measure(self, kernel, stretch, turn, orientation, classes_only) -> SampleQuality:
        """``measure`` by ``kernels.quality``: both legs solved, their balance and metrics,
        sample by sample (with `classes_only`, only the collisions of colliding samples)."""
        samples = np.stack(np.broadcast_arrays(stretch, turn, orientation)).astype(float)
        check_parameters(samples[0], samples[1], samples[2], self.shape.path_length)
        args = self._quality_args()
        assert args is not None  # (``_compiled`` chose this route)
        path, legs, fixed, balance = args
        metric = self._metric_rows()
        got = kernels.quality(kernel, samples, path, legs, fixed, metric, balance, classes_only)
        return self._results(got)

    def _results(self, got: dict) -> SampleQuality:
        """SampleQuality of the compiled metrics' results by name (``kernels.METRICS``)."""
        held = sum(int(leg.held.sum()) for leg in self.legs if leg.contact.any())
        fast = got.pop("skate_fast")
        out = {n: v.astype(np.int64) if n.endswith("_frames") else v for n, v in got.items()}
        out["skate_ratio"] = fast / held if held else np.zeros(len(fast))
        out["classes"] = classify(out["error_frames"], out["collision_frames"])
        return SampleQuality(**out)

    def _quality_args(self):
        """What ``kernels.quality`` takes of the model, made once: both legs' fused rows
        (``_fused_rows``) stacked, the common IK numbers, the balance's; None where the fused
        route does not apply (a lean, a leg without a toe, legs with their own joint rates)."""
        if self._quality is None:
            timings = [
                self.controller.foot_timing(leg.side, self.settings.pivot_feet) for leg in self.legs
            ]
            rates = [np.asarray(t.joint_rates, dtype=float) for t in timings]
            fusable = not self.settings.lean and all(leg.ball is not None for leg in self.legs)
            if not (fusable and np.array_equal(rates[0], rates[1])):
                self._quality = ()
                return None
            fixed = [self._fused_rows(k, t) for k, t in enumerate(timings)]
            zone = fixed[0][0][5]
            legs = tuple(np.ascontiguousarray(np.stack([f[0][j] for f in fixed])) for j in range(5))
            ground = np.ascontiguousarray(np.stack([f[1] for f in fixed]))
            frames = np.flatnonzero(self.judged)
            balance = (
                np.ascontiguousarray(self.upper_body[:, 0], dtype=float),
                frames,
                np.ascontiguousarray(self.at_rest, dtype=bool),
                not self.at_rest[frames].all(),
                float(REFERENCE_LEG),
                np.asarray(self.balance_limit, dtype=float),
            )
            shape = self.shape
            path = (shape.start_xy, shape.displacements, shape.weights[:, None] * shape.units)
            path = tuple(np.ascontiguousarray(a, dtype=float) for a in path)
            path += (shape.fractions, shape.even_fractions)
            fixed = (float(zone), rates[0], ground)
            self._quality = (path, legs, fixed, balance)
        return self._quality or None

    def _metric_rows(self):
        """What ``kernels.quality``'s metrics take of the model, made once: per leg its
        constants per frame, its plants, contact and held frames and those whose pose angles
        are judged, its limits; the common numbers; the capsule pairs by segment and their
        limits."""
        if self._metric_args is not None:
            return self._metric_args
        st = self.settings
        n = self.frame_count
        rows = np.zeros((2, kernels.M_ROWS, n))
        ints = np.zeros((2, 4, n), dtype=np.int64)
        params = np.zeros((2, kernels.M_PARAMS))
        fastest = self.original_max_change  # (2, 3)
        for k, leg in enumerate(self.legs):
            rows[k, kernels.M_HIP : kernels.M_HIP + 3] = leg.hip[:, 0]
            rows[k, kernels.M_TIP : kernels.M_TIP + 3] = np.broadcast_to(leg.tip, (3, 1, n))[:, 0]
            rows[k, kernels.M_PARENT : kernels.M_PARENT + 9] = leg.parent_t.reshape(9, n)
            rows[k, kernels.M_COS_THETA] = np.cos(self.ground_theta)
            rows[k, kernels.M_SIN_THETA] = np.sin(self.ground_theta)
            posed = leg.contact | np.isin(np.arange(n), leg.anchors[leg.held])
            ints[k] = leg.anchors, leg.contact, leg.held, posed
            par = params[k]
            par[kernels.M_CHANGE : kernels.M_CHANGE + 3] = self.change_limit[k]
            par[kernels.M_SPEED : kernels.M_SPEED + 3] = st.speed_factor * fastest[k]
            par[kernels.M_FASTEST : kernels.M_FASTEST + 3] = np.maximum(fastest[k], 1e-9)
            for at, (lo, hi), margin in (
                (kernels.M_KNEE, leg.knee_range, st.knee_margin),
                (kernels.M_YAW, leg.yaw_range, st.yaw_margin),
                (kernels.M_HEADING, leg.heading_range, st.heading_margin),
            ):
                par[at], par[at + 1] = _allowed(lo, hi, margin)
            for at, unit in (
                (kernels.M_KNEE, kernels.M_KNEE_U),
                (kernels.M_YAW, kernels.M_YAW_U),
                (kernels.M_HEADING, kernels.M_HEADING_U),
            ):  # |wrap(a - centre)| > half as cos(a - centre) < cos(half), half in [0, pi]
                centre, half = par[at], min(par[at + 1], np.pi)
                par[unit : unit + 3] = np.cos(centre), np.sin(centre), np.cos(half)
            par[kernels.M_HEEL] = _ceiling(leg.heel_max, st.heel_margin)
            par[kernels.M_CROUCH] = _ceiling(leg.bend_max, st.crouch_margin)
            # a lift (in [-pi/2, pi/2]) above the heel's limit has a larger sine; a bend (in
            # [0, pi]) beyond the crouch's limit a smaller cosine
            heel = par[kernels.M_HEEL]
            par[kernels.M_LIFT_SIN] = (
                np.inf if heel >= np.pi / 2 else -np.inf if heel < -np.pi / 2 else np.sin(heel)
            )
            crouch = par[kernels.M_CROUCH]
            par[kernels.M_BEND_COS] = np.inf if crouch < 0 else np.cos(min(crouch, np.pi))
            par[kernels.M_STRAIGHT] = STRAIGHT * leg.thigh_length
            par[kernels.M_BALL : kernels.M_BALL + 3] = leg.ball_local.reshape(3)
        common = np.array([st.ik_tolerance, np.sin(STEEP), self.fps, st.skate_speed])
        pairs = np.array(
            [[SEGMENTS.index(a), SEGMENTS.index(b)] for a, b in st.collision_pairs],
            dtype=np.int64,
        ).reshape(-1, 2)
        limits = np.array(
            [
                [self.radii[0, a] + self.radii[1, b], room]
                for (a, b), room in zip(pairs, self.collision_allowance)
            ]
        ).reshape(-1, 2)
        self._metric_args = (rows, ints, params, common, pairs, limits)
        return self._metric_args

    def evaluate(
        self,
        stretch: float | np.ndarray = 0.0,
        turn: float | np.ndarray = 0.0,
        orientation: float | np.ndarray = 0.0,
        progress=None,
    ) -> SampleQuality:
        """Quality of parameter arrays of any common shape, in chunks of samples over threads.

        `progress(done, total)` is called from the calling thread after each chunk; an
        exception raised there cancels the rest.
        """
        shape, parts = self._chunked(self.measure, (stretch, turn, orientation), progress)
        if not parts:
            return SampleQuality(
                **{
                    name: np.zeros(shape, dtype=np.int8 if name == "classes" else float)
                    for name in FIELDS
                }
            )
        joined = {
            name: np.concatenate([getattr(p, name) for p in parts]).reshape(shape)
            for name in FIELDS
        }
        return SampleQuality(**joined)

    def classes(
        self,
        stretch: float | np.ndarray = 0.0,
        turn: float | np.ndarray = 0.0,
        orientation: float | np.ndarray = 0.0,
        progress=None,
    ) -> np.ndarray:
        """``evaluate(...).classes`` (int8) by ``measure_classes``, for the maps that keep only
        the classes (orientation maps)."""
        shape, parts = self._chunked(self.measure_classes, (stretch, turn, orientation), progress)
        if not parts:
            return np.zeros(shape, dtype=np.int8)
        return np.concatenate(parts).reshape(shape)

    def _chunked(self, measure, params, progress) -> tuple[tuple, list]:
        """(the parameters' common shape, `measure` of each chunk of their flat samples, in
        order), chunks over threads; `progress` as ``evaluate`` takes it."""
        stretch, turn, orientation = np.broadcast_arrays(
            *(np.asarray(p, dtype=float) for p in params)
        )
        shape = stretch.shape
        flat = [np.ascontiguousarray(p).reshape(-1) for p in (stretch, turn, orientation)]
        count = flat[0].size
        if count == 0:
            return shape, []
        chunk = self.settings.chunk
        starts = range(0, count, chunk)

        def run(a):
            return measure(*(p[a : a + chunk] for p in flat))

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
        return shape, parts


def joint_changes(parent_t, thigh, shin, foot) -> tuple[np.ndarray, ...]:
    """Rotation change from frame to frame (S, N-1) of the hip (the thigh in its parent, whose
    rotation is `parent_t` transposed), knee (the shin in the thigh) and ankle (the foot in the
    shin), of world rotations (3, 3, S, N)."""
    if (kernel := kernels.get("joint_changes")) is not None:
        return kernels.joint_changes(kernel, parent_t, thigh, shin, foot)
    local = (mm(parent_t, thigh), mtm(thigh, shin), mtm(shin, foot))
    return tuple(_change_angles(m) for m in local)


def body_velocity(centre, ground_xy, yaw, path, fps: float, span=None, frames=None):
    """(S, F) complex m/s: the world velocity of body-frame floor points `centre` (S, K)
    complex at the cycle's `frames` (F,), turned into the body frame; the last axes hold the
    frames `span` (K,) of the cycle (default every frame, as `frames`): each of `frames` with
    its neighbours. The body frame of frame i goes to the world by ``z -> e^(i yaw_i) (z - p_i)
    + p'_i`` (``p`` the capture's ground point `ground_xy` (N,), ``p'`` the deformed `path`,
    `yaw` over `span`); differences as ``np.gradient``'s (one-sided at the cycle's ends)."""
    n = len(ground_xy)
    span = np.arange(n) if span is None else np.asarray(span)
    frames = span if frames is None else np.asarray(frames)
    turn = np.exp(1j * yaw)
    world = turn * (centre - ground_xy[span]) + path
    before, after = np.maximum(frames - 1, 0), np.minimum(frames + 1, n - 1)
    ends = [np.minimum(np.searchsorted(span, f), span.size - 1) for f in (before, after)]
    change = (world[..., ends[1]] - world[..., ends[0]]) / (after - before)
    return np.conj(turn[..., np.searchsorted(span, frames)]) * change * fps


def balance_limits(own, judged, at_rest, cyclic: bool, rest_tolerance, gait_tolerance):
    """(N,) m: per frame how far outside its support the body may be, the capture's own worst
    `own` (N,) over that phase (each run of rest frames, each run of gait double support;
    a cycle's last phase and its first are one, its end repeating its start) plus the
    tolerance of its kind; inf off the `judged` frames."""
    label = np.where(at_rest, 2, np.where(judged, 1, 0))
    phase = np.cumsum(np.concatenate([[0], label[1:] != label[:-1]]))
    if cyclic and label[0] and label[0] == label[-1]:
        phase = np.where(phase == phase[-1], phase[0], phase)
    worst = np.full(int(phase.max(initial=0)) + 1, -np.inf)
    np.maximum.at(worst, phase[judged], own[judged])
    tolerance = np.where(at_rest, rest_tolerance, gait_tolerance)
    return np.where(judged, worst[phase] + tolerance, np.inf)


def _angle_range(values) -> tuple[float, float]:
    """(lowest, highest) of angles (rad) about their circular mean, NaN left out; (0, 0) for
    none."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if not values.size:
        return (0.0, 0.0)
    centre = float(np.angle(np.exp(1j * values).mean()))
    off = wrap_angle(values - centre)
    return (centre + float(off.min()), centre + float(off.max()))


def _allowed(lo: float, hi: float, margin: float) -> tuple[float, float]:
    """(centre, half width) of the capture's range (lo, hi) widened by `margin` (and
    ``ROUNDING``)."""
    return 0.5 * (lo + hi), 0.5 * (hi - lo) + margin + ROUNDING


def _ceiling(highest: float, margin: float) -> float:
    """The limit of an angle the capture reaches up to `highest`: `margin` (and ``ROUNDING``)
    above it."""
    return highest + margin + ROUNDING


def _beyond(angles, captured: tuple[float, float], margin: float) -> np.ndarray:
    """Angles (rad, NaN never) outside the capture's range `captured` widened by `margin`."""
    centre, half = _allowed(*captured, margin)
    return np.abs(wrap_angle(np.nan_to_num(angles - centre))) > half


def _length_or(length: float, fallback: float) -> float:
    return float(length) if np.isfinite(length) and length > 0 else fallback


def evaluate(
    controller,
    stretch: float | np.ndarray = 0.0,
    turn: float | np.ndarray = 0.0,
    orientation: float | np.ndarray = 0.0,
    settings: QualitySettings = QualitySettings(),
) -> SampleQuality:
    """Quality of a controller's deformations for parameter arrays of a common shape."""
    return QualityModel.of(controller, settings).evaluate(stretch, turn, orientation)
