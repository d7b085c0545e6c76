"""Continuous cycles: a streaming controller that produces the pose frame by frame.

Cycle k + 1 starts at cycle k's deformed end ground frame, so the root trajectory is continuous.
The deformation is integrated frame by frame (``v'_i = R(A_i) (v_i + s w_i u_i)`` with the turn
accumulated as ``A_i = A_{i-1} + phi (k_i - k_{i-1})``, k_i the trajectory shape's share of
the motion done by frame i, ``i / M`` for uniform weights, and the orientation by ``psi / M``),
which equals the batch deformation for constant parameters and lets parameters change at any
frame, taking effect from the next one.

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

Two cycles need not travel alike at their join (a walk forward, then a side step: the hips'
travel turns 77 degrees in one frame; a cycle after one with a final orientation of its own:
the travel turns by that orientation): where the hips would turn or change speed faster
across it than inside either captured cycle (times ``JOIN_RATE``), their path is eased over a
window around the join (``eased_track``: a cubic from the travel before to the travel after,
the shortest window that keeps within those rates), a horizontal offset on the body that is
zero outside the window, so every cycle still ends where its parameters put it. The window
starts before the join when the next controller is chosen early enough (``chained_cycles``
chooses it as a cycle's first frame is planned, with the next cycle's parameters, so the
cycle's legs are solved once, knowing the join ahead); what follows the join is eased
again from the frames produced once the next cycle's parameters are set.
"""

from __future__ import annotations

import math
import operator as op
from collections import deque
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from itertools import pairwise
from time import perf_counter, thread_time

import numpy as np

from .clip import basis_matrices, rest_offsets
from .controller import Controller
from .ik import partial_rotation
from .lean import banked_stages, check_lean, cycle_neighbours
from .legs import (
    CarriedLeg,
    FootTiming,
    carry_riders,
    locked_feet,
    similarity_inverse,
    solve_leg_stages,
)
from .phases import hermite_basis, smoothstep
from .rotations import affine_inverse, decompose, steady_arctan2, turn_angle
from .trajectory import ground_matrices

# The most a captured cycle may turn on its own and still be a drift that chaining turns out:
# the straight sample cycles drift by 1 to 9 degrees per cycle; a turning walk turns by tens.
DRIFT_LIMIT = np.radians(15.0)

# Across a join between two controllers the hips' travel turns and changes speed at most this
# many times as fast as inside either captured cycle (their worst frame to frame)
JOIN_RATE = 2.0
SLOW = 0.3  # m/s for a 0.9 m leg: travel slower than this has no direction worth measuring

# A streamer planning frames ahead of the one it gives (``lookahead``) spreads each solve of
# the legs over the steps before its frame (``StreamingController._solve_ahead``): each step
# runs its even share of the stages left, more while the step stays within this (seconds,
# the step's own work included), and what later steps could not do in STAGE_LATER each
STAGE_BUDGET = 0.4e-3
STAGE_LATER = 1e-3
STAGE_GUESS = 0.25e-3  # s, a stage not timed yet
STAGES_GUESS = 18  # a solve's stages before one has run to its end
_UPRIGHT_ROWS = ([0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0])  # a ground frame's last two rows
_EYE4 = np.eye(4)[None]  # (1, 4, 4) a chain's plant before any is carried
_EYE4.setflags(write=False)


@dataclass(frozen=True)
class ChainSettings:
    join_blend: float = 0.3  # s over which the body eases from one cycle's end into the next
    # A captured cycle turns a little on its own (a walker's drift); chained, that would make a
    # "straight" walk a wide circle, so each chained cycle is turned back by its own heading
    # change unless this is off. Turns given as parameters come on top. A cycle that turns by
    # more than DRIFT_LIMIT is a turning clip: its turn is what it does, and is kept.
    close_heading: bool = True
    # A new parameter set is reached over this time, starting on the next frame: an instant
    # jump of the turn would throw the predicted plants of the feet in the air (and so the
    # legs) by centimetres in one frame. 0 applies it at once.
    parameter_ease: float = 0.2  # s
    # Lock Plants: the ball of each planted foot pinned during support (``legs.lock_offsets``),
    # the capture's own few millimetres of roll and slide removed; eased in over landing.
    lock_plants: bool = False
    # Lean into turns (``lean``): 0 keeps the capture, 1 banks the body by the physical angle.
    lean: float = 0.0


@dataclass(frozen=True)
class FramePose:
    world: np.ndarray  # (B, 4, 4) every bone's world matrix
    object_matrix: np.ndarray  # (4, 4)
    shortfall: np.ndarray  # (2,) left and right IK shortfall, metres
    ground: np.ndarray  # (4, 4) the deformed ground frame
    cycle: int
    frame: int  # index inside the cycle


