"""Continuous cycles: a streaming controller that produces the pose frame by frame.

Cycle k + 1 starts at cycle k's deformed end ground frame, so the root trajectory is continuous.
The deformation is integrated frame by frame (``v'_i = R(A_i) (v_i + s w_i u_i)`` with the turn
accumulated as ``A_i = A_{i-1} + phi / M``), which equals the batch deformation for constant
parameters and lets parameters change at any frame, taking effect from the next one.

At every join the captured cycle does not concatenate perfectly: the body eases from the end
pose of cycle k into cycle k + 1 over a window (each bone's local rotation offset and the root's
residual offset fade out), and every foot plant carried across the join is corrected by
``F G^-1``: the foot's matrix F at the end of cycle k over the same foot's G at the start of
k + 1, so the support foot neither slides nor twists. A foot in the air aims at its next
contact's plant, predicted from the current parameters at every frame (paper, Transitioning).

The cycles may come from different controllers of one skeleton (a library's: a start step, walk
cycles, a side step, a stop step): the streamer is given them all and told which one the next
cycle is (``choose``); a join between two controllers eases from the first one's end pose and
carries the plants by the first one's F over the second one's G, as between two cycles of one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .clip import basis_matrices, rest_offsets
from .controller import Controller
from .ik import partial_rotation
from .legs import similarity_inverse, solve_leg
from .phases import smoothstep
from .rotations import decompose
from .trajectory import ground_matrices


@dataclass(frozen=True)
class ChainSettings:
    join_blend: float = 0.3  # s over which the body eases from one cycle's end into the next
    # A captured cycle turns a little on its own (a walker's drift); chained, that would make a
    # "straight" walk a wide circle, so each chained cycle is turned back by its own heading
    # change unless this is off. Turns given as parameters come on top.
    close_heading: bool = True
    # A new parameter set is reached over this time, starting on the next frame: an instant
    # jump of the turn would throw the predicted plants of the feet in the air (and so the
    # legs) by centimetres in one frame. 0 applies it at once.
    parameter_ease: float = 0.2  # s


@dataclass(frozen=True)
class FramePose:
    world: np.ndarray  # (B, 4, 4) every bone's world matrix
    object_matrix: np.ndarray  # (4, 4)
    shortfall: np.ndarray  # (2,) left and right IK shortfall, metres
    ground: np.ndarray  # (4, 4) the deformed ground frame
    cycle: int
    frame: int  # index inside the cycle


def _partial_transform(m: np.ndarray, weight: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = partial_rotation(m[:3, :3], np.asarray(weight))
    out[:3, 3] = weight * m[:3, 3]
    return out


def _rotate(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


class _FootSchedule:
    """Per cycle frame: in contact, which contact, and in the air whether the foot answers to
    its last plant or to its next contact (which may be in the next cycle)."""

    def __init__(self, intervals, weights, n: int, cyclic: bool):
        self.weight = weights
        starts = np.array([a for a, _ in intervals])
        ends = np.array([b for _, b in intervals])
        frames = np.arange(n)
        self.contact = np.full(n, -1)
        for a, b in intervals:
            self.contact[a : b + 1] = a
        first_next = starts[0] + (n - 1) if cyclic else np.inf  # next cycle's first contact
        nxt = np.array(
            [starts[starts > f].min() if np.any(starts > f) else first_next for f in frames]
        )
        prev_release = np.array(
            [ends[ends < f].max() if np.any(ends < f) else -np.inf for f in frames]
        )
        self.next_contact = nxt  # cycle-local; >= n - 1 means in the next cycle
        self.aim_next = (self.contact < 0) & (nxt - frames < frames - prev_release)


Track = tuple  # (xy (2,), turned, oriented): the trajectory integrated up to a frame


@dataclass(frozen=True)
class CyclePlan:
    """What every chained cycle of one controller shares, computed once (``CyclePlan.of``)."""

    frame_count: int  # n; chained cycles share their join frame, so each adds n - 1
    world: np.ndarray  # (N, B, 4, 4) the original cycle
    object_matrix: np.ndarray  # (N, 4, 4)
    carry_object: bool  # the trajectory rides on the armature object
    moved: np.ndarray  # (B,) bones the ground delta carries
    chains: tuple
    ground: np.ndarray  # (N, 4, 4) the original ground frames G_i, and their inverses
    ground_inv: np.ndarray
    eased: np.ndarray  # (E, B, 4, 4) a new cycle's first frames, eased from the last one's end
    steps: np.ndarray  # (M, 2) the displacements v_i
    push: np.ndarray  # (M, 2) stretch per metre, w_i u_i
    theta: np.ndarray  # (N,) the trajectory shape's yaw
    start_xy: np.ndarray  # (2,)
    closure: float  # turn added to every cycle to undo the capture's own heading change
    feet: dict  # side -> _FootSchedule
    ease_frames: int  # frames over which a new parameter set is reached

    @classmethod
    def of(cls, controller: Controller, settings: ChainSettings) -> CyclePlan:
        c = controller
        n = c.frame_count
        ground = c.trajectory.matrices()
        cyclic = c.analysis.cycle.kind == "CYCLE"
        return cls(
            frame_count=n,
            world=c.world,
            object_matrix=c.clip.object_matrix,
            carry_object=c.analysis.carrier == "OBJECT",
            moved=c.moved,
            chains=c.chains,
            ground=ground,
            ground_inv=c.ground_inverse,
            eased=_eased_bodies(c, ground, join_frames(c, settings)),
            steps=c.shape.displacements,
            push=c.shape.weights[:, None] * c.shape.units,
            theta=c.shape.theta,
            start_xy=c.shape.start_xy,
            closure=heading_closure(c, settings),
            feet={
                ch.side: _FootSchedule(
                    c.contacts.intervals[ch.side], c.phases.weights[ch.side], n, cyclic
                )
                for ch in c.chains
            },
            ease_frames=round(settings.parameter_ease * c.clip.fps),
        )

    @property
    def last(self) -> int:
        """m = n - 1, the last frame of a cycle and the count of its displacements."""
        return self.frame_count - 1

    def advance(self, track: Track, first: int, last: int, params) -> Track:
        """The track after integrating frames first..last (indices of displacements + 1)."""
        if last < first:
            return track
        xy, turned, oriented = track
        s, phi, psi = params
        phi = phi + self.closure
        m = self.last
        k = np.arange(1, last - first + 2)
        angles = turned + k * phi / m
        v = _rotate(self.steps[first - 1 : last] + s * self.push[first - 1 : last], angles)
        return xy + v.sum(axis=0), angles[-1], oriented + len(k) * psi / m

    def ground_at(self, start: np.ndarray, track: Track, frame: int) -> np.ndarray:
        """The world ground frame at `frame` of a cycle starting at `start`, on `track`."""
        xy, turned, oriented = track
        local = ground_matrices(np.asarray(xy), np.asarray(self.theta[frame] + turned + oriented))
        return start @ self.ground_inv[0] @ local


def heading_closure(c: Controller, settings: ChainSettings = ChainSettings()) -> float:
    """The turn added to every chained cycle of `c` to undo the capture's own heading change."""
    theta = c.trajectory.theta
    return -(theta[-1] - theta[0]) if settings.close_heading else 0.0


