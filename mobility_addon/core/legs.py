"""Feet constraint enforcement: plant targets carried by the deformed ground frames, blended by
each foot's IK weight, solved with the analytic leg IK. Vectorised over samples and frames.

A plant keeps the foot's pose relative to the ground frame at its contact, carried by the
deformed ground frame there: ``P' = G'_c (G_c^-1 P) = D_c P``, with ``D = G' G^-1``. The whole
leg otherwise rides on the deformed body (``D_i P``); the joints turn from the one to the other
with the phase weight, so weight 0 reproduces the rigidly carried leg exactly.

``solve_joints_cf`` is the one leg IK: the batch controller (``enforce_leg``), the streamer
(``solve_leg``, both legs at once) and the quality model (in the body frame) all call it; each
gets a ``SolvedLeg``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import cached_property, partial

import numpy as np

from . import kernels
from ._cf import (
    aos,
    aos_matrix,
    cross,
    dot,
    identity,
    inverse,
    length,
    mm,
    mtm,
    mv,
    normalize,
    partial_rotation_cf,
    rodrigues,
    soa,
    soa_matrix,
    stacked,
)
from .ik import (
    SOFT_ZONE,
    aligning_frames,
    aligning_rotation_cf,
    leg_plane_normal_cf,
    solve_two_bone_cf,
    two_bone_terms,
)
from .phases import LANDING, SUPPORTING, smoothstep
from .rotations import affine_inverse, steady_arctan2, wrap_angle

LEG_BONES = ("thigh", "shin", "foot", "toe")
MAX_ROLL = np.radians(50)  # the most a planted foot turns heel up over its ball
STEEP = np.radians(60.0)  # a foot's ankle-to-ball line steeper than this has no heading
_STEEP_SLOPE = np.tan(STEEP)
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LegChain:
    side: str
    thigh: int
    shin: int
    foot: int
    toe: int  # -1 without a toe bone

    @property
    def bones(self) -> tuple[int, ...]:
        return tuple(b for b in (self.thigh, self.shin, self.foot, self.toe) if b >= 0)


def leg_chains(skeleton, bone_map) -> tuple[LegChain, LegChain]:
    def idx(role):
        name = bone_map.get(role)
        return skeleton.index(name) if name else -1

    def chain(s):
        return LegChain(s, idx("thigh_" + s), idx("shin_" + s), idx("foot_" + s), idx("toe_" + s))

    return chain("l"), chain("r")


def leg_riders(skeleton, chains) -> tuple[np.ndarray, np.ndarray]:
    """(bones, anchors): every bone below a leg's bones that is not one of them (a twist bone,
    a helper a foot hangs from) and the leg bone it rides on, its nearest ancestor among them.
    The leg IK carries them rigidly, as Blender's hierarchy does."""
    leg = {b for ch in chains for b in ch.bones}
    bones, anchors = [], []
    for b in range(len(skeleton.names)):
        p = int(skeleton.parents[b])
        while p >= 0 and p not in leg:
            p = int(skeleton.parents[p])
        if b not in leg and p >= 0:
            bones.append(b)
            anchors.append(p)
    return np.array(bones, dtype=int), np.array(anchors, dtype=int)


def carry_riders(world: np.ndarray, before: np.ndarray, riders) -> None:
    """Move the `riders` (``leg_riders``) of `world` (..., B, 4, 4) with their leg bones, from
    where they were relative to them in `before` (..., B, 4, 4); in place."""
    bones, anchors = riders
    if len(bones):
        offsets = affine_inverse(before[..., anchors, :, :]) @ before[..., bones, :, :]
        world[..., bones, :, :] = world[..., anchors, :, :] @ offsets


def plant_anchors(contacts: list[tuple[int, int]], n: int) -> np.ndarray:
    """For every frame, the contact frame whose plant the foot answers to: the current plant;
    in the air, the nearer of the previous release and the next contact."""
    frames = np.arange(n)
    if not contacts:
        return np.zeros(n, dtype=int)
    starts = np.array([c for c, _ in contacts])
    ends = np.array([r for _, r in contacts])
    nxt = np.searchsorted(starts, frames, side="right")  # first contact starting after frame
    prev = nxt - 1  # the last contact starting at or before the frame
    inside = (prev >= 0) & (frames <= ends[np.maximum(prev, 0)])
    since_release = np.where(prev >= 0, frames - ends[np.maximum(prev, 0)], np.inf)
    until_contact = np.where(
        nxt < len(starts), starts[np.minimum(nxt, len(starts) - 1)] - frames, np.inf
    )
    use_prev = inside | (since_release <= until_contact)
    return np.where(use_prev, starts[np.maximum(prev, 0)], starts[np.minimum(nxt, len(starts) - 1)])


def _inverse_rotation(m: np.ndarray) -> np.ndarray:
    """Inverse of uniformly scaled rotations (..., 3, 3): the transpose over the scale squared."""
    scale2 = (m[..., :, 0] ** 2).sum(axis=-1)[..., None, None]  # (the methods: no wrappers)
    return m.swapaxes(-1, -2) / scale2