def _partial_transform(m: np.ndarray, weight: float | np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = partial_rotation(m[:3, :3], np.asarray(weight))
    out[:3, 3] = weight * m[:3, 3]
    return out


def _rotate(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y = v[..., 0], v[..., 1]
    out = np.empty(v.shape)  # (np.stack costs more; the angles are one per vector)
    np.subtract(c * x, s * y, out=out[..., 0])
    np.add(s * x, c * y, out=out[..., 1])
    return out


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
        # the next cycle's contacts the foot in the air aims at
        self.ahead = sorted({int(c) for c in nxt[self.aim_next & (nxt > n - 1)]})
        self._sources: dict = {}

    def sources(self, first_cycle: bool, carried: bool) -> tuple[np.ndarray, np.ndarray]:
        """(N,) per frame whose D its plant is: a frame of the cycle (0..N-1), the plant
        carried into it (N), the k-th next-cycle contact of ``ahead`` (N + 1 + k); and (N,)
        whether it has one (before any, the leg stays as carried). A touch-down's plant is its
        frame's D (a later cycle's frame 0 is the join: produced by the cycle before)."""
        key = (first_cycle, carried)
        if key not in self._sources:
            n = len(self.contact)
            last = n if carried else -1  # the plant in force before the cycle's contacts
            source = np.arange(n)
            known = np.zeros(n, dtype=bool)
            for t in range(n):
                c = self.contact[t]
                if c >= 0 and ((c == t and (t > 0 or first_cycle)) or last < 0):
                    last = t
                if c < 0 and self.aim_next[t]:
                    nxt = int(self.next_contact[t])
                    plant = nxt if nxt <= n - 1 else n + 1 + self.ahead.index(nxt)
                else:
                    plant = last
                if plant >= 0:
                    source[t], known[t] = plant, True
            self._sources[key] = (source, known)
        return self._sources[key]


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
    shares: np.ndarray  # (M,) k_i - k_{i-1}: each displacement's share of the turn
    feet: dict  # side -> _FootSchedule
    ease_frames: int  # frames over which a new parameter set is reached
    feet_world: dict  # side -> (N, 4, 4) the foot's world matrices the plants carry (locked)
    first_feet_inverse: dict  # side -> (4, 4) the inverse of its first frame's (a join's G^-1)
    timing: dict  # side -> the controller's ``legs.FootTiming``
    lean: float  # the lean into turns (``lean``), its balls of the feet and floor height
    balls: dict  # side -> (N, 3) the captured balls the plants carry (locked)
    floor: float
    continues: bool  # a gait cycle (the cycle before the first is the same); else a step
    fps: float
    hips: int  # the hips' bone index
    slow: float  # m per frame: SLOW for this character
    rates: tuple[float, float]  # the captured hips' worst travel turn (rad) and speed change
    # (m per frame, per frame) from one frame to the next (``travel_rates``)
    riders: tuple = (np.zeros(0, dtype=int),) * 2  # ``legs.leg_riders``: carried by the legs
    # both feet's timing laid side by side, for one IK call over both legs (None when the legs
    # have different bone counts: one call each)
    paired_timing: FootTiming | None = None

    @classmethod
    def of(cls, controller: Controller, settings: ChainSettings) -> CyclePlan:
        c = controller
        n = c.frame_count
        ground = c.trajectory.matrices()
        cyclic = c.analysis.cycle.kind == "CYCLE"
        hips = c.clip.skeleton.index(c.analysis.bone_map["hips"])
        slow = SLOW * c.analysis.size_factor / c.clip.fps
        feet_world = {
            ch.side: locked_feet(
                c.world[:, ch.foot], c.locks[ch.side] if settings.lock_plants else None
            )
            for ch in c.chains
        }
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
            shares=np.diff(c.shape.fractions, prepend=0.0),
            feet={
                ch.side: _FootSchedule(
                    c.contacts.intervals[ch.side], c.phases.weights[ch.side], n, cyclic
                )
                for ch in c.chains
            },
            ease_frames=round(settings.parameter_ease * c.clip.fps),
            timing=c.timing,
            feet_world=feet_world,
            first_feet_inverse={side: similarity_inverse(f[0]) for side, f in feet_world.items()},
            lean=check_lean(settings.lean),
            balls={ch.side: c.plant_balls(ch, settings.lock_plants) for ch in c.chains},
            floor=c.contacts.floor,
            continues=cyclic,
            fps=c.clip.fps,
            hips=hips,
            slow=slow,
            rates=travel_rates(c.world[:, hips, :2, 3], slow),
            riders=c.riders,
            paired_timing=FootTiming.side_by_side([c.timing[ch.side] for ch in c.chains])
            if len({len(ch.bones) for ch in c.chains}) == 1
            else None,
        )

    @property
    def last(self) -> int:
        """m = n - 1, the last frame of a cycle and the count of its displacements."""
        return self.frame_count - 1

    @cached_property
    def _frame_rows(self) -> list:
        """Per displacement (share, step, push) as Python floats: ``advance`` of one frame."""
        return list(zip(self.shares.tolist(), self.steps.tolist(), self.push.tolist()))

    @cached_property
    def _theta_rows(self) -> list:
        """The trajectory shape's yaw as Python floats: ``ground_at`` of one frame."""
        return self.theta.tolist()

    @cached_property
    def aimed(self) -> list[int]:
        """The next cycle's contacts any foot in the air aims at (``_FootSchedule.ahead``)."""
        return sorted({t for foot in self.feet.values() for t in foot.ahead})

    @cached_property
    def feet_worlds(self) -> np.ndarray:
        """(C, N, 4, 4) the chains' ``feet_world`` stacked: both legs' plants made at once."""
        return np.stack([self.feet_world[ch.side] for ch in self.chains])

    @cached_property
    def _plant_rows(self) -> dict:
        return {}

    def plant_rows(self, first_cycle: bool, carried: tuple) -> tuple[np.ndarray, np.ndarray]:
        """Where the chains' plants come from in a solve's bank of D (``_solve_stages``: the
        cycle's frames, each chain's plant carried into it, the next cycle's ``aimed``
        contacts), the chains' frames one after the other (C N,), and their IK weights (C, N),
        0 before any plant (``_FootSchedule.sources``); `carried` per chain whether a plant is:
        the same for every solve with as many plants carried, kept (read-only)."""
        key = (first_cycle, carried)
        kept = self._plant_rows.get(key)
        if kept is None:
            n, count = self.frame_count, len(self.chains)
            rows, weights = [], []
            for k, (chain, plant) in enumerate(zip(self.chains, carried)):
                foot = self.feet[chain.side]
                source, known = foot.sources(first_cycle, plant)
                ahead = [n + count + self.aimed.index(t) for t in foot.ahead]
                rows.append(np.array([*range(n), n + k, *ahead])[source])
                weights.append(np.where(known, foot.weight, 0.0))
            kept = self._plant_rows[key] = (np.concatenate(rows), np.array(weights))
            for array in kept:
                array.setflags(write=False)
        return kept

    @cached_property
    def moves_all(self) -> bool:
        """Every bone is carried by the ground delta (a frame's body needs no selection)."""
        return bool(np.all(self.moved))

    @cached_property
    def leg_bones(self) -> tuple[slice | np.ndarray, ...]:
        """Each chain's bones as an index (a frame's legs written in one assignment)."""
        return tuple(_bone_index(ch.bones) for ch in self.chains)

    @cached_property
    def body_bones(self) -> slice | np.ndarray:
        """The bones no leg's solve writes, as an index: a frame's body carries only these."""
        legs = {b for ch in self.chains for b in ch.bones}
        return _bone_index([b for b in range(self.world.shape[1]) if b not in legs])

    def advance(self, track: Track, first: int, last: int, params) -> Track:
        """The track after integrating frames first..last (indices of displacements + 1)."""
        if last < first:
            return track
        xy, turned, oriented = track
        if first == last:  # one frame, as streaming goes: Python floats, the same sums
            s, phi, psi = np.asarray(params, dtype=float).tolist()
            share, (step_x, step_y), (push_x, push_y) = self._frame_rows[first - 1]
            angle = turned + (phi + self.closure) * share
            x, y = step_x + s * push_x, step_y + s * push_y
            c, sn = math.cos(angle), math.sin(angle)
            x0, y0 = np.asarray(xy).tolist()
            moved = np.array([x0 + (c * x - sn * y), y0 + (sn * x + c * y)])
            return moved, angle, oriented + psi / self.last
        s, phi, psi = params
        phi = phi + self.closure
        shares = self.shares[first - 1 : last]
        done = np.cumsum(shares)
        angles = turned + phi * done
        v = _rotate(self.steps[first - 1 : last] + s * self.push[first - 1 : last], angles)
        return xy + v.sum(axis=0), angles[-1], oriented + (last - first + 1) * psi / self.last

    def advance_many(self, track: Track, first: int, last: int, params) -> Track:
        """``advance`` for many parameters (K, 3) at once: positions (K, 2), turns and
        orientations (K,), each what ``advance`` gives for its parameters (the same sums)."""
        xy, turned, oriented = track
        params = np.asarray(params, dtype=float)
        s, phi, psi = params[:, 0, None], params[:, 1, None] + self.closure, params[:, 2]
        done = np.cumsum(self.shares[first - 1 : last])
        angles = turned + phi * done
        v = _rotate(self.steps[first - 1 : last] + s[..., None] * self.push[first - 1 : last],
                    angles)  # fmt: skip
        return xy + v.sum(axis=1), angles[:, -1], oriented + (last - first + 1) * psi / self.last

    def deltas_ahead(self, start: np.ndarray, track: Track, first: int, params) -> np.ndarray:
        """(T, 4, 4) the D of frames first .. first + T - 1 of a cycle starting at `start`, on
        `track` integrated to frame first - 1, frame by frame with `params` (T, 3): ``advance``
        and ``ground_at`` over many frames in one go."""
        xy, turned, oriented = track
        params = np.asarray(params, dtype=float)
        end = first + len(params)
        steps = slice(first - 1, end - 1)  # (slices, not index arrays: the same values)
        s, phi, psi = params.T
        cumsum = np.add.accumulate  # (np.cumsum's own: without its wrapper)
        angles = turned + cumsum((phi + self.closure) * self.shares[steps])
        v = _rotate(self.steps[steps] + s[:, None] * self.push[steps], angles)
        local = ground_matrices(
            xy + cumsum(v, axis=0),
            self.theta[first:end] + angles + oriented + cumsum(psi) / self.last,
        )
        return start @ self.ground_inv[0] @ local @ self.ground_inv[first:end]

    def ground_at(self, start: np.ndarray, track: Track, frame: int) -> np.ndarray:
        """The world ground frame at `frame` of a cycle starting at `start`, on `track`."""
        xy, turned, oriented = track
        x, y = np.asarray(xy).tolist()  # (Python floats: the same sums, fewer numpy calls)
        angle = self._theta_rows[frame] + turned + oriented
        c, s = math.cos(angle), math.sin(angle)  # ``ground_matrices`` of one frame
        local = np.array([[c, -s, 0.0, x], [s, c, 0.0, y], *_UPRIGHT_ROWS])
        return start @ self.ground_inv[0] @ local

    def grounds_at(self, start: np.ndarray, tracks: Track, frame) -> np.ndarray:
        """(K, 4, 4) ``ground_at`` on K tracks (``advance_many``'s) or K frames at once."""
        xy, turned, oriented = tracks
        local = ground_matrices(np.asarray(xy), np.asarray(self.theta[frame] + turned + oriented))
        return start @ self.ground_inv[0] @ local


def _bone_index(bones) -> slice | np.ndarray:
    """Bone indices as a slice when they run in a row (indexing then takes a view), else as an
    index array."""
    bones = np.asarray(bones, dtype=int)
    if len(bones) and np.array_equal(bones, np.arange(bones[0], bones[0] + len(bones))):
        return slice(int(bones[0]), int(bones[0]) + len(bones))
    return bones


def travel_rates(xy: np.ndarray, slow: float) -> tuple[float, float]:
    """(turn rad, speed change m/frame) the worst from one frame to the next of a path (T, 2)
    of positions a frame apart: its direction of travel's turn where it moves faster than
    `slow` (m per frame) on both frames, its speed's change anywhere."""
    # (np.diff's and max's own operations, without their wrappers: a join's ease measures a
    # few frames at a time, several times a cycle)
    v = xy[1:] - xy[:-1]
    speed = np.hypot(v[:, 0], v[:, 1])
    heading = steady_arctan2(v[:, 1], v[:, 0])
    turn = np.abs(turn_angle(heading[1:] - heading[:-1]))
    moving = (speed[1:] > slow) & (speed[:-1] > slow)
    most = np.maximum.reduce
    return float(most(turn[moving], initial=0.0)), float(
        most(np.abs(speed[1:] - speed[:-1]), initial=0.0)
    )


def join_rates(xy: np.ndarray, ends, slow: float) -> np.ndarray:
    """(J, 2) the travel's worst turn (rad) and speed change (m per frame) from one frame to the
    next around each join of a chain whose floor positions are `xy` (T, 2) and whose cycles
    end on the frames `ends` (K,), from the middle of the cycle before to the middle of the one
    after (``travel_rates``)."""
    ends = np.asarray(ends, dtype=int)
    middles = (np.concatenate([[0], ends[:-1]]) + ends) // 2
    return np.array([travel_rates(xy[a : b + 1], slow) for a, b in pairwise(middles)]).reshape(
        -1, 2
    )


def eased_track(
    track: np.ndarray,
    join: int,
    first: int,
    windows,
    limits: tuple[float, float],
    slow: float,
    force: bool = False,
) -> tuple[np.ndarray, tuple[int, int]]:
    """A path (T, 2) through the join of two cycles' positions `track` (T, 2, a frame apart,
    the join at index `join`) eased over the first of `windows` ((before, after) frame counts
    either side of the join) that keeps its travel within `limits` (``travel_rates``) on the
    frames from one before the window to one after it, and that window; where none does, the
    one that comes nearest. From one frame before the window to the window's end, the path is
    the cubic leaving the track's position and velocity there for those at the window's end;
    no frame before `first` moves. ``(track, (0, 0))`` when the track keeps within the limits
    around the join already (unless `force`)."""
    around = track[max(join - 2, 0) : join + 3]
    if not force and all(r <= lim + 1e-12 for r, lim in zip(travel_rates(around, slow), limits)):
        return track, (0, 0)
    best = (np.inf, track, (0, 0))
    for before, after in windows:
        s, e = join - before, join + after
        if s < max(first, 1) or e + 1 >= len(track) or e - s < 2:
            continue
        span = e - s
        m0, m1 = (track[s] - track[s - 1]) * span, (track[e + 1] - track[e]) * span
        h00, h10, h01, h11 = _hermite(span)
        path = track.copy()
        path[s : e + 1] = h00 * track[s] + h10 * m0 + h01 * track[e] + h11 * m1
        rates = travel_rates(path[s - 1 : e + 2], slow)
        excess = max(r / max(lim, 1e-12) for r, lim in zip(rates, limits))
        if excess <= 1.0:
            return path, (before, after)
        if excess < best[0]:
            best = (excess, path, (before, after))
    return best[1], best[2]


@lru_cache(maxsize=256)
def _hermite(span: int) -> tuple[np.ndarray, ...]:
    """The cubic Hermite basis (h00, h10, h01, h11), each (span + 1, 1), over a window of
    `span` frames (``eased_track``): the same for every window as long (kept, read-only)."""
    basis = hermite_basis((np.arange(span + 1) / span)[:, None])
    for h in basis:
        h.setflags(write=False)
    return basis


def heading_closure(c: Controller, settings: ChainSettings = ChainSettings()) -> float:
    """The turn added to every chained cycle of `c` to undo the capture's own heading change:
    its drift, none for a turning clip (``is_turning``)."""
    if not settings.close_heading or is_turning(c):
        return 0.0
    return -own_heading_change(c)


def own_heading_change(c: Controller) -> float:
    """The cycle's own heading change (rad, + = left), first frame to last."""
    theta = c.trajectory.theta
    return float(theta[-1] - theta[0])


def is_turning(c: Controller) -> bool:
    """A turning controller: its cycle turns by more than a walker's drift (``DRIFT_LIMIT``),
    so chaining it walks the curve it was captured on instead of turning it out, which would
    deform every cycle by its whole turn (the legs out of reach, the feet in the air)."""
    return abs(own_heading_change(c)) > DRIFT_LIMIT


def join_frames(c: Controller, settings: ChainSettings) -> int:
    return max(1, round(settings.join_blend * c.clip.fps))


def _end_pose(c: Controller, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(each bone's local rotation (B, 3, 3), the hips' residual G^-1 H (4, 4)) at `frame`."""
    hips = c.clip.skeleton.index(c.analysis.bone_map["hips"])
    _, rotation, _ = decompose(basis_matrices(c.clip)[frame : frame + 1])
    return rotation[0], c.ground_inverse[frame] @ c.world[frame, hips]


@lru_cache(maxsize=256)
def _join_windows(before: int, after: int) -> tuple:
    """The windows (before, after) frame counts either side of a join ``eased_track`` tries,
    shortest first, taking at most `before` and `after` frames: the same for every join with
    as many frames left (kept)."""
    windows = [(min(w // 2, before), w - min(w // 2, before)) for w in range(4, before + after)]
    return tuple((a, b) for a, b in windows if b <= after)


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
    join_residual = end_residual @ affine_inverse(residual[0])
    below_hips = [b for b in range(count) if b == hips or sk.is_ancestor(hips, b)]
    # a foot hanging from another bone than its shin rides on the eased shin as captured
    hung = [(ch.shin, ch.foot) for ch in c.chains if not sk.is_ancestor(ch.shin, ch.foot)]
    below_feet = [b for b in range(count) if any(sk.is_ancestor(f, b) for _, f in hung)]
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
        for shin, foot in hung:
            world[foot] = world[shin] @ affine_inverse(c.world[i, shin]) @ c.world[i, foot]
        for b in below_feet:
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
    # the current cycle's first frames eased from the last's end (none in the first cycle)
    eased: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4, 4)))
    deltas: list = field(default_factory=list)  # this cycle's D of the frames produced so far
    carried: dict = field(default_factory=dict)  # side -> the plant carried across the join
    legs: tuple | None = None  # ((cycle, version), its ``LegSolve``): the legs solved ahead
    version: int = 0  # parameters set so far: the legs solved ahead hold until the next set
    previous: np.ndarray | None = None  # (N, 2) the last cycle's ground positions (lean)
    nudge: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) this cycle's
    # body offsets easing its joins' travel (``reset`` sizes them to the cycle)
    joined: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) of those,
    # the ones easing its start's join
    hips: list = field(default_factory=list)  # the hips' floor positions of the last 2 frames
    windows: list = field(default_factory=list)  # per eased join: (its frame, before, after)
    produced: int = 0  # frames produced (planned, with a lookahead) so far


def _copied(st: StreamState) -> StreamState:
    """A copy of a stream's state whose containers a stream changes in place are its own."""
    return replace(
        st,
        plants=dict(st.plants),
        deltas=list(st.deltas),
        carried=dict(st.carried),
        nudge=st.nudge.copy(),
        joined=st.joined.copy(),
        hips=list(st.hips),
        windows=list(st.windows),
    )


@dataclass(frozen=True)
class Moment:
    """What the stream's predictions read of its state (``StreamState``'s fields of the same
    names) as it was on one frame: ``StreamingController.shown``, and a solve of the legs
    staged over later frames."""

    start: np.ndarray
    track: Track
    frame: int
    cycle: int
    ramp: tuple
    parameters: np.ndarray
    controller: int
    deltas: tuple  # the cycle's D of its frames up to `frame`

    @classmethod
    def of(cls, st: StreamState) -> Moment:
        return cls(
            st.start,
            st.track,
            st.frame,
            st.cycle,
            st.ramp,
            st.parameters,
            st.controller,
            tuple(st.deltas),
        )


class LegSolve:
    """One solve of a cycle's legs as stages (``StreamingController._leg_stages``), run a few
    at a time (``advance``) or all that are left (``result``)."""

    def __init__(self, stages: Generator[None, None, tuple], deadline: int):
        self.stages = stages
        self.deadline = deadline  # the produced frame that first needs it
        self.done = 0  # stages run
        self.value: tuple | None = None  # ({side: (world, shortfall)}, body D) once solved

    def advance(self) -> None:
        try:
            next(self.stages)
            self.done += 1
        except StopIteration as finished:
            self.value = finished.value

    def result(self) -> tuple:
        while self.value is None:
            self.advance()
        return self.value


@dataclass(frozen=True)
class _Planned:
    """A frame planned ahead of its output: everything but its legs (and its lean's bank)."""

    plan: CyclePlan
    frame: int
    cycle: int
    ground: np.ndarray
    delta: np.ndarray  # the frame's D, its join's travel eased
    body: np.ndarray  # (B, 4, 4) the body it carries
    legs: LegSolve
    moment: Moment


class StreamingController:
    """Chained cycles produced one frame at a time (see the module doc): of one controller, or
    of `followers` too (controllers of the same skeleton; ``choose`` picks each cycle's).

    With a `lookahead` of L frames, the streamer plans L frames ahead of the one it gives:
    each solve of the legs (whole-cycle, when the parameters are set and when a cycle starts)
    begins when its frame is planned and runs a few stages a step (``_solve_ahead``), so no
    step is slow; parameters set and controllers chosen act on the frames not yet planned (L
    frames later than without one), or after the frame given to ``set_parameters``. Frames
    with the same inputs at the same frames are the same, with or without a lookahead."""

    def __init__(
        self,
        controller: Controller,
        settings: ChainSettings = ChainSettings(),
        followers: Sequence[Controller] = (),
        lookahead: int = 0,
    ):
        if lookahead < 0:
            raise ValueError("a lookahead is a number of frames, 0 or more")
        self.controllers = (controller, *followers)
        self.settings = settings
        self.lookahead = lookahead
        self.plans = [CyclePlan.of(c, settings) for c in self.controllers]
        self._joins: dict[tuple[int, int], np.ndarray] = {}  # (from, to) -> eased first frames
        # what a controller's cycles carry, per its eased first frames (``_per_eased``): the
        # legs (``_carried_legs``) and the bones (``_bodies``)
        self._carried: dict[tuple, tuple] = {}
        self._carried_bodies: dict[tuple, tuple] = {}
        self._stage_costs: dict[int, float] = {}  # a solve's stage k -> its CPU time, averaged
        self._stage_count: int | None = None  # the stages of a solve: the most one took
        self._deltas_made: tuple | None = None  # the last ``_cycle_deltas``: what of, and they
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
            nudge=np.zeros((p.frame_count, 2)),
            joined=np.zeros((p.frame_count, 2)),
        )
        self._ahead: deque[_Planned] = deque()  # frames planned, not yet given
        self._queued: list = []  # (after, values, at_once) parameters set for later frames
        self._chosen: tuple | None = None  # (controller, parameters) chosen on the next frame
        self._given = 0  # frames given so far
        self.waited = 0  # frames given whose legs were not solved yet: their step solved them
        self.shown: Moment | None = None  # the state as it was on the last frame given

    def snapshot(self) -> tuple:
        """Where the stream is, between two frames with none planned ahead and no parameters
        queued, for ``restore``: a chain whose first cycles are another's goes on from there."""
        if self._ahead or self._queued or self._chosen:
            raise ValueError("a snapshot is taken with no frame planned ahead")
        return (_copied(self.state), self._given, self.waited, self.shown)

    def restore(self, snapshot: tuple) -> None:
        """Back to where ``snapshot`` was taken (the snapshot stays as it is, to restore again)."""
        state, self._given, self.waited, self.shown = snapshot
        self.state = _copied(state)
        self.plan = self.plans[state.controller]
        self._ahead.clear()
        self._queued = []
        self._chosen = None

    @property
    def stage_costs(self) -> list[float]:
        """A solve's stages' CPU times (s), averaged over the solves spread so far."""
        return [self._stage_costs[k] for k in sorted(self._stage_costs)]

    @property
    def planned(self) -> int:
        """The index of the last frame planned, counted from the first (-1 before it); the
        last given without a lookahead."""
        return self.state.produced - 1

    def choose(self, controller: int, parameters=None, next_frame: bool = False) -> None:
        """The controller (an index into the streamer's) the next cycle is taken from, and its
        parameters (stretch, turn, orientation) when known. Chosen before the current cycle's
        last frames, a join whose travel turns or changes speed too fast eases from before the
        join (``eased_track``), the next cycle predicted with `parameters` (default: those in
        effect). With `next_frame`, the choice is made once the next frame is planned, before
        its legs are solved: a chain that knows its sequence chooses the cycle after the next
        one so, and solves each cycle's legs once (``chained_cycles``, without a lookahead:
        with one, the next frame planned is `lookahead` frames past the one given)."""
        if not 0 <= controller < len(self.plans):
            raise ValueError("no controller %d among %d" % (controller, len(self.plans)))
        if next_frame:
            self._chosen = (controller, parameters)
            return
        st = self.state
        if controller == st.next_controller and parameters is None:
            return
        st.next_controller = controller
        if st.frame < 0:
            return
        # the offsets planned for the join ahead (if any) give way to this choice's
        st.nudge[st.frame + 1 :] = st.joined[st.frame + 1 :]
        if st.windows and st.windows[-1][0] >= st.produced:
            st.windows.pop()
        self._ease_before_join(parameters)
        st.version += 1  # the legs solved ahead are solved again with the new offsets

    def _limits(self, before: int, after: int) -> tuple[float, float]:
        a, b = self.plans[before].rates, self.plans[after].rates
        return JOIN_RATE * max(a[0], b[0]), JOIN_RATE * max(a[1], b[1])

    def _hips_ahead(self, deltas: np.ndarray | None = None) -> np.ndarray:
        """(N, 2) the hips' floor positions of this cycle's frames without offsets: the frames
        produced as they were, the rest predicted with the parameters scheduled (their
        ``_cycle_deltas``, when the caller has them)."""
        st = self.state
        hips = self._bodies(st.controller, st.eased if st.cycle > 0 else None)[:, self.plan.hips]
        return ((self._cycle_deltas() if deltas is None else deltas) @ hips)[:, :2, 3]

    def _bodies(self, controller: int, eased: np.ndarray | None) -> np.ndarray:
        """(N, B, 4, 4) the bones a cycle of `controller` carries, its first frames `eased`
        from the cycle before's end (None: the first cycle's, as captured): made once per
        controller and eased frames (kept: never written)."""

        def made() -> np.ndarray:
            p = self.plans[controller]
            if eased is None:
                return p.world
            bodies = p.world.copy()
            bodies[: len(eased)] = eased[: p.frame_count]
            bodies.setflags(write=False)
            return bodies

        return self._per_eased(self._carried_bodies, controller, eased, made)

    @staticmethod
    def _per_eased(cache: dict, controller: int, eased: np.ndarray | None, make):
        """``make()`` kept in `cache` per controller and eased first frames (None, or arrays
        ``_joined`` keeps), by the frames' identity: an id is unique only while its array lives,
        so the frames are kept too and checked."""
        key = (controller, id(eased))
        kept = cache.get(key)
        if kept is None or kept[0] is not eased:
            kept = cache[key] = (eased, make())
        return kept[1]

    def _ease_before_join(self, parameters=None) -> None:
        """The offsets of this cycle's last frames easing the travel into the next cycle, that
        cycle predicted with `parameters` (default: those scheduled)."""
        p, st = self.plan, self.state
        q = self.plans[st.next_controller]
        deltas = self._cycle_deltas()
        raw = self._hips_ahead(deltas)
        left = p.last - st.frame  # frames ahead in this cycle
        end = deltas[-1] @ p.ground[p.last]
        if parameters is None:
            schedule = self._schedule(left + q.last)[left:]
        else:
            schedule = np.full((q.last, 3), np.asarray(parameters, dtype=float))
        after = q.deltas_ahead(end, (q.start_xy, 0.0, 0.0), 1, schedule)
        body = self._bodies(st.next_controller, self._joined(st.controller, st.next_controller))
        track = np.concatenate([raw + st.nudge, (after @ body[1:, q.hips])[:, :2, 3]])
        windows = _join_windows(left - 1, q.last - 2)
        limits = self._limits(st.controller, st.next_controller)
        path, (before, later) = eased_track(track, p.last, st.frame + 1, windows, limits, p.slow)
        if before:
            st.nudge += (path - track)[: p.frame_count]
            st.windows.append((st.produced - 1 + left, before, later))

    def _ease_after_join(self, before: int) -> None:
        """This cycle's offsets easing the travel from the frames produced up to its join (the
        last of a cycle of controller `before`) into its own, with its parameters: the window
        planned before the join, or the shortest that keeps within the rates."""
        p, st = self.plan, self.state
        raw = self._hips_ahead()
        track = np.concatenate([np.array(st.hips[-2:]), raw[1:]])  # the join at index 1
        planned = [w for w in st.windows[-1:] if w[0] == st.produced - 1]
        windows = [(0, b) for b in [w[2] for w in planned] + list(range(2, p.last - 1))]
        limits = self._limits(before, st.controller)
        path, (_, later) = eased_track(track, 1, 1, windows, limits, p.slow, force=bool(planned))
        st.nudge = path[1:] - raw
        st.nudge[later + 1 :] = 0.0  # (the cubic ends on the cycle's own path)
        if later and not planned:
            st.windows.append((st.produced - 1, 0, later))
        st.joined = st.nudge.copy()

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
        self,
        stretch: float,
        turn: float,
        orientation: float,
        at_once: bool = False,
        after: int | None = None,
    ) -> None:
        """Whole-cycle stretch (m), turn and orientation (rad): reached from the next frame
        planned on over the parameter ease (`at_once` skips it, as for the very first frame),
        or from the frame after `after` (counted from the first frame, not planned yet)."""
        values = np.array([stretch, turn, orientation], dtype=float)
        if not np.all(np.isfinite(values)):
            raise ValueError("parameters must be finite")
        if after is not None and after > self.planned:
            self._queued.append((after, values, at_once))
            self._queued.sort(key=lambda q: q[0])
            return
        if after is not None and after < self.planned:
            raise ValueError(
                "frame %d is planned already (up to %d): parameters act after it"
                % (after, self.planned)
            )
        self._apply_parameters(values, at_once)

    def _apply_parameters(self, values: np.ndarray, at_once: bool) -> None:
        st = self.state
        frames = 0 if at_once else self.plan.ease_frames
        st.ramp = (st.parameters.copy(), values, frames)
        st.version += 1
        if frames == 0:
            st.parameters = values

    def _ease_parameters(self) -> None:
        st = self.state
        start, goal, left = st.ramp
        if left > 0:
            total = max(1, self.plan.ease_frames)
            # (on Python floats: the same operations as on the arrays, a few numpy calls fewer)
            eased = [
                g + (a - g) * (left - 1) / total for a, g in zip(start.tolist(), goal.tolist())
            ]
            st.parameters = np.array(eased)
            st.ramp = (start, goal, left - 1)

    def _schedule(self, count: int, st: StreamState | Moment | None = None) -> np.ndarray:
        """(count, 3) the parameters in effect over the next `count` frames: the ramp under way
        (``_ease_parameters``), then its goal; of the state now or of a ``Moment``."""
        st = self.state if st is None else st
        start, goal, left = st.ramp
        if left <= 0:
            return np.full((count, 3), st.parameters)  # (np.tile's wrappers cost more)
        ahead = np.maximum(left - np.arange(1, count + 1), 0)[:, None]
        return goal + (start - goal) * ahead / max(1, self.plans[st.controller].ease_frames)

    def predicted_delta(self, target: float, st: StreamState | Moment | None = None) -> np.ndarray:
        """D at a future frame of this cycle, or of the next (target >= n - 1), with the
        parameters scheduled until then (``_schedule``); from the state now or a ``Moment``."""
        st = self.state if st is None else st
        p = self.plans[st.controller]
        m, ahead = p.last, int(target) - st.frame
        if target <= m:
            return p.deltas_ahead(st.start, st.track, st.frame + 1, self._schedule(ahead, st))[-1]
        schedule = self._schedule(ahead, st)
        here = m - st.frame  # frames left in this cycle
        if here > 0:
            end = p.deltas_ahead(st.start, st.track, st.frame + 1, schedule[:here])[-1]
            start = end @ p.ground[m]
        else:
            start = p.ground_at(st.start, st.track, m)
        t = int(target - m)
        delta = p.deltas_ahead(start, (p.start_xy, 0.0, 0.0), 1, schedule[here : here + t])[-1]
        # the next cycle's delta acts on its own frames; ours are one cycle ahead of them
        return delta @ p.ground[0] @ p.ground_inv[m]

    def _start_next_cycle(self) -> None:
        p, st = self.plan, self.state
        q = self.plans[st.next_controller]
        end = p.ground_at(st.start, st.track, p.last)
        for ch in p.chains:
            if st.plants[ch.side] is not None:  # F G^-1: the plant carries across the join
                last, first = p.feet_world[ch.side][p.last], q.first_feet_inverse[ch.side]
                st.plants[ch.side] = st.plants[ch.side] @ last @ first
        if q.lean:  # (what the lean's bank reads of the cycle before)
            st.previous = (np.array(st.deltas) @ p.ground)[:, :2, 3]
        st.eased = self._joined(st.controller, st.next_controller)
        before = st.controller
        self.plan, st.controller = q, st.next_controller
        st.start, st.cycle, st.frame = end, st.cycle + 1, 0
        st.track = (q.start_xy.copy(), 0.0, 0.0)
        st.deltas = [q.ground_at(st.start, st.track, 0) @ q.ground_inv[0]]  # the shared join
        for ch in q.chains:
            if q.feet[ch.side].contact[0] == 0 and p.feet[ch.side].contact[p.last] < 0:
                # a touch-down on the join itself: the plant is the join's D, not the last
                # one carried again (whose error against the cycle's own move would add up
                # at every join: a turning cycle's feet float within a few cycles)
                st.plants[ch.side] = st.deltas[0]
        st.carried = dict(st.plants)
        self._ease_after_join(before)

    def step(self) -> FramePose:
        """The next frame (the first call gives frame 0 of cycle 0)."""
        began = perf_counter()
        while self.planned < self._given + self.lookahead:
            self._ahead.append(self._plan_frame())
        planned = self._ahead.popleft()
        pose = self._pose(planned)
        self._given += 1
        self.shown = planned.moment
        if self._ahead:
            self._solve_ahead(began)
        return pose

    def steps(self, count: int) -> list[FramePose]:
        """The next `count` frames, the ones ``step`` gives one at a time: where nothing can
        change the rest of a cycle on the way (its legs solved for it, no lookahead, no
        parameters queued or easing in), made in one go (``_rest_of_cycle``)."""
        out: list[FramePose] = []
        while len(out) < count:
            p, st = self.plan, self.state
            left = min(count - len(out), p.last - st.frame)
            batch = (
                left > 1
                and not self.lookahead
                and not self._queued
                and st.ramp[2] <= 0
                and self._chosen is None
                and st.legs is not None
                and st.legs[0] == (st.cycle, st.version)
            )
            out.extend(self._rest_of_cycle(left) if batch else [self.step()])
        return out

    def _rest_of_cycle(self, count: int) -> list[FramePose]:
        """`count` more frames of the current cycle (up to its last), on the legs' solve in
        force: ``_plan_frame`` and ``_pose`` over them at once, the track's sums made in the
        same order, frame after frame (``np.add.accumulate``), so they are ``step``'s frames."""
        p, st = self.plan, self.state
        frames = np.arange(st.frame + 1, st.frame + count + 1)
        rows, steps = slice(st.frame + 1, st.frame + count + 1), slice(st.frame, st.frame + count)
        xy, turned, oriented = st.track
        s, phi, psi = st.parameters
        phi = phi + p.closure
        angles = np.add.accumulate(np.concatenate([[turned], phi * p.shares[steps]]))[1:]
        v = _rotate(p.steps[steps] + s * p.push[steps], angles)
        xys = np.add.accumulate(np.concatenate([np.asarray(xy)[None], v]), axis=0)[1:]
        orients = np.add.accumulate(np.concatenate([[oriented], np.full(count, psi / p.last)]))[1:]
        st.track = (xys[-1], angles[-1], orients[-1])
        st.frame = int(frames[-1])
        grounds = p.grounds_at(st.start, (xys, angles, orients), rows)
        deltas = grounds @ p.ground_inv[rows]
        st.deltas.extend(deltas)
        nudged = deltas.copy()
        nudged[:, :2, 3] += st.nudge[rows]
        for chain in p.chains:  # the last touch-down's D is the plant (or a contact's, with none)
            contact = p.feet[chain.side].contact[frames]
            down = np.flatnonzero(contact == frames)
            if st.plants[chain.side] is None:
                down = np.union1d(np.flatnonzero(contact >= 0)[:1], down)
            if len(down):
                st.plants[chain.side] = nudged[down[-1]]
        bodies = self._bodies(st.controller, st.eased if st.cycle > 0 else None)[rows]
        st.hips = list((nudged[-2:] @ bodies[-2:, p.hips])[:, :2, 3])  # (count > 1: ``steps``)
        st.produced += count
        assert st.legs is not None  # (``steps`` batches a cycle's frames once its legs' solve is)
        legs = st.legs[1]
        self.waited += legs.value is None
        solved, banked = legs.result()
        carrier = banked[rows] if p.lean else nudged
        # the body's bones carried, the legs' as solved (every chain's: ``_solve_stages``)
        world = np.empty(bodies.shape)
        body = p.body_bones
        world[:, body] = carrier[:, None] @ bodies[:, body]
        if not p.moves_all:
            world[:, body] = np.where(p.moved[body, None, None], world[:, body], bodies[:, body])
        objects = carrier @ p.object_matrix[frames] if p.carry_object else p.object_matrix[frames]
        shortfall = np.zeros((count, 2))
        for k, (chain, bones) in enumerate(zip(p.chains, p.leg_bones)):
            legs_world, short = solved[chain.side]
            world[:, bones] = legs_world[rows]
            shortfall[:, k] = short[rows]
        carry_riders(world, bodies, p.riders)
        self._given += count
        self.shown = Moment.of(st)
        cycle = st.cycle  # (the arrays' rows as they iterate: the views world[k] ... are)
        return [
            FramePose(w, o, f, g, cycle, i)
            for w, o, f, g, i in zip(world, objects, shortfall, grounds, frames.tolist())
        ]

    def _plan_frame(self) -> _Planned:
        """Everything of the next frame but its legs, whose solve it starts when the cycle
        or its parameters are new."""
        st = self.state
        while self._queued and self._queued[0][0] < st.produced:
            _, values, at_once = self._queued.pop(0)
            self._apply_parameters(values, at_once)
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
        if i == 0:
            st.carried = dict(st.plants)
            st.deltas = []
        st.deltas.append(delta)
        delta = delta.copy()
        delta[:2, 3] += st.nudge[i]  # a join's travel eased (``eased_track``)
        for chain in p.chains:
            foot = p.feet[chain.side]
            if foot.contact[i] == i or (foot.contact[i] >= 0 and st.plants[chain.side] is None):
                st.plants[chain.side] = delta  # touch-down: the plant is this frame's D
        moment = Moment.of(st)
        body = st.eased[i] if st.cycle > 0 and i < len(st.eased) else p.world[i]
        hips = delta @ body[p.hips] if i > 0 or st.cycle == 0 else None
        if hips is not None:  # (unbanked: the travel ``eased_track`` eases)
            st.hips = [*st.hips[-1:], hips[:2, 3].copy()]
        st.produced += 1
        if self._chosen is not None:  # (``choose`` with `next_frame`: as if right after it)
            chosen, self._chosen = self._chosen, None
            self.choose(*chosen)
        key = (st.cycle, st.version)
        if st.legs is None or st.legs[0] != key:
            # solved over the whole cycle, it holds until the parameters are set again or
            # the cycle ends
            st.legs = (key, LegSolve(self._leg_stages(moment), st.produced - 1))
        return _Planned(p, i, st.cycle, ground, delta, body, st.legs[1], moment)

    def _pose(self, planned: _Planned) -> FramePose:
        """A planned frame with its legs (solved now, if they are not yet)."""
        p, i = planned.plan, planned.frame
        self.waited += planned.legs.value is None
        solved, banked = planned.legs.result()
        carrier = banked[i] if p.lean else planned.delta  # the body's: banked into the turn
        body = planned.body
        world = carrier @ body  # (a frame's legs, too: fewer calls than the body's bones alone)
        if not p.moves_all:
            world = np.where(p.moved[:, None, None], world, body)
        obj = carrier @ p.object_matrix[i] if p.carry_object else p.object_matrix[i]
        shortfall = np.zeros(2)
        for k, (chain, bones) in enumerate(zip(p.chains, p.leg_bones)):
            legs_world, short = solved[chain.side]
            world[bones] = legs_world[i]
            shortfall[k] = short[i]
        carry_riders(world, body, p.riders)
        return FramePose(
            world=world,
            object_matrix=obj,
            shortfall=shortfall,
            ground=planned.ground,
            cycle=planned.cycle,
            frame=i,
        )

    def _solve_ahead(self, began: float) -> None:
        """Stages of the solves the frames planned ahead need, the soonest needed first, each
        stage's cost its CPU time averaged over the solves before: at least this step's even
        share of the time left up to each solve's frame (one stage past ``STAGE_BUDGET`` at
        most), more while the step stays within the budget, and whatever the later steps
        could not do in ``STAGE_LATER`` each (all of a solve whose frame is the next one
        given). A step whose own work went past the budget (a cycle's start) runs only that
        last part, its share going to the steps after it."""
        solves = list({id(f.legs): f.legs for f in self._ahead if f.legs.value is None}.values())
        if not solves:
            return
        costs = self._stage_costs
        count = self._stage_count or STAGES_GUESS
        share = owed = left = 0.0
        for solve in solves:  # the time left up to each solve, over the steps before its frame
            stages = range(solve.done, max(count, solve.done + 1))
            left += sum(costs.get(k, STAGE_GUESS) for k in stages)
            steps = max(1, self._steps_before(solve))
            share = max(share, left / steps)
            owed = max(owed, left - (steps - 1) * STAGE_LATER)
        spent = 0.0
        cpu = thread_time()  # (a step descheduled mid-stage is not its cost)
        for solve in solves:
            while solve.value is None:
                cost = costs.get(solve.done, STAGE_GUESS)
                t = perf_counter()
                elapsed = t - began
                if not (
                    spent < owed
                    or self._steps_before(solve) <= 1
                    or elapsed + cost <= STAGE_BUDGET
                    or (elapsed <= STAGE_BUDGET and spent < share)
                ):
                    return
                stage = solve.done
                solve.advance()
                spent += perf_counter() - t
                now = thread_time()  # one clock read a stage: its end is the next one's start
                took, cpu = now - cpu, now
                costs[stage] = 0.5 * (costs.get(stage, took) + took)
                if solve.value is not None:  # (the most a solve took: some skip a stage)
                    self._stage_count = max(self._stage_count or 0, solve.done + 1)

    def cycle_legs(self) -> dict:
        """The current cycle's legs as solved, side -> (world (N, k, 4, 4) of the chain's bones
        over the cycle's frames, shortfall (N,)): what its frames' legs are (solved now, if
        they are not yet)."""
        assert self.state.legs is not None  # (a cycle's first frame planned starts its solve)
        return self.state.legs[1].result()[0]

    def _steps_before(self, solve: LegSolve) -> int:
        """The steps left to run a solve's stages in: this one and those before its frame's."""
        return solve.deadline - self._given + 1

    def _cycle_deltas(self, st: StreamState | Moment | None = None) -> np.ndarray:
        """(N, 4, 4) this cycle's D: the frames produced so far as they were, the rest predicted
        with the parameters scheduled (``_schedule``); of the state now or a ``Moment``."""
        st = self.state if st is None else st
        # what they are made of (a stream replaces these, never changes them in place): the
        # same objects, the same D (a cycle's legs' solve reads those its join's ease made)
        made_of = (st.controller, st.frame, st.start, st.track, st.ramp, st.parameters, *st.deltas)
        of, last = self._deltas_made or ((), None)
        if last is not None and len(of) == len(made_of) and all(map(op.is_, of, made_of)):
            return last.copy()  # (a copy: the caller may change it)
        p = self.plans[st.controller]
        ahead = p.last - st.frame
        if ahead <= 0:
            deltas = np.array(st.deltas)
        else:
            predicted = p.deltas_ahead(st.start, st.track, st.frame + 1, self._schedule(ahead, st))
            deltas = np.concatenate([np.array(st.deltas), predicted])
        self._deltas_made = (made_of, deltas.copy())
        return deltas

    def _leg_stages(self, at: Moment) -> Generator[None, None, tuple]:
        """The solve of this cycle's legs as stages (``LegSolve``), returning side -> (world
        (N, k, 4, 4), shortfall (N,)), solved over the whole cycle as the batch controller
        does (``legs.enforce_leg``: in each frame's body frame, the heel roll rate-limited, a
        departing leg easing its release correction out), with the plants the stream keeps;
        and the body's deltas (N, 4, 4), banked into the turn with a lean. The frames ahead
        are predicted with the parameters scheduled at `at` (the ramp under way included).
        What it reads of the streamer's state it takes now: its stages run on later frames."""
        p, st = self.plan, self.state
        nudge = st.nudge.copy()
        carried_plants = dict(st.carried)  # the plants in force before this cycle's contacts
        carried, paired = self._carried_legs()
        previous = st.previous
        return self._solve_stages(p, at, nudge, carried_plants, carried, paired, previous)

    def _solve_stages(
        self, p: CyclePlan, at: Moment, nudge, carried_plants, carried, paired, previous
    ) -> Generator[None, None, tuple]:
        """``_leg_stages`` from what it took of the state."""
        deltas = self._cycle_deltas(at)
        deltas[:, :2, 3] += nudge  # a join's travel eased (``eased_track``)
        n, count = p.frame_count, len(p.chains)
        if p.aimed:
            yield
        predicted = [self.predicted_delta(t, at)[None] for t in p.aimed]
        yield
        # one bank of D for both chains: the cycle's, each chain's carried plant, those aimed at
        plants = [carried_plants.get(chain.side) for chain in p.chains]
        rows, weights = p.plant_rows(at.cycle == 0, tuple(q is not None for q in plants))
        bank = np.concatenate(
            [deltas] + [_EYE4 if q is None else q[None] for q in plants] + predicted
        )
        # every frame aiming at the same contact of the next cycle shares its plant
        planted = bank[rows].reshape(count, n, 4, 4)
        feet = [  # (plants, balls, weight) per chain
            (planted[k], p.balls[chain.side], weights[k]) for k, chain in enumerate(p.chains)
        ]
        yield
        if p.lean:
            after = self._next_cycle_xy(at)
            yield
            carrier = yield from self._banked(p, deltas, feet, previous, after)
        else:
            carrier = deltas
        # each plant in its frame's body frame, both chains' at once
        body_plants = similarity_inverse(carrier)[None] @ planted @ p.feet_worlds
        yield
        if paired is not None:
            # both legs in one call, their frames one after the other
            solved = yield from solve_leg_stages(
                p.chains[0],
                paired,
                body_plants.reshape(count * n, 4, 4),
                weights.reshape(-1),
                p.paired_timing,
            )
            world = solved.world
            assert world is not None  # solved on the chain's bones, it has them
            solved_legs = [world.reshape(count, n, *world.shape[1:])]  # (chain, frame, bone)
            shortfalls = solved.shortfall.reshape(count, n)
        else:
            solved_legs, shortfalls = [], []
            for k, (chain, bones) in enumerate(zip(p.chains, carried)):
                one = yield from solve_leg_stages(
                    chain, bones, body_plants[k], weights[k], p.timing[chain.side]
                )
                solved_legs.append(one.world)
                shortfalls.append(one.shortfall)
        yield
        # (both chains' bones carried in one product when they were solved in one call)
        worlds = [carrier[:, None] @ world for world in solved_legs]
        if paired is not None:
            worlds = list(worlds[0])
        out = {chain.side: (worlds[k], shortfalls[k]) for k, chain in enumerate(p.chains)}
        return out, carrier

    def _carried_legs(self) -> tuple[list, CarriedLeg | None]:
        """The legs' bones as this cycle carries them (its first frames eased from the last
        cycle's end), each a ``CarriedLeg``, or both side by side for one IK call (the legs
        then as bones): the same for every solve of a cycle of one controller after one of
        another (its eased first frames, ``_joined``, kept on the streamer), so made once."""
        p, st = self.plan, self.state
        eased = st.eased if st.cycle > 0 else None

        def made() -> tuple[list, CarriedLeg | None]:
            bodies = self._bodies(st.controller, eased)
            legs = [bodies[:, list(chain.bones)] for chain in p.chains]
            if p.paired_timing is not None:
                return legs, CarriedLeg.of(p.chains[0], np.concatenate(legs))
            return [CarriedLeg.of(chain, bones) for chain, bones in zip(p.chains, legs)], None

        return self._per_eased(self._carried, st.controller, eased, made)

    def _banked(
        self, p: CyclePlan, deltas: np.ndarray, feet: list, before, after
    ) -> Generator[None, None, np.ndarray]:
        """A cycle's deltas banked into the turn (``lean``), the cycle `before` as it was
        produced (None before the first: the same cycle for a gait cycle, rest for a step) and
        the next one `after` predicted with the parameters scheduled: stages
        (``lean.banked_stages``)."""
        grounds = deltas @ p.ground
        here = grounds[:, :2, 3]
        if before is None:
            theta = steady_arctan2(grounds[:, 1, 0], grounds[:, 0, 0])
            before = cycle_neighbours(here, np.unwrap(theta), p.continues)[0]
        span = p.last / p.fps
        return (yield from banked_stages(p.lean, deltas, here, before, after, span, p.floor, feet))

    def _next_cycle_xy(self, st: StreamState | Moment | None = None) -> np.ndarray:
        """(N, 2) the next cycle's ground positions, predicted with the parameters scheduled;
        from the state now or a ``Moment``."""
        st = self.state if st is None else st
        p = self.plans[st.controller]
        here = p.last - st.frame  # frames left in this cycle
        schedule = self._schedule(here + p.last, st)
        if here > 0:
            ahead = p.deltas_ahead(st.start, st.track, st.frame + 1, schedule[:here])
            end = ahead[-1] @ p.ground[p.last]
        else:
            end = p.ground_at(st.start, st.track, p.last)
        nxt = p.deltas_ahead(end, (p.start_xy, 0.0, 0.0), 1, schedule[here:]) @ p.ground[1:]
        return np.concatenate([end[None, :2, 3], nxt[:, :2, 3]])

    def run(self, schedule, start_ground: np.ndarray | None = None) -> list[FramePose]:
        """Frames for whole cycles: `schedule` is a list of (stretch, turn, orientation), one per
        cycle, each set on the cycle's first frame (frame 0 of cycle 0 is included), the first
        cycle starting at `start_ground` (default: the clip's, as ``reset``)."""
        self.reset(start_ground)
        last = self.plan.last
        for k, params in enumerate(schedule):  # set for their frames, whatever the lookahead
            self.set_parameters(*params, at_once=k == 0, after=k * last if k else -1)
        return [self.step() for _ in range(len(schedule) * last + 1)]