def join_frames(c: Controller, settings: ChainSettings) -> int:
    return max(1, round(settings.join_blend * c.clip.fps))


def _end_pose(c: Controller, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(each bone's local rotation (B, 3, 3), the hips' residual G^-1 H (4, 4)) at `frame`."""
    hips = c.clip.skeleton.index(c.analysis.bone_map["hips"])
    _, rotation, _ = decompose(basis_matrices(c.clip)[frame : frame + 1])
    return rotation[0], c.ground_inverse[frame] @ c.world[frame, hips]


def _eased_bodies(
    c: Controller, ground: np.ndarray, frames: int, before: Controller | None = None
) -> np.ndarray:
    """Original-placement world matrices of a cycle's first `frames` frames, eased from the end
    pose of the cycle before (of `before`, a controller of the same skeleton; default: `c`):
    each bone's local rotation offset and the root's residual offset fade out."""
    sk = c.clip.skeleton
    count = len(sk.names)
    hips = sk.index(c.analysis.bone_map["hips"])
    offsets = rest_offsets(sk)
    basis_loc, basis_rot, basis_scale = decompose(basis_matrices(c.clip))
    residual = c.ground_inverse @ c.world[:, hips]
    if before is None:
        end_rot, end_residual = basis_rot[-1], residual[-1]
    else:
        end_rot, end_residual = _end_pose(before, before.frame_count - 1)
    join_rot = end_rot @ np.swapaxes(basis_rot[0], -1, -2)
    join_residual = end_residual @ np.linalg.inv(residual[0])
    below_hips = [b for b in range(count) if b == hips or sk.is_ancestor(hips, b)]
    out = []
    for i in range(min(frames, c.frame_count)):
        blend = 1.0 - smoothstep(i / frames)
        basis = np.zeros((count, 4, 4))
        rot = partial_rotation(join_rot, np.full(count, blend)) @ basis_rot[i]
        basis[:, :3, :3] = rot * basis_scale[i][:, None, :]
        basis[:, :3, 3] = basis_loc[i]
        basis[:, 3, 3] = 1.0
        local = offsets @ basis
        world = c.world[i].copy()
        for b in below_hips:  # parents come before their children
            if b == hips:
                world[b] = ground[i] @ (_partial_transform(join_residual, blend) @ residual[i])
            else:
                world[b] = world[sk.parents[b]] @ local[b]
        out.append(world)
    return np.array(out)


@dataclass
class StreamState:
    """Where a stream is: the frame last produced, the integrated track, the parameters."""

    start: np.ndarray  # (4, 4) the world ground frame the current cycle starts from
    track: Track  # integrated up to `frame`
    cycle: int = 0
    frame: int = -1  # in the cycle; -1 before the first frame
    parameters: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in effect, eased
    ramp: tuple = field(default_factory=lambda: (np.zeros(3), np.zeros(3), 0))  # from, to, left
    plants: dict = field(default_factory=dict)  # side -> the D of its current plant
    controller: int = 0  # which of the streamer's controllers the current cycle is
    next_controller: int = 0  # and the next one
    eased: np.ndarray | None = None  # the current cycle's first frames eased from the last's end


class StreamingController:
    """Chained cycles produced one frame at a time (see the module doc): of one controller, or
    of `followers` too (controllers of the same skeleton; ``choose`` picks each cycle's)."""

    def __init__(
        self,
        controller: Controller,
        settings: ChainSettings = ChainSettings(),
        followers: Sequence[Controller] = (),
    ):
        self.controllers = (controller, *followers)
        self.settings = settings
        self.plans = [CyclePlan.of(c, settings) for c in self.controllers]
        self._joins: dict[tuple[int, int], np.ndarray] = {}  # (from, to) -> eased first frames
        self.reset()

    def reset(self, start_ground: np.ndarray | None = None, controller: int = 0) -> None:
        """Back to the first frame of cycle 0 of `controller` (an index into the streamer's
        controllers), starting at `start_ground` (default: that clip's)."""
        p = self.plan = self.plans[controller]
        self.state = StreamState(
            start=p.ground[0].copy() if start_ground is None else np.array(start_ground),
            track=(p.start_xy.copy(), 0.0, 0.0),
            plants=dict.fromkeys(p.feet),
            controller=controller,
            next_controller=controller,
        )

    def choose(self, controller: int) -> None:
        """The controller (an index into the streamer's) the next cycle is taken from."""
        if not 0 <= controller < len(self.plans):
            raise ValueError("no controller %d among %d" % (controller, len(self.plans)))
        self.state.next_controller = controller

    def _joined(self, before: int, after: int) -> np.ndarray:
        """The first frames of a cycle of `after` eased from the end pose of `before`."""
        if before == after:
            return self.plans[after].eased
        if (before, after) not in self._joins:
            c = self.controllers[after]
            self._joins[before, after] = _eased_bodies(
                c,
                self.plans[after].ground,
                join_frames(c, self.settings),
                self.controllers[before],
            )
        return self._joins[before, after]

    def set_parameters(
        self, stretch: float, turn: float, orientation: float, at_once: bool = False
    ) -> None:
        """Whole-cycle stretch (m), turn and orientation (rad): reached from the next frame on
        over the parameter ease (`at_once` skips it, as for the very first frame)."""
        values = np.array([stretch, turn, orientation], dtype=float)
        if not np.all(np.isfinite(values)):
            raise ValueError("parameters must be finite")
        st = self.state
        frames = 0 if at_once else self.plan.ease_frames
        st.ramp = (st.parameters.copy(), values, frames)
        if frames == 0:
            st.parameters = values

    def _ease_parameters(self) -> None:
        st = self.state
        start, goal, left = st.ramp
        if left > 0:
            total = max(1, self.plan.ease_frames)
            st.parameters = goal + (start - goal) * (left - 1) / total
            st.ramp = (start, goal, left - 1)

    def _predicted_delta(self, target: float) -> np.ndarray:
        """D at a future frame of this cycle, or of the next (target >= n - 1), if the current
        parameters hold until then."""
        p, st = self.plan, self.state
        m, params = p.last, st.parameters
        if target <= m:
            t = int(target)
            track = p.advance(st.track, st.frame + 1, t, params)
            return p.ground_at(st.start, track, t) @ p.ground_inv[t]
        start = p.ground_at(st.start, p.advance(st.track, st.frame + 1, m, params), m)
        t = int(target - m)
        track = p.advance((p.start_xy, 0.0, 0.0), 1, t, params)
        # the next cycle's delta acts on its own frames; ours are one cycle ahead of them
        wrap = p.ground[0] @ p.ground_inv[m]
        return p.ground_at(start, track, t) @ p.ground_inv[t] @ wrap

    def _start_next_cycle(self) -> None:
        p, st = self.plan, self.state
        q = self.plans[st.next_controller]
        end = p.ground_at(st.start, st.track, p.last)
        for ch in p.chains:
            if st.plants[ch.side] is not None:  # F G^-1: the plant carries across the join
                last, first = p.world[p.last, ch.foot], q.world[0, ch.foot]
                st.plants[ch.side] = st.plants[ch.side] @ last @ similarity_inverse(first)
        st.eased = self._joined(st.controller, st.next_controller)
        self.plan, st.controller = q, st.next_controller
        st.start, st.cycle, st.frame = end, st.cycle + 1, 0
        st.track = (q.start_xy.copy(), 0.0, 0.0)

    def step(self) -> FramePose:
        """The next frame (the first call gives frame 0 of cycle 0)."""
        st = self.state
        if st.frame == self.plan.last:
            self._start_next_cycle()  # which may switch to another controller's plan
        p = self.plan
        self._ease_parameters()
        i = st.frame + 1  # -1 + 1 = 0 on the first call; a new cycle resumes at frame 1
        if i > 0:
            st.track = p.advance(st.track, i, i, st.parameters)
        st.frame = i
        ground = p.ground_at(st.start, st.track, i)
        delta = ground @ p.ground_inv[i]
        body = st.eased[i] if st.cycle > 0 and i < len(st.eased) else p.world[i]
        world = np.where(p.moved[:, None, None], delta @ body, body)
        obj = delta @ p.object_matrix[i] if p.carry_object else p.object_matrix[i]
        shortfall = np.zeros(2)
        legs = []  # (index, chain, plant matrix of the foot, weight)
        for k, chain in enumerate(p.chains):
            foot = p.feet[chain.side]
            if foot.contact[i] == i or (foot.contact[i] >= 0 and st.plants[chain.side] is None):
                st.plants[chain.side] = delta  # touch-down: the plant is this frame's D
            if foot.aim_next[i]:
                plant = self._predicted_delta(foot.next_contact[i])
            else:
                plant = st.plants[chain.side]
            if plant is not None:  # before any plant, the leg stays as carried
                legs.append((k, chain, plant @ p.world[i, chain.foot], foot.weight[i]))
        if legs and len({len(chain.bones) for _, chain, _, _ in legs}) == 1:
            # both legs in one vectorised solve: per-call overhead dominates a single frame
            bones = np.array([list(chain.bones) for _, chain, _, _ in legs])
            solved = solve_leg(
                legs[0][1],
                world[bones],
                np.array([p for *_, p, _ in legs]),
                np.array([w for *_, w in legs]),
            )
            world[bones] = solved.world
            shortfall[[k for k, *_ in legs]] = solved.shortfall
        else:
            for k, chain, plant, weight in legs:
                bones = list(chain.bones)
                solved = solve_leg(chain, world[bones], plant, np.asarray(weight))
                world[bones] = solved.world
                shortfall[k] = solved.shortfall
        return FramePose(
            world=world,
            object_matrix=obj,
            shortfall=shortfall,
            ground=ground,
            cycle=st.cycle,
            frame=i,
        )

    def run(self, schedule) -> list[FramePose]:
        """Frames for whole cycles: `schedule` is a list of (stretch, turn, orientation), one per
        cycle, each set on the cycle's first frame (frame 0 of cycle 0 is included)."""
        self.reset()
        out = []
        for k, params in enumerate(schedule):
            self.set_parameters(*params, at_once=k == 0)
            count = self.plan.frame_count if k == 0 else self.plan.last
            out.extend(self.step() for _ in range(count))
        return out


def chain_contacts(intervals, n: int, cycles: int) -> list[tuple[int, int]]:
    """One foot's contact intervals (cycle indices) over `cycles` chained cycles of n frames
    sharing their join frames; contacts that meet at a join become one."""
    return sequence_contacts([(intervals, n)] * cycles)


def sequence_contacts(cycles) -> list[tuple[int, int]]:
    """One foot's contact intervals over chained cycles, each (its intervals, its n frames),
    sharing their join frames; contacts that meet at a join become one."""
    out: list[tuple[int, int]] = []
    offset = 0
    for intervals, n in cycles:
        for a, b in intervals:
            a, b = a + offset, b + offset
            if out and a <= out[-1][1] + 1:
                out[-1] = (out[-1][0], max(b, out[-1][1]))
            else:
                out.append((a, b))
        offset += n - 1
    return out