def similarity_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of bone world matrices (..., 4, 4): rotation, uniform scale and translation."""
    out = np.zeros_like(m)
    out[..., :3, :3] = _inverse_rotation(m[..., :3, :3])
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", out[..., :3, :3], m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _roll_over_ball_cf(ankle, ball, hip, limit, most=MAX_ROLL, rate=None):
    """The planted ankle (3, ...) turned about the ball of the foot (at ``ankle + ball``) around
    the horizontal axis across the foot, heel up, just enough that the ankle comes within
    `limit` of the hip (at most `most` radians). A stretched step thus lifts the heel earlier,
    as people do, instead of tearing the ball off its plant. With `rate` (the radians per frame
    it may rise and fall, summed from frame 0 along the last axis: ``_summed_rates``) the roll
    starts early and unwinds late enough never to change faster than that. Returns (the turn
    (3, 3, ...), the new ankle), component-first: a generator of three stages
    (``solve_joints_stages``)."""
    if (kernel := kernels.get("roll_angle")) is not None:
        limit_of = None if rate is None else partial(_signed_envelope, sums=rate)
        apply = kernels.get("roll_apply")
        return kernels.roll(kernel, apply, ankle, ball, hip, limit, most, limit_of)
    r = -ball  # the ankle from the ball
    axis = normalize(cross(r, _UP))  # horizontal, perpendicular to r
    across = cross(axis, r)
    b = ankle + ball - hip
    # |ankle(a) - hip|^2 = |b|^2 + |r|^2 + amplitude cos(a - phase); want it at limit^2
    cos_part, sin_part = 2 * dot(b, r), 2 * dot(b, across)
    amplitude = np.maximum(np.hypot(cos_part, sin_part), 1e-12)
    phase = np.arctan2(sin_part, cos_part)
    yield  # (a stage boundary: a stream's stages kept short)
    limit2 = limit**2
    wanted = (limit2 - dot(b, b) - dot(r, r)) / amplitude
    spread = np.arccos(np.minimum(np.maximum(wanted, -1.0), 1.0))
    first, second = wrap_angle(phase + spread), wrap_angle(phase - spread)
    angle = np.where(np.abs(second) < np.abs(first), second, first)  # the smaller turn
    away = ankle - hip
    angle = np.where(dot(away, away) > limit2, np.minimum(np.maximum(angle, -most), most), 0.0)
    yield
    if rate is not None:
        angle = _signed_envelope(angle, rate)
    # never past the heel straight over the ball: the plant carries the capture's own toe-off
    upright = np.maximum(np.pi / 2 - steady_arctan2(r[2], np.hypot(r[0], r[1])), 0.0)
    angle = np.minimum(np.maximum(angle, -upright), upright)
    c, s = np.cos(angle), np.sin(angle)
    return rodrigues(axis, c, s), ankle + ball + c * r + s * across


def _signed_envelope(angle, sums):
    """``_envelope`` of the positive and the negative part of `angle` apart, `sums` = (rise,
    fall) summed (``_summed_rates``)."""
    rise, fall = _envelope(_signed_parts(angle), *sums)
    return rise - fall


def _signed_parts(angle) -> np.ndarray:
    """(2, ...) the positive part of `angle` (...) and its negative part's size, side by side
    (their envelopes made in one call: the same sums row by row)."""
    angle = np.asarray(angle)
    parts = np.empty((2,) + angle.shape)
    np.maximum(angle, 0.0, out=parts[0])
    np.maximum(-angle, 0.0, out=parts[1])
    return parts


def _envelope(angle, up, down):
    """The smallest envelope of `angle` (..., N) >= 0 that rises and falls by at most the rates
    of each step from frame i to i + 1 along the last axis, given summed from frame 0 (N,) each
    (``_summed_rates``; a foot's are the same in every solve: ``FootTiming``): the max over
    frames j of ``angle_j`` less the rates summed between."""
    if (kernel := kernels.get("rate_limited")) is not None:
        return kernels.rate_limited(kernel, angle, up, down)
    # max over j <= i of angle_j - (down_i - down_j), and over j >= i of angle_j - (up_j - up_i):
    # two running maxima along the frames (``kernels._envelope``'s passes), no loop
    angle = np.asarray(angle, dtype=float)
    before = np.maximum.accumulate(angle + down, axis=-1) - down
    after = np.maximum.accumulate((angle - up)[..., ::-1], axis=-1)[..., ::-1] + up  # (views)
    return np.maximum(before, after)


def _summed_rates(rise, fall, n: int):
    """(rise, fall) per step from frame i to i + 1, each summed from frame 0 (N,)."""
    # an unlimited rate (inf) as one no angle can use up in a frame: the sums stay finite
    steps = [
        np.broadcast_to(np.minimum(np.asarray(r, dtype=float), 1e3), (n - 1,)) for r in (rise, fall)
    ]
    up, down = (np.concatenate([[0.0], np.cumsum(r)]) for r in steps)
    return up, down


def _capture_changes(world: np.ndarray, chain: LegChain, parents) -> np.ndarray:
    """(N - 1, 3) the captured leg's hip, knee and ankle turns from frame to frame, rad."""
    bones = (int(parents[chain.thigh]), chain.thigh, chain.shin, chain.foot)
    rot = world[:, bones, :3, :3]
    rot = rot / np.linalg.norm(rot[..., :, :1], axis=-2, keepdims=True)  # scale off
    local = np.swapaxes(rot[:, :-1], -1, -2) @ rot[:, 1:]  # (N, 3, 3, 3) in the parent
    change = np.swapaxes(local[:-1], -1, -2) @ local[1:]
    cos = (np.trace(change, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(cos, -1, 1))


def joint_rates(world: np.ndarray, chains, parents) -> np.ndarray:
    """(3,) radians per frame the IK's corrections of hip, knee and ankle may change as they
    ease out: half the capture's largest turn of that joint from frame to frame (over both
    legs), so a correction on top of the capture's own motion keeps every joint within 1.5
    times the capture's fastest."""
    fastest = [_capture_changes(world, ch, parents).max(axis=0, initial=0.0) for ch in chains]
    return 0.5 * np.max(fastest, axis=0)


def roll_rises(world: np.ndarray, chain: LegChain, parents) -> np.ndarray:
    """(N - 1,) radians per step the heel roll of the leg may rise: half of what the capture's
    own ankle turn leaves under its fastest (the shin takes as much again, turned the other way
    by the IK as the heel rises), at least a tenth of that fastest. At toe-off the captured foot
    already turns near its fastest, so the roll rises before it (the walk stretched by 0.25 m:
    1.6 times the capture's fastest ankle with half the fastest everywhere). It falls at half
    the fastest (``joint_rates``): held back as the heel comes down, it made the knee bend
    twice as fast as the capture's."""
    ankle = _capture_changes(world, chain, parents)[:, 2]
    fastest = float(ankle.max(initial=0.0))
    return np.maximum(0.5 * (fastest - ankle), 0.1 * fastest)


@dataclass(frozen=True)
class SolvedLeg:
    """A leg after the IK: vectors (..., 3) and rotations (..., 3, 3) over the solve's leading
    axes (samples, frames, legs)."""

    knee: np.ndarray
    ankle: np.ndarray
    target: np.ndarray  # where the plant wants the ankle (reached at weight 1)
    shortfall: np.ndarray  # (...) metres, counted with the weight
    thigh: np.ndarray  # world rotations of the solved bones (with their scale, if any)
    shin: np.ndarray
    foot: np.ndarray
    world: np.ndarray | None = None  # (..., k, 4, 4) the chain's bones, when solved on them
    body: SolvedLeg | None = None  # ``enforce_leg``'s: the leg as solved in each body frame


def lock_offsets(ball: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Lock Plants: (N, 3) per frame the translation, in the capture's world, that pins the
    ball of a planted foot (`ball`: (N, 3) its captured positions) during support.

    On each contact (Landing and Supporting frames in a row) the ball is held where the capture
    has it on the first Supporting frame, which removes the capture's own few millimetres of
    roll and slide; over the Landing frames the pin eases in (smoothstep), from the captured
    ball to the held one. Off contact the offset is 0: the departing leg's correction, this
    offset included, eases out with the IK weight (``release_holds``), so nothing snaps."""
    n = len(codes)
    out = np.zeros((n, 3))
    contact = (codes == LANDING) | (codes == SUPPORTING)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], contact.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):  # contact runs a..b-1
        run = np.arange(a, b)
        support = run[codes[run] == SUPPORTING]
        ref = support[0] if support.size else b - 1
        landing = run[run < ref]
        weight = np.ones(len(run))
        if landing.size:
            weight[: landing.size] = smoothstep((landing - a + 1) / (landing.size + 1))
        out[run] = weight[:, None] * (ball[ref] - ball[run])
    return out


def locked_feet(foot: np.ndarray, lock: np.ndarray | None) -> np.ndarray:
    """Foot world matrices (N, 4, 4) moved by the Lock Plants offsets (N, 3), or as they are."""
    if lock is None:
        return foot
    out = foot.copy()
    out[..., :3, 3] += lock
    return out


def release_holds(codes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N,) per frame the frame whose IK correction it eases out: from a release (the last
    contact frame) until the IK starts easing in for the next contact (the last frame of the
    swing's least weight), the release; elsewhere the frame itself. A departing foot thus leaves
    its release pose for the carried one instead of reaching back for the plant it left, and a
    large correction can take the middle of the swing to unwind (``_release_weights``)."""
    n = len(codes)
    hold = np.arange(n)
    contact = (codes == LANDING) | (codes == SUPPORTING)
    for r in np.flatnonzero(contact[:-1] & ~contact[1:]):
        after = np.flatnonzero(contact[r + 1 :])
        swing = weights[r + 1 : r + 1 + (after[0] if after.size else n)]
        until = r + len(swing) - int(np.argmin(swing[::-1]))  # ease-in from here on
        hold[r + 1 : until] = r
    return hold


def _release_weights(thigh, shin, foot, weight, release, held, room, rates, since):
    """Per sample and frame (..., L) the weight of each held frame's release correction (thigh,
    shin and foot world turns (3, 3, ..., L), held frames already holding it): eased out
    (smoothstep) over the phase's ease-out or, for a correction too large for it, over the
    frames it needs to change no joint faster than `rates` (3,) per frame, at most until the
    IK eases in for the next contact (`room`: ``_release_room``); the phase's weight where
    that is higher. `release`: each held frame's release frame, `since` the frames from it
    (``FootTiming.released``). A generator of two stages (``solve_joints_stages``)."""
    shape = thigh.shape[2:]
    out = weight.copy() if weight.shape == shape else np.array(np.broadcast_to(weight, shape))
    thighs, shins = thigh[..., release], shin[..., release]
    # each joint's turn over its rate, the largest of the three
    need = np.maximum(_angle_cf(thighs) / rates[0], _angle_cf(mtm(thighs, shins)) / rates[1])
    yield
    need = np.maximum(need, _angle_cf(mtm(shins, foot[..., release])) / rates[2])
    span = np.minimum(np.maximum(1.5 * need, 1.0), room)  # slope 1.5
    ease = 1.0 - smoothstep(since / span)
    out[..., held] = np.maximum(weight[held], ease)
    return out


def _release_room(hold, held) -> np.ndarray:
    """(held frames,) per held frame the frames from its release to the first not held."""
    release = hold[held]
    room = np.zeros(len(hold))
    np.maximum.at(room, release, held - release + 1.0)
    return room[release]


def _angle_cf(rot):
    """Rotation angles (...) of rotations (3, 3, ...)."""
    cos = 0.5 * (rot[0, 0] + rot[1, 1] + rot[2, 2] - 1.0)  # (the trace: fewer calls than einsum)
    return np.arccos(np.minimum(np.maximum(cos, -1.0), 1.0))  # (np.clip's wrappers cost more)


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass(frozen=True)
class FootTiming:
    """What the leg IK needs along one foot's frames so its corrections move no faster than
    the capture allows (issue 12: no foot snapping at release), and how far a planted foot may
    point away from the pelvis before it pivots on its ball (issue 24, ``_pivot_on_ball_cf``)."""

    hold: np.ndarray  # (N,) the frame whose correction each frame eases out (release_holds)
    roll_rises: np.ndarray  # (N - 1,) the most the heel roll rises per step (roll_rises)
    roll_falls: np.ndarray  # (N - 1,) and falls: half the capture's fastest ankle turn
    joint_rates: np.ndarray  # (3,) the most the hip, knee, ankle corrections change easing out
    # what the pivot needs, per frame (empty unless `pivot`)
    facing: np.ndarray = field(default_factory=_empty)  # (N,) the pelvis heading (ground yaw)
    heading_lo: np.ndarray = field(default_factory=_empty)  # (N,) the capture's planted-foot
    heading_hi: np.ndarray = field(default_factory=_empty)  # heading range against the pelvis
    plant_start: np.ndarray = field(default_factory=_empty)  # (N,) its contact's first frame
    held: np.ndarray = field(default_factory=_empty)  # (N,) bool: on the last frame's plant
    pivot_rates: np.ndarray = field(default_factory=_empty)  # (N - 1,) the most per step, rad
    continued: np.ndarray = field(default_factory=_empty)  # (N,) bool: on a plant begun before
    pivot: bool = False  # feet pivot on the ball (``_pivot_on_ball_cf``)

    @classmethod
    def of(
        cls,
        world,
        chain: LegChain,
        parents,
        codes,
        weights,
        rates,
        facing=None,
        anchors=None,
        cyclic=False,
    ) -> FootTiming:
        """From the capture's world matrices (N, B, 4, 4), the foot's phase codes and IK
        weights (N,), and ``joint_rates`` of the controller; with the ground yaw `facing` and
        the plant ``anchors`` (N,) the foot also pivots on its ball (``foot_headings``).
        `cyclic`: a gait cycle, whose first plant began in the cycle before (chained, it goes
        on from there: its pivot is not started again from 0 at the join)."""
        rises = roll_rises(world, chain, parents)
        falls = np.full(len(rises), float(rates[2]))
        base = cls(release_holds(codes, weights), rises, falls, np.asarray(rates))
        if facing is None or anchors is None:
            return base
        contact = (codes == LANDING) | (codes == SUPPORTING)
        same = contact[1:] & contact[:-1] & (anchors[1:] == anchors[:-1])
        held = np.concatenate([[bool(cyclic) and bool(contact[0])], same])
        heading = foot_headings(world, chain, facing)
        on = heading[contact & np.isfinite(heading)]
        lo = hi = 0.0
        if on.size:  # about the circular mean: a range across +-180 deg stays narrow
            centre = float(np.angle(np.exp(1j * on).mean()))
            lo, hi = (centre + float(f(wrap_angle(on - centre))) for f in (np.min, np.max))
        change = np.abs(wrap_angle(np.diff(heading)))[held[1:]]
        rate = float(np.nan_to_num(change).max(initial=0.0))  # the capture's own, rad per frame
        n = len(codes)
        return replace(
            base,
            facing=np.asarray(facing, dtype=float),
            heading_lo=np.full(n, lo),
            heading_hi=np.full(n, hi),
            plant_start=np.where(contact, anchors, np.arange(n)),
            held=held,
            pivot_rates=np.where(held[1:], rate, _APART),
            continued=contact & (anchors == 0) & bool(cyclic),
            pivot=bool(on.size) and rate > 0,
        )

    def without_pivot(self) -> FootTiming:
        """This timing with the pivot off, kept (so its own caches outlive a solve)."""
        return self._unpivoted if self.pivot else self

    @cached_property
    def _unpivoted(self) -> FootTiming:
        return replace(self, pivot=False)

    # what every solve along these frames derives from the timing alone, derived once
    @cached_property
    def roll_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """The roll's rates summed from frame 0 (``_summed_rates``)."""
        return _summed_rates(self.roll_rises, self.roll_falls, len(self.hold))

    @cached_property
    def pivot_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """The pivot's rates summed from frame 0, rising and falling alike."""
        return _summed_rates(self.pivot_rates, self.pivot_rates, len(self.hold))

    @cached_property
    def pivot_frames(self) -> tuple[np.ndarray, ...]:
        """(N,) each: the centre of the capture's planted-foot heading range, the range about
        it (low, high) and the ramp: the most the swivel may have reached since the contact's
        first frame (a plant from the cycle before goes on)."""
        centre = 0.5 * (self.heading_lo + self.heading_hi)
        low, high = self.heading_lo - centre, self.heading_hi - centre
        rates = self.pivot_rates
        summed = np.concatenate([[0.0], np.cumsum(np.where(rates < _APART, rates, 0.0))])
        ramp = summed - summed[self.plant_start]
        return centre, low, high, np.where(self.continued, np.inf, ramp)

    @cached_property
    def releases(self) -> tuple[np.ndarray, np.ndarray]:
        """(the frames that hold a release's correction, their ``_release_room``)."""
        held = np.flatnonzero(self.hold != np.arange(len(self.hold)))
        return held, _release_room(self.hold, held)

    @cached_property
    def released(self) -> tuple[np.ndarray, np.ndarray]:
        """(each held frame's release frame, the frames since it): what every solve's ease of
        the releases' corrections reads (``_release_weights``)."""
        held = self.releases[0]
        release = self.hold[held]
        return release, held - release

    @staticmethod
    def side_by_side(timings) -> FootTiming:
        """One timing for the feet's frames laid one after the other along the frame axis (a
        single IK call for both legs: per-call overhead dominates one cycle); no roll envelope
        or pivot reaches across from one foot's frames to the next."""
        holds, rises, falls, offset = [], [], [], 0
        for t in timings:
            holds.append(t.hold + offset)
            rises += [t.roll_rises, [_APART]]
            falls += [t.roll_falls, [_APART]]
            offset += len(t.hold)
        out = FootTiming(
            np.concatenate(holds),
            np.concatenate(rises[:-1]),
            np.concatenate(falls[:-1]),
            timings[0].joint_rates,
        )
        if not all(t.pivot for t in timings):
            return out
        starts, offset = [], 0
        for t in timings:
            starts.append(t.plant_start + offset)
            offset += len(t.hold)
        rates = [r for t in timings for r in (t.pivot_rates, [_APART])][:-1]
        return replace(
            out,
            facing=np.concatenate([t.facing for t in timings]),
            heading_lo=np.concatenate([t.heading_lo for t in timings]),
            heading_hi=np.concatenate([t.heading_hi for t in timings]),
            plant_start=np.concatenate(starts),
            held=np.concatenate([t.held for t in timings]),
            pivot_rates=np.concatenate(rates),
            continued=np.concatenate([t.continued for t in timings]),
            pivot=True,
        )


def foot_headings(world: np.ndarray, chain: LegChain, facing) -> np.ndarray:
    """(N,) the foot's heading against the pelvis, rad: the ankle-to-ball line (the foot's
    forward axis without a toe) on the floor, less the ground yaw `facing`; NaN where that line
    is steeper than ``STEEP`` (a foot on its toes has no heading)."""
    ankle = world[:, chain.foot, :3, 3]
    forward = world[:, chain.toe, :3, 3] - ankle if chain.toe >= 0 else world[:, chain.foot, :3, 1]
    flat = np.hypot(forward[:, 0], forward[:, 1])
    heading = wrap_angle(steady_arctan2(forward[:, 1], forward[:, 0]) - facing)
    return np.where(np.abs(forward[:, 2]) > _STEEP_SLOPE * flat, np.nan, heading)


def _pivot_on_ball_cf(plant, turn, ankle, ball, forward, timing: FootTiming):
    """The planted ankle (3, ..., N) and the plant's turn (3, 3, ..., N) swivelled about the
    vertical through the ball of the foot (the ankle without a toe) where the body has turned
    over the plant beyond the capture: the planted foot's heading against the pelvis is
    brought back within the capture's range over its contact frames (``FootTiming``), the
    swivel spread over the plant so it changes by no more than the capture's own fastest change
    of that heading on a plant per frame (rising early where the body turns faster than that),
    and 0 at each contact's first frame (the foot lands as the plant has it; a gait cycle's
    first plant, begun in the cycle before, goes on as it is). The ball stays
    where the plant has it: Lock Plants' pin holds. A generator of two stages
    (``solve_joints_stages``)."""
    centre, low, high, ramp = timing.pivot_frames
    if (kernel := kernels.get("pivot_need")) is not None:
        need = kernels.pivot_need(
            kernel, turn, forward, timing.facing, centre, low, high, timing.held, _STEEP_SLOPE
        )
    else:
        fwd = mv(turn, forward)
        flat = np.hypot(fwd[0], fwd[1])
        heading = steady_arctan2(fwd[1], fwd[0]) - timing.facing
        off = wrap_angle(heading - centre)
        need = np.minimum(np.maximum(off, low), high) - off
        need = np.where(timing.held & (np.abs(fwd[2]) <= _STEEP_SLOPE * flat), need, 0.0)
    if not need.any():
        return plant, turn
    left, right = np.minimum(_envelope(_signed_parts(need), *timing.pivot_sums), ramp)
    yield
    angle = np.where(timing.held, left - right, 0.0)
    if (kernel := kernels.get("pivot_apply")) is not None:
        offset = ball - ankle if ball is not None else np.zeros((3,) + (1,) * (angle.ndim))
        return kernels.pivot_apply(kernel, plant, turn, offset, angle)
    c, s = np.cos(angle), np.sin(angle)
    spin = np.zeros((3, 3) + angle.shape)
    spin[0, 0] = spin[1, 1] = c
    spin[0, 1], spin[1, 0] = -s, s
    spin[2, 2] = 1.0
    pivot = plant + mv(turn, ball - ankle) if ball is not None else plant
    return pivot + mv(spin, plant - pivot), mm(spin, turn)


_APART = 1e9  # rad per step: a roll rate no envelope crosses


def _lengths(hip, knee, ankle):
    """(thigh, shin, hip-to-ankle lengths, the hip's reach the heel roll keeps the ankle
    within) of the carried leg."""
    upper, lower, straight = length(knee - hip), length(ankle - knee), length(ankle - hip)
    return upper, lower, straight, np.maximum(straight, (1.0 - SOFT_ZONE) * (upper + lower))


def _most_roll(weight):
    """The most the heel roll turns, per frame: it eases in with the IK as the foot lands."""
    return MAX_ROLL * weight**2


def run_stages(stages):
    """What a generator of stages (``solve_leg_stages``) returns, all its stages run at once."""
    while True:
        try:
            next(stages)
        except StopIteration as done:
            return done.value


def solve_joints_cf(*args, **kwargs):
    """``solve_joints_stages`` (its arguments) with its stages run at once."""
    return run_stages(solve_joints_stages(*args, **kwargs))


def solve_joints_stages(
    hip,
    knee,
    ankle,
    forward,
    ball,
    plant,
    turn,
    weight,
    timing: FootTiming | None = None,
    normal=None,
    carried: CarriedLeg | None = None,
):
    """The leg IK, component-first (see ``_cf``), broadcasting over the trailing axes: the world
    turns (3, 3, ...) taking the carried thigh, shin and foot to their solved pose (applied on
    the left), the solved knee and ankle, the ankle's target and the shortfall (...) counted
    with the weight, as (thigh, shin, foot, knee, ankle, target, shortfall).

    hip, knee, ankle: the carried joints (3, ...), of one shape; forward: the carried foot's
    forward direction; ball: the carried ball of the foot (toe head), or None without a toe;
    plant: the planted ankle; turn (3, 3, ...): the planted foot's rotation from the carried
    one; weight (L,): one per element of the last axis; timing: when the last axis is frames,
    the foot's ``FootTiming``: the heel roll rises and falls at its rates, and the swing after a
    release holds the release's correction (a departing foot leaves its release pose for the
    carried one instead of reaching back for the plant it left), eased out no faster than the
    joint rates allow (``_release_weights``); normal: the carried leg's plane normal
    (``leg_plane_normal_cf``) when the caller has it already; carried: the ``CarriedLeg`` these
    joints are, when they are one (what it derives of them is made once).

    A plant out of reach rolls heel-up over the ball (``_roll_over_ball_cf``), the two-bone IK
    reaches for it, and the thigh, the shin in the thigh and the foot turn `weight` of the way
    in joint space: weight 0 keeps the carried leg exactly, 1 is the full solution. Blending
    the joints, not the target, keeps the knee smooth when a departing plant is out of reach
    (a target sliding in from beyond full extension would snap the knee).

    A generator: it yields between its stages (a fraction of a millisecond each for a cycle's
    legs), so a stream can spread one solve over several frames, and returns the result.
    """
    weight = np.asarray(weight, dtype=float)
    if weight.ndim != 1:
        raise ValueError("the leg IK takes one weight per element of the last axis")
    # the roll's reach eases in with the IK as the foot lands (`most`); after the release the
    # swing unwinds it (``_release_weights``)
    lengths = _lengths(hip, knee, ankle) if carried is None else carried.lengths
    upper, lower, straight, limit = lengths
    most = _most_roll(weight)
    if timing is not None and timing.pivot:
        plant, turn = yield from _pivot_on_ball_cf(plant, turn, ankle, ball, forward, timing)
    yield
    foot = turn
    if ball is not None:
        rate = timing.roll_sums if timing is not None else None
        roll, plant = yield from _roll_over_ball_cf(
            plant, mv(turn, ball - ankle), hip, limit, most, rate
        )
        foot = mm(roll, turn)
    yield
    if normal is None:
        normal = leg_plane_normal_cf(hip, knee, ankle, forward)
    new_knee, new_ankle, shortfall, new_normal = solve_two_bone_cf(
        hip, upper, lower, straight, normal, plant, None if carried is None else carried.terms
    )
    yield
    # thigh and shin in one go, stacked after the components: half the numpy calls
    before = None if carried is None else carried.bone_frames
    bones = aligning_rotation_cf(
        np.stack([knee - hip, ankle - knee], 1) if carried is None else carried.directions,
        normal[:, None],
        stacked([new_knee - hip, new_ankle - new_knee], 1),
        new_normal[:, None],
        before,
    )
    thigh, shin = bones[:, :, 0], bones[:, :, 1]
    yield
    if ball is None:  # the caller's turn, maybe broadcast: written below
        foot = np.array(np.broadcast_to(turn, thigh.shape))
    blend = weight
    if timing is not None and timing.releases[0].size:
        # the swing after a release takes its correction
        held, room = timing.releases
        release, since = timing.released
        bones[..., held] = bones[..., release]  # (the thigh's and the shin's)
        foot[..., held] = foot[..., release]
        rates = timing.joint_rates
        blend = yield from _release_weights(
            thigh, shin, foot, weight, release, held, room, rates, since
        )
        yield
    if blend.ndim == 1:  # frames alone (a stream's solve): no reductions over samples
        rigid, partly = blend <= 0, (blend < 1) & (blend > 0)
    else:
        frames = tuple(range(blend.ndim - 1))  # the samples' axes: a frame decides for all
        rigid = np.all(blend <= 0, axis=frames)
        partly = np.any(blend < 1, axis=frames) & np.any(blend > 0, axis=frames)
    zero = rigid.nonzero()[0]  # the carried leg (frames: one axis)
    if zero.size:
        bones[..., zero] = identity(bones.ndim)  # (the thigh's and the shin's)
        foot[..., zero] = identity(foot.ndim)
        new_knee[..., zero], new_ankle[..., zero] = knee[..., zero], ankle[..., zero]
    part = partly.nonzero()[0]
    if part.size:
        hip_p, knee_p, thigh_p = hip[..., part], knee[..., part], thigh[..., part]
        # the thigh, the shin in the thigh and the foot, part of the way
        joints = stacked([thigh_p, mtm(thigh_p, shin[..., part]), foot[..., part]], 2)
        yield
        turned = partial_rotation_cf(joints, blend[..., part])
        yield
        thigh_p = turned[:, :, 0]
        shin_p = mm(thigh_p, turned[:, :, 1])
        thigh[..., part], shin[..., part], foot[..., part] = thigh_p, shin_p, turned[:, :, 2]
        new_knee[..., part] = hip_p + mv(thigh_p, knee_p - hip_p)
        new_ankle[..., part] = new_knee[..., part] + mv(shin_p, ankle[..., part] - knee_p)
    return thigh, shin, foot, new_knee, new_ankle, plant, shortfall * weight


def fused_rows(
    hip, knee, ankle, forward, ball, weight, timing: FootTiming, carried, anchors, plant_z
):
    """What ``kernels.leg_solve`` (``solve_joints_cf`` fused, sample by sample) takes of a
    carried leg constant over samples, points (3, 1, N), with a toe (`ball`), its weight and
    timing, its carried bones' rotations (thigh, shin, foot) (3, 3, N), its plants (N,) and
    their heights (N,): (the per-frame rows (``kernels.ROWS``, N), the holds, the plants, the
    pivot's held frames (N,) each, whether it pivots)."""
    n = len(weight)
    rows = np.zeros((kernels.ROWS, n))
    weight = np.asarray(weight, dtype=float)
    points = [(kernels.HIP, hip), (kernels.KNEE, knee), (kernels.ANKLE, ankle)]
    points += [(kernels.FORWARD, forward), (kernels.OFFSET, ball - ankle)]
    points += [(kernels.NORMAL, leg_plane_normal_cf(hip, knee, ankle, forward))]
    for row, v in points:
        rows[row : row + 3] = np.broadcast_to(v, (3, 1, n))[:, 0]
    *lengths, limit = _lengths(hip, knee, ankle)
    for row, v in zip((kernels.UPPER, kernels.LOWER, kernels.STRAIGHT), lengths):
        rows[row] = np.broadcast_to(v, (1, n))[0]
    rows[kernels.LIMIT], rows[kernels.MOST] = limit[0], _most_roll(weight)
    rows[kernels.WEIGHT] = weight
    pivot_held = np.zeros(n, dtype=bool)
    if timing.pivot:
        centre, low, high, ramp = timing.pivot_frames
        rows[kernels.FACING], rows[kernels.CENTRE] = timing.facing, centre
        rows[kernels.LOW], rows[kernels.HIGH], rows[kernels.RAMP] = low, high, ramp
        rows[kernels.PIVOT_SUM] = timing.pivot_sums[0]
        pivot_held = np.asarray(timing.held, dtype=bool)
    held, room = timing.releases
    rows[kernels.ROOM, held] = room
    rows[kernels.ROLL_UP], rows[kernels.ROLL_DOWN] = timing.roll_sums
    for row, m in zip((kernels.THIGH, kernels.SHIN, kernels.FOOT), carried):
        rows[row : row + 9] = np.asarray(m).reshape(9, n)
    rows[kernels.PLANT_Z] = plant_z
    released = np.isin(np.arange(n), timing.hold[held])  # a release a swing holds
    rows[kernels.SOLVED] = (weight > 0) | released
    forward = rows[kernels.FORWARD : kernels.FORWARD + 3]
    flat = np.hypot(forward[0], forward[1])
    rows[kernels.FORWARD_YAW] = np.arctan2(forward[1], forward[0])
    rows[kernels.FORWARD_FLAT] = np.abs(forward[2]) <= _STEEP_SLOPE * flat
    offset = rows[kernels.OFFSET : kernels.OFFSET + 3]  # the ball from the ankle
    rise = np.arctan2(-offset[2], np.hypot(offset[0], offset[1]))
    rows[kernels.UPRIGHT] = np.maximum(np.pi / 2 - rise, 0.0)
    hold = np.ascontiguousarray(timing.hold, dtype=np.int64)
    anchors = np.ascontiguousarray(anchors, dtype=np.int64)
    return rows, hold, anchors, pivot_held, bool(timing.pivot)


def solve_leg(
    chain: LegChain,
    carried: np.ndarray,
    plant: np.ndarray,
    weight: np.ndarray,
    timing: FootTiming | None = None,
) -> SolvedLeg:
    """The leg IK on bone matrices: the leg's rigidly carried bones (..., k, 4, 4) toward
    the planted foot matrix `plant` (..., 4, 4), one weight per element of the last leading
    axis (a number for a single leg); the foot's `timing` when that axis is frames."""
    if plant.ndim == 2:  # a single leg: the IK weighs along a last axis
        one = solve_leg(chain, carried[None], plant[None], np.reshape(weight, 1))
        return SolvedLeg(**{f.name: getattr(one, f.name)[0] for f in fields(one)})
    return run_stages(solve_leg_stages(chain, carried, plant, weight, timing))


@dataclass(frozen=True)
class CarriedLeg:
    """What the leg IK takes of the carried bones (..., k, 4, 4) alone, component-first: the
    same for every solve over those bones (a stream's solves of one cycle), so made once."""

    bones: np.ndarray  # (..., k, 4, 4)
    hip: np.ndarray  # (3, ...) each
    knee: np.ndarray
    ankle: np.ndarray
    forward: np.ndarray
    toe: np.ndarray | None
    foot_inverse: np.ndarray  # (3, 3, ...)
    normal: np.ndarray  # (3, ...) the leg plane's (``leg_plane_normal_cf``)

    @classmethod
    def of(cls, chain: LegChain, bones: np.ndarray) -> CarriedLeg:
        joints = soa(bones[..., :3, 3])  # (3, ..., k)
        hip, knee, ankle = joints[..., 0], joints[..., 1], joints[..., 2]
        foot = bones[..., 2, :3, :3]
        toe = joints[..., 3] if chain.toe >= 0 else None
        forward = soa(foot[..., :, 1]) if toe is None else toe - ankle
        # the plant's turn from the carried foot is P F^-1: the inverse, not the transpose
        # over the scale, as keyed bones are scaled rotations only to float32 precision; so
        # the foot lands on its plant exactly
        foot_inverse = inverse(soa_matrix(foot))
        normal = leg_plane_normal_cf(hip, knee, ankle, forward)
        return cls(bones, hip, knee, ankle, forward, toe, foot_inverse, normal)

    # what every solve derives of the carried bones alone, derived in the first that needs it
    @cached_property
    def lengths(self) -> tuple[np.ndarray, ...]:
        """``_lengths`` of the carried joints."""
        return _lengths(self.hip, self.knee, self.ankle)

    @cached_property
    def terms(self) -> tuple:
        """``ik.two_bone_terms`` of the carried bones' lengths."""
        upper, lower, straight, _ = self.lengths
        return two_bone_terms(upper, lower, straight)

    @cached_property
    def directions(self) -> np.ndarray:
        """(3, 2, ...) the thigh's and the shin's directions, hip to knee and knee to ankle."""
        return np.stack([self.knee - self.hip, self.ankle - self.knee], 1)

    @cached_property
    def bone_frames(self) -> np.ndarray:
        """``aligning_frames`` of the thigh and the shin in the leg plane."""
        return aligning_frames(self.directions, self.normal[:, None])


def solve_leg_stages(
    chain: LegChain,
    carried: np.ndarray | CarriedLeg,
    plant: np.ndarray,
    weight: np.ndarray,
    timing: FootTiming | None = None,
):
    """``solve_leg`` of legs (..., k, 4, 4) (or their ``CarriedLeg``) as a generator of stages
    (``solve_joints_stages``) that returns its ``SolvedLeg``."""
    leg = carried if isinstance(carried, CarriedLeg) else CarriedLeg.of(chain, carried)
    hip, knee, ankle, toe, rot = leg.hip, leg.knee, leg.ankle, leg.toe, leg.bones[..., :3, :3]
    turn = mm(soa_matrix(plant[..., :3, :3]), leg.foot_inverse)
    yield
    thigh, shin, foot_turn, new_knee, new_ankle, target, shortfall = yield from solve_joints_stages(
        hip,
        knee,
        ankle,
        leg.forward,
        toe,
        soa(plant[..., :3, 3]),
        turn,
        weight,
        timing,
        leg.normal,
        leg,
    )
    yield
    turns = [thigh, shin, foot_turn]
    points = [hip, new_knee, new_ankle]
    if toe is not None:
        turns.append(foot_turn)
        points.append(new_ankle + mv(foot_turn, toe - ankle))
    out = leg.bones.copy()
    out[..., :3, :3] = aos_matrix(stacked(turns, -1)) @ rot  # (matmul: ten times einsum's)
    for k, v in enumerate(points):
        out[..., k, :3, 3] = aos(v)
    return SolvedLeg(  # views of the bone matrices, so holding the result costs nothing more
        knee=out[..., 1, :3, 3],
        ankle=out[..., 2, :3, 3],
        target=aos(target),
        shortfall=shortfall,
        thigh=out[..., 0, :3, :3],
        shin=out[..., 1, :3, :3],
        foot=out[..., 2, :3, :3],
        world=out,
    )


def enforce_leg(
    world: np.ndarray,
    delta: np.ndarray,
    chain: LegChain,
    anchors: np.ndarray,
    weight: np.ndarray,
    timing: FootTiming | None = None,
    lock: np.ndarray | None = None,
    plant_delta: np.ndarray | None = None,
) -> SolvedLeg:
    """IK for one leg over a deformed clip.

    world: original world matrices (N, B, 4, 4); delta: ground deltas D (..., N, 4, 4);
    anchors: (N,) plant contact frame per frame; weight: (N,) IK weight in [0, 1];
    timing: the foot's ``FootTiming`` (heel roll rates, release holds and their ease-out);
    lock: (N, 3) the Lock Plants offsets of the foot (``lock_offsets``), or None to keep the
    capture's own ball motion.
    plant_delta: the deltas that carry the plants when the body's differ (a lean into turns
    banks the body, not the plants).
    """
    # solved in each frame's body frame (D_i^-1 applied), where the carried leg is the
    # original one: a departing leg's held correction then turns with the body
    foot = locked_feet(world[:, chain.foot], lock)
    carrier = delta if plant_delta is None else plant_delta
    body_plant = similarity_inverse(delta) @ carrier[..., anchors, :, :] @ foot
    carried = np.broadcast_to(
        world[:, list(chain.bones)], delta.shape[:-2] + world[:, list(chain.bones)].shape[1:]
    )
    solved = solve_leg(chain, carried, body_plant, weight, timing)
    out = delta[..., :, None, :, :] @ solved.world
    target = np.einsum("...ij,...j->...i", delta[..., :3, :3], solved.target) + delta[..., :3, 3]
    return SolvedLeg(
        knee=out[..., 1, :3, 3],
        ankle=out[..., 2, :3, 3],
        target=target,
        shortfall=solved.shortfall,
        thigh=out[..., 0, :3, :3],
        shin=out[..., 1, :3, :3],
        foot=out[..., 2, :3, :3],
        world=out,
        body=solved,
    )