def chained_cycles(
    streamer: StreamingController,
    schedule,
    at_once: bool,
    sequence,
    start,
    first: int = 0,
    judge: Callable[[int, dict], bool] | None = None,
) -> Generator[list[FramePose], None, None]:
    """Per cycle of a chain, its frames (the first cycle's all, each later one's after the join
    it shares with the one before): one (stretch, turn, orientation) per cycle in `schedule`,
    `sequence` per cycle which of the streamer's controllers it is, the chain's first frame at
    the world ground frame `start`. `at_once` applies each cycle's parameters from its first
    frame; otherwise they are eased in. From cycle `first` > 0 the streamer goes on from where
    it is (``restore`` it to a ``snapshot`` taken after cycle first - 1 of a chain whose
    cycles up to `first` were these: each cycle's frames depend on it, the cycles before it
    and the next one's controller and parameters). The next cycle is chosen as each cycle's
    first frame is planned (``choose`` with `next_frame`), so its join eases its travel from
    before it and the cycle's legs are solved once, knowing it. With `judge`, each cycle's legs
    as solved (``StreamingController.cycle_legs``), on its first frame (a join's, after the
    first cycle), are given to ``judge(k, legs)`` before its other frames are made: a true
    answer ends the chain there, that cycle's frames not made (the bake's frames of a leg are
    its solve's)."""
    if first == 0:
        streamer.reset(start, controller=sequence[0])
    for k in range(first, len(schedule)):
        params, index = schedule[k], sequence[k]
        streamer.choose(index)
        streamer.set_parameters(*params, at_once=at_once or k == 0)
        if k + 1 < len(sequence):
            streamer.choose(sequence[k + 1], schedule[k + 1], next_frame=True)
        count = streamer.plans[index].frame_count - (k > 0)
        if judge is None:
            yield streamer.steps(count)
            continue
        head = streamer.steps(1)
        if judge(k, streamer.cycle_legs()):
            return
        yield head + streamer.steps(count - 1)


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


def join_slide(streamer: StreamingController, before: int, after: int) -> float:
    """How far (m) a planted ball slides beyond its own capture's when a cycle of the streamer's
    controller `after` follows one of `before`, both undeformed, as a chain bakes them (the
    ``F G^-1`` carry, the eased join, the legs solved per cycle): the worst over the contacts
    that last across the join or come after it. Where the two poses at the join differ too much
    for the planted foot (a forward walk touches down with the foot ahead of the hips, a walk
    back with it behind them), the carried plant is out of the leg's reach and the ball slides.
    Leaves the streamer to be reset."""
    a, b = streamer.controllers[before], streamer.controllers[after]
    streamer.reset(controller=before)
    streamer.set_parameters(0.0, 0.0, 0.0, at_once=True)
    streamer.choose(after, next_frame=True)  # as a chain chooses (``chained_cycles``)
    poses = streamer.steps(a.frame_count + b.frame_count - 1)
    world = np.array([p.world for p in poses])
    join = a.frame_count - 1
    worst = 0.0
    for chain in a.chains:
        ball = chain.toe if chain.toe >= 0 else chain.foot
        step = np.linalg.norm(np.diff(world[:, ball, :2, 3], axis=0), axis=-1)
        own = np.concatenate(
            [np.linalg.norm(np.diff(c.world[:, ball, :2, 3], axis=0), axis=-1) for c in (a, b)]
        )
        contacts = sequence_contacts(
            [(c.contacts.intervals[chain.side], c.frame_count) for c in (a, b)]
        )
        for first, last in contacts:
            if last >= join:  # steps first -> first + 1 ... last - 1 -> last
                excess = np.maximum(step[first:last] - own[first:last], 0.0).sum()
                worst = max(worst, float(excess))
    return worst
