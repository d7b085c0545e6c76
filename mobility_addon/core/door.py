"""Open a door and walk through it (paper, Figure 8): random candidate paths from the walker's
start through the handle's reach and the doorway to a goal, kept within the controller's
sharpest dark-blue radius, and the door's swing while the hand holds its handle.

The search (`DoorSearch`, `search_door`) draws the paths, walks them with the controller
(core/follow.py) and tests the walks against the scene's meshes through an `Obstacles` (the
Blender side's is blender/obstacles.py) and for the hand's reach of the handle.

Everything is in the controller's start frame (x right, y forward, metres; angles counter-
clockwise seen from above), as the curve follower's. No bpy.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from .arm import (
    ARM_ROLES,
    arm_chains,
    arm_length,
    lean_axis_angle,
    lean_trunk,
    reach_weights,
    solve_arm,
    turned_vectors,
)
from .body import body_capsules
from .controller import Controller
from .errors import MobilityError
from .follow import Gait, follow_path, sharpest_radius
from .phases import hermite_basis, smoothstep
from .planner import StepSet
from .rotations import affine_inverse, steady_arctan2, turn_angle, wrap_angle
from .stepsets import step_set
from .stream import heading_closure

REACH = 0.95  # of the arm's length: the most the grip is asked to reach from the shoulder
WIDEST = np.radians(100.0)  # the most it swings to make way for the body (the door stop)
GRAB = 0.9  # of the arm's length: the hand takes the handle this far from the (leaned) shoulder
SHOVE = np.radians(200.0)  # per second: the fastest the hand pushes the door ahead of the body
DAMPING = 3.0  # s: a released door's speed falls by a factor e every DAMPING (hinge friction)
SLIDE = 3.0  # m/s: the fastest the palm slides along the leaf toward the hinge
NEAREST = 0.25  # of the door's width: the palm pushes the leaf no nearer the hinge than this
ONTO_FACE = 0.15  # s: the palm moves from the handle onto the leaf's face over this
PALM = 0.01  # m (for a 0.9 m leg) the palm's centre keeps off the face it pushes
MARGIN = 0.03  # m (for a 0.9 m leg) the door's leaf keeps from the body's capsules
PRESS = 0.4  # s: after the grab the arm stretches from the grab's reach to REACH, pushing harder
BODY = 1.2  # m (for a 0.9 m leg): no body sphere is farther than this from a shoulder
PUSHED = 1.0 / 3.0  # of the margin: the least the leaf keeps from the body pushed and let go
# (the full margin times the grab)
OUT_OF_REACH = "the handle stays out of the hand's reach"
CLOSED = "reaching the closed door before the hand reaches its handle"
SWUNG_AWAY = "the handle leaves the hand's reach as soon as the door swings"
OUTPACED = "the body comes faster than the hand can push the door open"
LOST = "the hand loses the door before it is open enough for the body"
BRIEF = "the hand on the door for less than %.2f s"
ELBOW_FAST = "the elbow turning faster than in the capture"
CUT_SHORT = "the push cut too short by the elbow turning faster than in the capture"
HITTING = "hitting '%s'"
# a hand's causes in the order its tests come: the later one got further (the decisive one)
STAGES = (OUT_OF_REACH, CLOSED, SWUNG_AWAY, OUTPACED, LOST, BRIEF, ELBOW_FAST, CUT_SHORT, HITTING)
HOLD = 0.1  # s: the hand holds the handle at least this long
EASE = 0.7  # s the arm eases in before the grab and out after the release
SPACING = 0.05  # m between the points of a candidate path (for a 0.9 m leg)
DRAWS = 20  # path shapes drawn per try for one no sharper than the walk's dark-blue turns
# m (for a 0.9 m leg) before the doorway's line the path passes on its way to the handle:
# nearer, the arm has no room to push (on seeds 1-60 of both bench scenes, of the paths drawn
# from 0.4 m 12% opened the door from nearer than 0.8 m, 42% from farther)
APPROACH = (0.8, 1.5)
CLEAR = 0.5  # m (for a 0.9 m leg) from the doorway: a mesh passed too near there is no detour's


@dataclass(frozen=True)
class Doorway:
    """A hinged door in the start frame: its hinge (2,), its handle when closed (3,), which
    way it swings open away from the walker (`sign` of the Z rotation), the opening's centre
    (2,), the direction through it toward the goal (2,), the one along the wall from the hinge
    to the free edge (2,), and the opening's width (m). Its leaf, for making way for the body:
    how far it reaches either side of the line from the hinge along it (`thickness`, m, its
    half thickness and any offset), and the heights of its bottom and top (m). Its face on the
    walker's side, which the palm pushes (`face`, (2, 2), closed: the face's points at the
    hinge's end and at the free edge's; None: the line from the hinge along it, `thickness`
    toward the walker): a hinge on one face of the leaf puts the line from it to the free
    edge's middle at a slant to the faces."""

    hinge: np.ndarray
    handle: np.ndarray
    sign: float
    centre: np.ndarray
    through: np.ndarray
    along: np.ndarray
    width: float
    thickness: float = 0.0
    bottom: float = -np.inf
    top: float = np.inf
    face: np.ndarray | None = None

    def handle_at(self, swing) -> np.ndarray:
        """(..., 3) the handle with the door turned by `swing` (...) radians (signed)."""
        swing = np.asarray(swing, dtype=float)
        rel = self.handle[:2] - self.hinge
        c, s = np.cos(swing), np.sin(swing)
        x = self.hinge[0] + c * rel[0] - s * rel[1]
        y = self.hinge[1] + s * rel[0] + c * rel[1]
        return np.stack([x, y, np.full_like(x, self.handle[2])], axis=-1)

    def seen_from(self, placement) -> Doorway:
        """The doorway in the frame of a placement (x, y, yaw) of this frame: its origin there,
        facing its +y."""
        x, y, yaw = placement
        c, s = np.cos(yaw), np.sin(yaw)
        back = np.array([[c, s], [-s, c]])  # the placement's turn undone

        def point(p):
            return back @ (np.asarray(p[:2]) - (x, y))

        handle = np.array([*point(self.handle), self.handle[2]])
        return replace(
            self,
            hinge=point(self.hinge),
            handle=handle,
            centre=point(self.centre),
            through=back @ self.through,
            along=back @ self.along,
            face=None if self.face is None else np.array([point(p) for p in self.face]),
        )

    def reachable_openings(self, shoulder: np.ndarray, reach: np.ndarray | float):
        """(lo, hi) (N,) the openings (radians away from the walker) that put the handle within
        `reach` (m, or (N,) per frame) of shoulders (N, 3); lo > hi where none does."""
        rel = self.handle[:2] - self.hinge
        radius = np.hypot(*rel)
        across = reach**2 - (self.handle[2] - shoulder[:, 2]) ** 2  # horizontal reach squared
        to = shoulder[:, :2] - self.hinge
        d = np.hypot(to[:, 0], to[:, 1])
        cos = (radius**2 + d**2 - np.maximum(across, 0.0)) / np.maximum(2 * radius * d, 1e-12)
        half = np.where((across > 0) & (cos <= 1.0), np.arccos(np.clip(cos, -1.0, 1.0)), -1.0)
        middle = steady_arctan2(to[:, 1], to[:, 0]) - np.arctan2(rel[1], rel[0])
        middle = turn_angle(middle) * self.sign
        return middle - half, middle + half

    def opening_needed(self, centres: np.ndarray, radii: np.ndarray, margin: float = 0.0):
        """(N,) the least opening (radians away from the walker) whose leaf clears spheres
        (N, P, 3) of `radii` (P,) by `margin` on each of N frames, 0 where the closed door does:
        a sphere the leaf would sweep through (within `width` of the hinge, on the swing's side
        or touching the closed leaf) must lie behind the leaf, on its hinge side."""
        return self.openings_needed(centres, radii, (margin,))[0]

    def openings_needed(self, centres: np.ndarray, radii: np.ndarray, margins) -> np.ndarray:
        """(M, N) ``opening_needed`` for each of `margins` (M,), the spheres found once."""
        margins = np.asarray(margins, dtype=float)
        widest = radii + self.thickness + margins.max()  # (P,)
        x, y = centres[..., 0] - self.hinge[0], centres[..., 1] - self.hinge[1]
        # toward the swing, square to the closed leaf: a sphere more than its reach behind that
        # line (on the walker's side) is touched by no opening (below, angle + half < 0)
        across = self.sign * (y * self.along[0] - x * self.along[1])
        # the spheres the leaf can reach (squared distances: most are far, no root for them)
        frames, spheres = np.nonzero(
            (x * x + y * y < (self.width + widest) ** 2)
            & (across > -widest - 1e-6)
            & (centres[..., 2] + radii > self.bottom)
            & (centres[..., 2] - radii < self.top)
        )
        out = np.zeros((len(margins), centres.shape[0]))
        if not len(frames):
            return out
        x, y = x[frames, spheres], y[frames, spheres]
        d = np.hypot(x, y)
        angle = np.arctan2(y, x) - np.arctan2(self.along[1], self.along[0])
        angle = wrap_angle(angle) * self.sign  # from the closed leaf
        # every margin at once, (M, K): the angles either side of the sphere where the leaf
        # (0..width from the hinge) touches it: tangent to the leaf's side, or, past its free
        # edge, at that edge
        near = (radii + self.thickness)[spheres] + margins[:, None]
        d = np.broadcast_to(d, near.shape)
        along_leaf = d * d - near * near <= self.width**2
        half = np.full(near.shape, np.inf)  # at the hinge (d <= near)
        # each sphere's one angle worked out (the arcsine and arccosine are most of the cost)
        tangent = (d > near) & along_leaf
        dt, nt = d[tangent], near[tangent]
        half[tangent] = np.arcsin(np.minimum(np.maximum(nt / np.maximum(dt, 1e-12), 0.0), 1.0))
        edge = (d > near) & ~along_leaf
        de, ne = d[edge], near[edge]
        cos_edge = (de * de + self.width**2 - ne * ne) / np.maximum(2 * de * self.width, 1e-12)
        half[edge] = np.arccos(np.minimum(np.maximum(cos_edge, -1.0), 1.0))
        swept = (angle + half > 0) & (angle - half < WIDEST) & (d - near < self.width)
        # each frame's largest (the spheres come frame by frame: one reduction per frame)
        starts = np.flatnonzero(np.diff(frames, prepend=-1))
        out[:, frames[starts]] = np.maximum.reduceat(
            np.where(swept, angle + half, 0.0), starts, axis=1
        )
        return out


def hermite_path(points: np.ndarray, tangents: np.ndarray, spacing: float) -> np.ndarray:
    """(Q, 2) a C1 curve through `points` (P, 2) leaving each along its tangent (P, 2, with
    the tangent's length as the cubic Hermite weight), sampled about `spacing` apart."""
    chords = np.hypot(*np.diff(points, axis=0).T)
    steps = tuple(max(int(k), 2) for k in np.ceil(chords * 1.3 / spacing))
    h00, h10, h01, h11, segment = _hermite_basis(steps)
    p0, p1 = points[:-1][segment], points[1:][segment]
    m0, m1 = tangents[:-1][segment], tangents[1:][segment]
    return np.concatenate([points[:1], h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1])


_BASES: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}  # steps per segment -> the basis (a
# search draws thousands of paths of a few hundred step counts)


def _hermite_basis(steps: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """(h00, h10, h01, h11) (Q, 1) at t = 1/steps .. 1 of each segment, one after the other,
    and the segment of each (Q,)."""
    if steps not in _BASES:
        if len(_BASES) > 4096:
            _BASES.clear()
        t = np.concatenate([np.arange(1, k + 1) / k for k in steps])[:, None]
        _BASES[steps] = (*hermite_basis(t), np.repeat(np.arange(len(steps)), steps))
    return _BASES[steps]


def sharpest_turn(path: np.ndarray) -> float:
    """The largest curvature (1/m) along a sampled path (Q, 2): the turn between successive
    steps over their mean length."""
    d = np.diff(path, axis=0)
    lengths = np.hypot(*d.T)
    heading = steady_arctan2(d[:, 1], d[:, 0])
    turn = np.abs(turn_angle(np.diff(heading)))
    return float((turn / np.maximum(0.5 * (lengths[1:] + lengths[:-1]), 1e-9)).max())


def slowest_stride(step_set: StepSet, stride: float) -> float:
    """The shortest stride (m) the walk keeps in dark blue straight on and turning up to
    SLOW_TURN a cycle: the quality model's dark-blue class scanned (``StepSet.valid_many``, in
    one evaluation) between the step set's shortest forward sample and the grid's stretch
    below it, one scan step inside. `stride`: the undeformed one (``Gait.stride``). Kept for
    the last few step sets (a quality evaluation: tens of milliseconds a plan)."""
    params = step_set.params
    key = hashlib.sha256(params.tobytes() + step_set.moves.tobytes()).digest() + bytes(
        repr(stride), "ascii"
    )
    if key in _SLOWEST:
        return _SLOWEST[key]
    forward = np.abs(params[:, 2]) <= np.abs(params[:, 2]).min() + 1e-9
    forward &= np.abs(params[:, 1]) <= SLOW_TURN + 1e-9
    least = params[forward, 0].min() if forward.any() else params[:, 0].min()
    grid = np.diff(np.unique(params[:, 0])).min(initial=0.2 * stride)
    stretches = np.linspace(least - grid, least, SLOW_SCAN)
    turns = np.linspace(-SLOW_TURN, SLOW_TURN, 7)
    rows = np.stack(np.meshgrid(stretches, turns, [0.0], indexing="ij"), -1).reshape(-1, 3)
    dark = step_set.valid_many(rows).reshape(len(stretches), len(turns)).all(axis=1)
    # the shortest stretch from which every longer one scanned is dark blue at every turn
    kept = np.flatnonzero(~dark)
    first = int(kept[-1]) + 2 if len(kept) else 1  # one scan step inside the boundary
    _SLOWEST[key] = stride + float(stretches[min(first, len(stretches) - 1)])
    while len(_SLOWEST) > 8:
        _SLOWEST.pop(next(iter(_SLOWEST)))
    return _SLOWEST[key]


_SLOWEST: dict[bytes, float] = {}  # step set -> ``slowest_stride``


@dataclass(frozen=True)
class Paces:
    """The strides a walk slows and picks up again with: slowed ones between `slow` (lo, hi),
    free ones up to `longest`, no cycle's stride more than `ramp` from the one beside it, the
    walk's `own` stride (m)."""

    slow: tuple[float, float]
    longest: float
    ramp: float
    own: float
    _kept: dict = field(default_factory=dict, compare=False, repr=False)  # ``_combos``'s

    def _path(self, ramped: bool) -> np.ndarray:
        """(C, 3) (slowed, ramp, free) strides, each row a feasible walk and each one longer
        than the last: from every group at its least, the free cycles lengthened, then the
        ramp's and the free ones, then the slowed ones (any blend of two rows is feasible).
        Without a ramp cycle the free ones follow the slowed ones directly."""
        lo, hi = self.slow
        r, top = self.ramp, self.longest
        if ramped:
            rows = [(lo, hi, hi), (lo, hi, min(top, hi + r))]
            rows += [(lo, lo + r, min(top, lo + 2 * r)), (hi, hi + r, min(top, hi + 2 * r))]
        else:
            rows = [(lo, lo, hi), (lo, lo, min(top, lo + r)), (hi, hi, min(top, hi + r))]
        return np.array(rows)

    def _combos(self, counts, free_counts) -> tuple:
        """((cycles per group, rows, their lengths) per blend of group counts, (C,) each
        blend's shortest and longest lengths), kept per counts (a search asks for the same few
        thousands of times)."""
        key = (tuple(int(n) for n in counts), tuple(int(k) for k in free_counts))
        if key not in self._kept:
            combos = []
            for n in key[0]:
                for ramped in (0, 1):
                    rows = self._path(bool(ramped))
                    for k in key[1]:
                        combos.append(((n, ramped, k), rows, rows @ np.array([n, ramped, k])))
            ends = np.array([(sums[0], sums[-1]) for _, _, sums in combos]).reshape(-1, 2)
            self._kept[key] = (combos, ends)
        return self._kept[key]

    def covered(self, lengths: np.ndarray, counts, free_counts) -> np.ndarray:
        """(N,) whether ``pace`` covers each of `lengths` (N,) m."""
        ends = self._combos(counts, free_counts)[1]
        lengths = np.asarray(lengths)[:, None]
        return ((lengths >= ends[:, 0] - 1e-9) & (lengths <= ends[:, 1] + 1e-9)).any(axis=1)

    def pace(self, length: float, counts, free_counts) -> list[tuple[int, float]] | None:
        """[(cycles, stride)] of the groups that walk `length` (m), slowed first: n slowed
        cycles (n among `counts`), a ramp cycle or none, k free ones (k among `free_counts`):
        the fewest slowed cycles, each as short as the rest allow, the last group's stride as
        near the walk's own as the length leaves it. None when none covers the length."""
        best, cost = None, np.inf
        for counted, rows, sums in self._combos(counts, free_counts)[0]:
            if not sums[0] - 1e-9 <= length <= sums[-1] + 1e-9:
                continue
            j = int(np.clip(np.searchsorted(sums, length - 1e-12), 1, len(sums) - 1))
            a, b = sums[j - 1], sums[j]
            t = float(np.clip((length - a) / (b - a), 0.0, 1.0)) if b > a + 1e-12 else 1.0
            strides = rows[j - 1] + t * (rows[j] - rows[j - 1])
            groups = [(c, float(x)) for c, x in zip(counted, strides) if c]
            c = (counted[0] - counts[0]) + (strides[0] - self.slow[0]) / self.own
            c += abs(groups[-1][1] - self.own) / self.own
            if c < cost - 1e-12:
                best, cost = groups, c
        return best


def path_piece(path: np.ndarray, arcs: np.ndarray, a: float, b: float) -> np.ndarray:
    """(Q, 2) the part of `path` (its points' arc lengths `arcs`) from arc length a to b,
    its ends interpolated."""
    inside = (arcs > a + 1e-9) & (arcs < b - 1e-9)
    ends = [
        np.array([np.interp(t, arcs, path[:, 0]), np.interp(t, arcs, path[:, 1])]) for t in (a, b)
    ]
    return np.vstack([ends[0], path[inside], ends[1]])


@dataclass(frozen=True)
class Candidate:
    """A path (Q, 2) and the index of its point before the door, where a cycle of the walk
    ends (the walk's arrival at the door)."""

    path: np.ndarray
    arrival: int

    def placement(self, travel: float = 0.0) -> np.ndarray:
        """(x, y, yaw) of the walker at the arrival, facing along the path less the walk's
        `travel` (how far its travel heads off its facing)."""
        k = self.arrival
        d = self.path[k + 1] - self.path[k - 1]
        return np.array([*self.path[k], np.arctan2(-d[0], d[1]) - travel])


def candidate_path(
    rng: np.random.Generator,
    door: Doorway,
    goal: np.ndarray,
    size: float,
    radius: float = np.inf,
    blocked=None,
    room: float = np.inf,
) -> Candidate:
    """A random smooth path (Q, 2) from the start (facing +y) to a point before the door toward
    the handle's side (up to in front of the wall beside it, to reach the handle from there),
    leaving it about square to the doorway, on to the goal, and that point's index; a path
    that crosses the doorway's line farther than `room` (m) from its centre (where the body
    would not fit through) is drawn again. Where
    `blocked(path)` names a point (2,) the path passes a mesh too near, away from the doorway,
    the path detours to a random side of it on its way to the door or after it. A shape
    sharper than `radius` (the walk's sharpest dark-blue turn) is drawn again, DRAWS times at
    most (the last one is returned)."""
    goal = np.asarray(goal[:2], dtype=float)
    for _ in range(DRAWS):
        before = door.centre - door.through * rng.uniform(*APPROACH) * size
        before += door.along * rng.uniform(-0.1, 0.8) * door.width
        leave = _turned(door.through, rng.uniform(-0.35, 0.35))  # radians off square
        weights = rng.uniform(1.1, 1.6, 4)
        points = [np.zeros(2), before, goal]
        directions = [np.array([0.0, 1.0]), leave, _unit(goal - before)]
        path = _smooth(points, directions, weights, size)
        if _crossing(path, door) > room or sharpest_turn(path) > 1.0 / radius:
            continue
        at = None if blocked is None else blocked(path)
        if at is None or abs((at - door.centre) @ door.through) < CLEAR * size:
            # (too near the doorway, no detour helps)
            return _candidate(path, before)
        beyond = (at - door.centre) @ door.through
        leg = int(beyond > 0)
        way = goal - before if leg else before
        start = points[leg]
        share = np.clip((at - start) @ way / (way @ way), 0.35, 0.65)
        offset = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.9) * size
        points.insert(leg + 1, start + share * way + _turned(_unit(way), np.pi / 2) * offset)
        directions.insert(leg + 1, _unit(way))
        path = _smooth(points, directions, weights, size)
        if sharpest_turn(path) <= 1.0 / radius:
            return _candidate(path, before)
    # the last one drawn (DRAWS >= 1, so the loop has run)
    return _candidate(path, before)  # pyright: ignore[reportPossiblyUnboundVariable]


def _crossing(path: np.ndarray, door: Doorway) -> float:
    """How far (m) from the doorway's centre a path (Q, 2) first crosses its line."""
    rel = path - door.centre
    through = rel @ door.through
    k = int(np.argmax(through >= 0))  # (the path starts before the door)
    if through[k] < 0:
        return 0.0  # it never crosses
    t = through[k - 1] / (through[k - 1] - through[k]) if k else 0.0
    return float(abs((rel[k - 1] + t * (rel[k] - rel[k - 1])) @ door.along))


def _candidate(path: np.ndarray, before: np.ndarray) -> Candidate:
    return Candidate(path, int(np.argmin(np.hypot(*(path - before).T))))


def _smooth(points, directions, weights, size: float) -> np.ndarray:
    """The Hermite path through `points` leaving each along its direction, its tangents the
    shorter chord beside each point times `weights`."""
    points = np.array(points)
    chords = np.hypot(*np.diff(points, axis=0).T)
    lengths = np.concatenate([chords[:1], np.minimum(chords[:-1], chords[1:]), chords[-1:]])
    tangents = np.array(directions) * (lengths * weights[: len(points)])[:, None]
    return hermite_path(points, tangents, SPACING * size)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(np.hypot(*v), 1e-9)


def _turned(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@dataclass(frozen=True)
class DoorHold:
    """The hand on the door: the door's swing per frame (signed radians), the arm's IK weight
    and palm target per frame, the held frames (grab, release), the last frame on the handle
    (then on the leaf's face), and why it failed."""

    swing: np.ndarray  # (N,)
    weight: np.ndarray  # (N,)
    target: np.ndarray  # (N, 3)
    held: tuple[int, int]
    problem: str = ""
    on_handle: int = -1
    however_pushed: bool = False  # it failed before the push's pace mattered (`gathering`)


def free_swing(opening: float, speed: float, frames: np.ndarray, fps: float) -> np.ndarray:
    """(F,) the opening of a door let go at `opening` (rad) turning at `speed` (rad/s), after
    `frames` (F,) frames: its speed decays by e every DAMPING, and the door stop at WIDEST
    stops it, so it only slows and stays at rest once there."""
    swung = opening + speed * DAMPING * (1.0 - np.exp(-np.asarray(frames) / fps / DAMPING))
    return np.minimum(swung, max(WIDEST, opening))


def hold_door(
    door: Doorway,
    shoulder: np.ndarray,
    arm: float,
    fps: float,
    centres: np.ndarray,
    radii: np.ndarray,
    margin: float = 0.0,
    size: float = 1.0,
    latest: int | None = None,
    gathering: float | None = None,
) -> DoorHold:
    """The door's swing and the hand pushing it open, for a walk whose (leaned) shoulder is at
    (N, 3) and whose body spheres (the pushing arm left out) are at (N, P, 3) of `radii` per
    frame. The hand takes the closed handle when it comes within GRAB of the shoulder, HOLD
    before the body needs the door to move at the latest (or as soon as it can reach it, if
    later), and the arm stretches to REACH over PRESS, pushing the door ahead as far as the
    hand reaches and faster where the body needs it (at most SHOVE fast, the leaf PUSHED of
    `margin` from the body); it keeps the handle while it is within reach, then the palm
    slides onto the leaf's face and along it toward the hinge as the door swings away, and it
    lets go when the door's free swing (``free_swing``: damped, it only slows) is open enough
    for the body on every frame after, or as late as the reach allows (and `latest` frame at the
    latest: the elbow's limit; where no release that late will do, as early as the door's free
    swing allows). `size`: the character's leg over 0.9 m.
    `gathering` (rad/s^2): the hand must have the handle in time for a door started from rest
    and sped up no faster than this (to at most SHOVE) to be as open as the body needs (clear
    by `margin`; a walk whose hand comes later fails); None: in time to push it at once as
    fast as the body needs (up to SHOVE)."""
    n = len(shoulder)
    tau = np.arange(n, dtype=float)
    lo, hi = door.reachable_openings(shoulder, REACH * arm)
    reachable = (lo <= 1e-9) & (hi >= -1e-9)  # the closed handle
    if not reachable.any():  # (one cause for all distances: the rejections are counted by it)
        return _failed(n, OUT_OF_REACH, however_pushed=True)
    # the body's need, on the frames its spheres may reach the leaf (BODY of the shoulder)
    close = np.hypot(*(shoulder[:, :2] - door.hinge).T) < door.width + (BODY + margin) * size
    hold = max(round(HOLD * fps), 1)
    # the body needing the door open before the hand first reaches it: the door must move
    # before the hand can take it (below, grab > moves), found on those frames alone
    early = close & (tau < np.argmax(reachable))
    if early.any() and door.openings_needed(centres[early], radii, (margin,)).max() > 1e-9:
        return _failed(n, CLOSED, however_pushed=True)
    shove = SHOVE / fps

    # the most the body needs the door open by each frame, clear of it by the margin and by
    # PUSHED of it
    needs = np.zeros((2, n))
    needs[:, close] = door.openings_needed(centres[close], radii, (margin, PUSHED * margin))
    needs = np.minimum(np.maximum.accumulate(needs, axis=1), WIDEST)

    def swift(need: np.ndarray) -> np.ndarray:
        """The least swing at most SHOVE fast that is as open as `need` on every frame."""
        return np.maximum.accumulate((need - shove * tau)[::-1])[::-1] + shove * tau

    # the hand must come in time for a door started from rest (gathering speed at most
    # `gathering`) to be as open as the body needs; pushed by the hand, the door need only
    # keep ahead of the body, nearer it (PUSHED of the margin) than the margin, the hand
    # holding it there, and let go, its free swing as near
    started = (
        swift(needs[0]) if gathering is None else _gathered(needs[0], gathering / fps**2, shove)
    )
    pushed = swift(needs[1])
    moves = int(np.argmax(started > 1e-9)) if started.max() > 1e-9 else n  # it must move
    contact = _Contact(door, shoulder, arm, size)
    # the hand takes the handle when it comes within GRAB of the shoulder, before the door must
    # move (HOLD before, or as soon as it can reach it)
    near_lo, near_hi = door.reachable_openings(shoulder, GRAB * arm)
    near = (near_lo <= 1e-9) & (near_hi >= -1e-9)
    comes = np.flatnonzero(near[: max(moves - hold, 0) + 1])
    within = np.flatnonzero(reachable[: max(moves - hold, 0) + 1])
    if len(comes):
        grab = int(comes[0])
    elif len(within):
        grab = int(within[-1])
    else:
        grab = int(np.argmax(reachable))
    if grab > moves or not reachable[grab : moves + 1].all():
        return _failed(n, CLOSED)
    # pushed ahead: the handle as far from the shoulder as the arm stretches into the push, the
    # door as open as the body needs where that is more, then on at its speed
    keep = float(np.linalg.norm(door.handle - shoulder[grab]))
    press = smoothstep((tau - grab) / max(PRESS * fps, 1.0))  # the arm stretching into the push
    lo, hi = door.reachable_openings(shoulder, keep + (REACH * arm - keep) * press)
    kept = (tau >= grab) & (lo <= hi)
    ends = np.flatnonzero((tau >= grab) & ~kept)
    until = int(ends[0]) if len(ends) else n
    pace = np.zeros(n)
    pace[grab:until] = np.clip(hi[grab:until], 0.0, WIDEST)
    pace = np.maximum.accumulate(np.maximum(pace, pushed * (tau >= grab)))
    if until < n and until > grab + 1:  # on at the speed it had
        speed = pace[until - 1] - pace[until - 2]
        pace[until:] = np.maximum(pace[until:], pace[until - 1] + speed * (tau[until:] - until + 1))
    opened = np.minimum(pace, WIDEST)
    opened[: grab + 1] = 0.0  # closed until the hand has it
    behind = np.flatnonzero((tau > grab) & (opened < pushed - 1e-9))
    # the hand on the handle, then the face, until it can reach neither
    leave, landed, lost, along, across = contact.along(opened, grab, fps)
    reach_ends = leave if lost <= landed else lost  # (off the handle, it must reach the face)
    last = min(reach_ends - 1, int(behind[0]) - 1 if len(behind) else n - 1)
    if last < grab + hold:
        return _failed(n, SWUNG_AWAY if reach_ends - 1 < grab + hold else OUTPACED)
    # the hand pushes on until the door is open enough for the body, or its reach ends (then
    # the door's free swing must be open enough after; the leaf may fall behind by up to its
    # margin from the body, at its free edge); it lets go on the handle or on the face, not
    # on its way from one to the other
    on_door = (tau < leave) | (tau >= landed)
    slack = PUSHED * margin / door.width
    let_go = _release(opened, pushed, grab + hold, last, fps, slack, latest, on_door)
    if let_go is None:
        return _failed(n, LOST)
    release, rate = let_go  # (a last shove where the free swing needs it)
    opened[release:] = free_swing(opened[release], rate, tau[release:] - release, fps)
    swing = door.sign * opened
    target = contact.points(swing, along, across)
    # reached for before the grab where the handle will be to the body (the elbow settles into
    # its reach as the arm eases in, not while the body closes on a handle standing still)
    target[:grab] = door.handle + shoulder[:grab] - shoulder[grab]
    # let go, the palm moves on with the body as the arm eases back into its swing
    target[release:] = target[release] + shoulder[release:] - shoulder[release]
    weight = reach_weights(n, (grab, release), round(EASE * fps))
    return DoorHold(swing, weight, target, (grab, release), "", min(leave - 1, release))


def _gathered(need: np.ndarray, rate: float, fastest: float) -> np.ndarray:
    """(N,) the latest opening from rest whose speed rises by `rate` (rad per frame, per
    frame) up to `fastest` (rad per frame) that is at least `need` (N,, rad, non-decreasing)
    on every frame: one smooth start, as late as it may be."""
    if need.max() <= 1e-9:
        return need
    ramp = fastest**2 / (2 * rate)  # gained while speeding up, over fastest / rate frames
    frames = np.flatnonzero(need > 1e-9)
    wanted = need[frames]
    took = np.where(
        wanted <= ramp, np.sqrt(2 * wanted / rate), fastest / rate + (wanted - ramp) / fastest
    )
    since = np.maximum(np.arange(len(need)) - float((frames - took).min()), 0.0)
    gained = np.where(
        since <= fastest / rate,
        0.5 * rate * since**2,
        ramp + fastest * (since - fastest / rate),
    )
    return np.minimum(np.maximum(gained, need), need.max())


def _release(
    opened,
    need,
    first: int,
    last: int,
    fps: float,
    slack: float = 0.0,
    until: int | None = None,
    usable: np.ndarray | None = None,
) -> tuple[int, float] | None:
    """(frame, speed rad/s): when the hand pushing the door from `first` to `last` lets go: the
    first frame at which the door is as open as `need` (N,) on every frame after (but for
    `slack`, rad), let go at its speed then; else the last frame at which its free swing
    (``free_swing``) at that speed, or at the least faster one the hand can shove it to (SHOVE
    at most), is as open as `need` after (the push follows through as long as the reach
    allows, `until` at the latest; where no such frame is that early, the first). Only frames
    `usable` (N,) if given. None when there is no such frame."""
    n = len(opened)
    frames = np.arange(first, last + 1)
    if usable is not None:
        frames = frames[usable[frames]]
    if not len(frames):
        return None
    rates = (opened[frames] - opened[frames - 1]) * fps
    ahead = np.arange(n)[None, :] - frames[:, None]  # (R, N) frames since each release
    short = need[None] - slack - opened[frames, None]  # what the free swing must add
    short = np.where(ahead > 0, short, -np.inf)
    open_enough = np.flatnonzero(short.max(axis=1) <= 1e-9)
    if len(open_enough) and (until is None or frames[open_enough[0]] <= until):
        k = int(open_enough[0])
        return int(frames[k]), float(rates[k])
    decay = DAMPING * (1.0 - np.exp(-np.maximum(ahead, 0) / fps / DAMPING))
    wanted = (short / np.maximum(decay, 1e-12)).max(axis=1)
    speeds = np.maximum(rates, wanted)
    found = np.flatnonzero(speeds <= SHOVE + 1e-9)
    if not len(found):
        return None
    if until is not None:
        found = found[frames[found] <= until] if (frames[found] <= until).any() else found[:1]
    k = int(found[-1])
    return int(frames[k]), float(speeds[k])


class _Contact:
    """Where the palm pushes a door: on its handle, then on the leaf's face on the walker's
    side (`Doorway.face`), at the handle's height, within the arm's reach of the shoulder (N,
    3). Places on the door are (along, across) in the face's own frame: from its hinge end
    along it, and off it toward the walker."""

    def __init__(self, door: Doorway, shoulder: np.ndarray, arm: float, size: float):
        self.door, self.shoulder = door, shoulder
        self.reach = REACH * arm
        walker = -door.through  # (the closed leaf's side toward the walker)
        if door.face is None:
            start = door.hinge + door.thickness * walker
            end = start + door.width * door.along
        else:
            start, end = (np.asarray(p, dtype=float) for p in door.face)
        self.lies = _unit(end - start)  # along the face
        normal = np.array([-self.lies[1], self.lies[0]])
        self.normal = normal if normal @ walker > 0 else -normal
        self.start = start - door.hinge  # the face's hinge end from the hinge
        rel = door.handle[:2] - start
        self.handle = (float(rel @ self.lies), float(rel @ self.normal))
        self.face = PALM * size
        self.nearest = NEAREST * door.width
        self.size = size

    def _frame(self, swing):
        """(N, 2) each: the face's direction, its normal toward the walker and its hinge end
        (from the hinge) with the door turned by `swing` (N,)."""
        c, s = np.cos(swing), np.sin(swing)

        def turned(v):
            return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)

        return turned(self.lies), turned(self.normal), turned(self.start)

    def points(self, swing, along, across, frame=None) -> np.ndarray:
        """(N, 3) the palm's point `along` (N,) the face from its hinge end, `across` (N,) off
        it toward the walker, with the door turned by `swing` (N,) (its `_frame`, if found)."""
        a, w, start = self._frame(swing) if frame is None else frame
        xy = self.door.hinge + start + along[:, None] * a + across[:, None] * w
        return np.concatenate([xy, np.full((len(xy), 1), self.door.handle[2])], axis=1)

    def along(self, opened, grab: int, fps: float):
        """(leave, landed, lost, along (N,), across (N,)): the first frame the handle is out of
        reach (the palm then moves onto the face), the first frame it is on the face, the
        first frame after the grab the palm can keep to the door no longer (n: it can to the
        end), and the palm's place on the leaf."""
        n = len(opened)
        swing = self.door.sign * opened
        a, w, start = frame = self._frame(swing)
        handle = self.points(swing, np.full(n, self.handle[0]), np.full(n, self.handle[1]), frame)
        near = np.linalg.norm(handle - self.shoulder, axis=-1) <= self.reach + 1e-9
        after = np.arange(n) >= grab
        off = np.flatnonzero(after & ~near)
        leave = int(off[0]) if len(off) else n
        # moved from the handle onto the face (eased off the face to it), the palm as far from
        # the face's hinge end as the reach allows on each frame: it slides on from where it
        # left the handle, not in a jump to the face's farthest point within reach
        onto = max(ONTO_FACE * fps, 1.0)  # frames
        ease = np.clip((np.arange(n) - leave + 1) / onto, 0.0, 1.0)
        across = self.handle[1] + (self.face - self.handle[1]) * smoothstep(ease)
        rel = self.shoulder[:, :2] - self.door.hinge - start - across[:, None] * w
        rise = self.door.handle[2] - self.shoulder[:, 2]
        flat = self.reach**2 - rise**2  # horizontal reach squared
        off_line = np.sum(rel * w, axis=1)
        room = flat - off_line**2
        farthest = np.where(
            room >= 0, np.sum(rel * a, axis=1) + np.sqrt(np.maximum(room, 0.0)), -1e9
        )
        along = np.full(n, self.handle[0])
        slid = np.minimum.accumulate(np.minimum(farthest[leave:], self.handle[0]))
        along[leave:] = slid
        step = SLIDE * self.size / fps
        drops = np.diff(slid, prepend=self.handle[0]) < -step - 1e-12
        gone = np.flatnonzero(drops | (slid < self.nearest))
        lost = leave + int(gone[0]) if len(gone) else n
        return leave, leave + int(np.ceil(onto)) - 1, lost, along, across


def decisive(failed: list) -> str:
    """The cause that decided a try both hands failed, of their (cause, hold[, depth]): the
    hand that got furthest, at the later of STAGES, then entering a mesh less deep, then
    holding the door longer."""

    def furthest(tried: tuple) -> tuple:
        cause: str = tried[0]
        hold: DoorHold = tried[1]
        depth = float(tried[2]) if len(tried) > 2 else 0.0
        stage = next(k for k, s in enumerate(STAGES) if cause.startswith(s.split("%")[0]))
        return stage, -depth, hold.held[1] - hold.held[0]

    return max(failed, key=furthest)[0]


def _failed(n: int, problem: str, however_pushed: bool = False) -> DoorHold:
    return DoorHold(
        np.zeros(n), np.zeros(n), np.zeros((n, 3)), (0, -1), problem, -1, however_pushed
    )


def cycle_bodies(controller: Controller, closure: float, schedule) -> np.ndarray:
    """World bone matrices (T, B, 4, 4) of chained cycles, each deformed on its own by the batch
    controller (legs solved; the turn with the chain's heading closure, as a chained cycle
    turns) and set down where the cycle before ends: the streamer's chain but for the eased
    joins and the plants carried across them (millimetres at the feet), for testing many paths
    fast. Frames as the streamer's: a cycle's first frame is the previous one's last."""
    p = np.asarray(schedule, dtype=float)
    pose = controller.pose(p[:, 0], p[:, 1] + closure, p[:, 2])
    ends = pose.trajectory.matrices()[:, -1]  # (K, 4, 4) each cycle's end from the clip's start
    to_origin = controller.ground_inverse[0]
    place = np.eye(4)
    out = []
    for k in range(len(p)):
        world = pose.world[k] if k == 0 else pose.world[k, 1:]
        out.append(np.where(controller.moved[:, None, None], place @ world, world))
        place = place @ ends[k] @ to_origin
    return np.concatenate(out)


# --- the search -------------------------------------------------------------------------------

TRIES = 1500  # candidate paths before giving up (most are turned down before the walk)
PENETRATION = 0.01  # m (for a 0.9 m leg): the deepest a body capsule may enter a mesh
GOAL_TOLERANCE = 0.05  # m (for a 0.9 m leg): how near the goal the walk must end
SCREEN_STEP = 2  # every other point of a candidate path is screened before the walk
GRIP = 0.08  # m (for a 0.9 m leg) from the wrist along the hand: the palm holds the handle
# The walk slows for the door: its last cycles before the arrival (SLOWED_BEFORE at most) and
# those from there until the hips are PAST beyond the doorway's line take a stride from the
# slowest dark-blue one (``slowest_stride``) to SLOWER of the way to the walk's own; the cycles
# before and after walk as near their own stride as the lengths allow (no shorter than that).
SLOW_TURN = 0.3  # rad a cycle: the slowest stride is dark blue turning up to this much
SLOW_SCAN = 22  # stretches scanned between two samples of the dark-blue grid
SLOWER = 0.15
SLOWED_BEFORE = 2
PAST = 0.3  # m (for a 0.9 m leg)
FREE_CYCLES = 4  # the most cycles walked at the walk's own pace before or after the slowed
RAMP = 0.5  # of the way from the slowest stride to the walk's own: the most a cycle's stride
# differs from the one before (the hips' speed at a join then changes no more than in the
# capture's own cycle), so the walk slows and picks up again over a ramp cycle
GATHERING = np.radians(1000.0)  # per second squared: on its first SMOOTH_TRIES tries the
# search wants the hand on the handle in time to speed the door up from rest no faster (to
# SHOVE in 0.2 s): earlier than a push at once needs, so the hand pushes the door for longer
SMOOTH_TRIES = 150
PUSHING = 0.4  # s: on its first PUSHING_TRIES tries the search wants the hand on the door this
PUSHING_TRIES = 40  # long walking straight on from the arrival (a push, not a touch)
SCREENED = 1.0  # of PUSHING: the least the arrival's screen with the arm solved must hold the
# door (straight on; walking, the elbow cuts most pushes held less short: on seeds 1-30 of both
# bench scenes a quarter fewer walks than at 0.5, the same plans but for two found a few tries
# later, as long a hold and the elbow within its limit)
LEAN = np.radians(15.0)  # the trunk leans into the push (its shoulder toward the handle)
PROTRACT = np.radians(20.0)  # and the pushing shoulder's clavicle turns forward as far
ELBOW = 1.5  # the pushing arm's elbow turns at most this many times as fast as in the capture


def elbow_rates(arm, world: np.ndarray, fps: float) -> np.ndarray:
    """(T - 1,) how fast (rad/s) the elbow of `arm` bends or straightens between the frames of
    bones (T, B, 4, 4): the angle between the upper arm and the forearm."""
    shoulder, elbow, wrist = (world[:, b, :3, 3] for b in arm.bones)
    a, b = elbow - shoulder, wrist - elbow
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.abs(np.diff(np.arccos(np.clip(cos, -1.0, 1.0)))) * fps


class Obstacles(Protocol):
    """The scene's meshes as the search tests them (world space): the static ones first in
    `names`, then the door's last."""

    @property
    def names(self) -> list[str]: ...

    def depths(self, centres: np.ndarray, radii: np.ndarray, swing=None, skip=None) -> np.ndarray:
        """(O, N, P) how deep spheres (N, P, 3) of `radii` (P,) enter each obstacle, the door
        turned by `swing` (N,) radians about its hinge; `skip` (N, P): not tested against it."""
        ...

    def static_depths(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(S, N, P) `depths` for the static obstacles alone."""
        ...


@dataclass(frozen=True)
class DoorPlan:
    """A feasible walk: its cycles, its chained frames' bones (T, B, 4, 4) with the arm on the
    handle, the door's hold, and the deepest penetration found on the baked frames."""

    schedule: tuple
    world: np.ndarray
    hold: DoorHold
    side: str
    depth: float
    elbow: float = 0.0  # rad/s: the pushing arm's fastest elbow


class DoorSearch:
    """Everything one candidate walk is tested with, built once per plan: the controller's
    dark-blue steps, arms and body capsules, the doorway and goal (start frame), and the
    scene's `obstacles`. `names` (walker, door, goal) are for the messages."""

    def __init__(
        self,
        controller: Controller,
        door: Doorway,
        goal: np.ndarray,
        obstacles: Obstacles,
        names: tuple[str, str, str] = ("the walker", "the door", "the goal"),
    ):
        analysis = controller.analysis
        walker, door_name, goal_name = names
        self.door_name = door_name
        size = analysis.size_factor
        self.size = size
        self.start = controller.first_ground  # the walk starts where the character stands
        self.to_start = affine_inverse(self.start)
        self.carry = self.start @ controller.ground_inverse[0]  # the cycle to the walk's start
        self.goal = np.asarray(goal, dtype=float)[:2]
        self.door = door
        sk = controller.clip.skeleton
        self.arms = arm_chains(sk, analysis.bone_map)
        if not self.arms:
            raise MobilityError(
                "'%s' has no arm mapped to reach the handle with: map an upper arm, forearm and "
                "hand (Bone Map)" % walker
            )
        self.grip = GRIP * size
        self.arm_lengths = {
            side: arm_length(arm, controller.world, self.grip) for side, arm in self.arms.items()
        }
        fps = controller.clip.fps
        # rad/s: the capture's fastest elbow (the pushing arm's may turn ELBOW times as fast)
        self.elbow = max(elbow_rates(a, controller.world, fps).max() for a in self.arms.values())
        self.capsules = body_capsules(sk, analysis.bone_map, size)
        self.held_capsules = {
            side: np.array(
                [name in ("forearm_" + side, "hand_" + side) for name in self.capsules.names]
            )
            for side in self.arms
        }
        self.arm_capsules = {
            side: np.isin(self.capsules.names, [r + "_" + side for r in ARM_ROLES])
            for side in self.arms
        }

        # what turns the shoulder toward the door: the trunk (the spine bone and all it
        # carries) and the pushing arm's clavicle (the upper arm's parent, unless that is the
        # spine's)
        def carried(bone: int) -> tuple[int, ...]:
            return (bone, *(b for b in range(len(sk.names)) if sk.is_ancestor(bone, b)))

        spine = analysis.bone_map.get("spine", "")
        self.trunk = (sk.index(spine), carried(sk.index(spine)), LEAN) if spine else (-1, (), 0.0)
        self.clavicles = {}
        for side, chain in self.arms.items():
            clavicle = int(sk.parents[chain.upper])
            owned = clavicle >= 0 and clavicle != self.trunk[0] and spine != ""
            owned = owned and sk.is_ancestor(self.trunk[0], clavicle)
            self.clavicles[side] = (clavicle, carried(clavicle) if owned else (), PROTRACT)
        self.obstacles = obstacles
        self.steps = step_set(controller)
        if not len(self.steps.params):
            raise MobilityError(
                "'%s' has no fully valid (dark-blue) deformation to walk with" % analysis.clip.name
            )
        self.radius = sharpest_radius(self.steps)
        gait = Gait.of(self.steps)
        self.stride, self.travel = gait.stride, gait.travel
        # the body's measures on the clip, for screening paths before walking them
        hips = sk.index(analysis.bone_map["hips"])
        shoulders = [controller.world[:, a.upper, :3, 3] for a in self.arms.values()]
        self.hip_height = float(np.median(controller.world[:, hips, 2, 3]))
        self.shoulder_height = float(np.median(shoulders[0][:, 2]))
        self.shoulder_width = 0.5 * float(
            np.median(np.linalg.norm(shoulders[0] - shoulders[-1], axis=-1))
        )
        self.widths = self._half_widths(controller)
        self._check_scale(walker, door_name, analysis.contacts.floor)
        if -self.door.centre @ self.door.through >= 0:  # the walker starts at the origin
            raise MobilityError(
                "'%s' is on the same side of '%s' as '%s' starts: put the goal beyond the door"
                % (goal_name, door_name, walker)
            )
        self.controller = controller
        self.closure = heading_closure(controller)
        self.fps = controller.clip.fps
        self.walked = 0  # paths followed so far
        # rad/s^2: the pushed door gathers speed at most this fast (None: as the body needs)
        self.gathering: float | None = GATHERING
        # s: the least the hand must be on the door walking on from the arrival (the search's
        # first PUSHING_TRIES want a push that lasts), and the hand that was
        self.pushing = 0.0
        self.off_full_steps = True  # a walk whose full steps are not all dark blue walked again
        # checked (False: turned down before its test, by `walk`)
        # the hand on the handle's side of the doorway (as the walker passes it) tried first:
        # the one that pushes the leaf's face across the body, the other most often short of it
        rel = self.door.handle[:2] - self.door.centre
        right = self.door.through[0] * rel[1] - self.door.through[1] * rel[0] < 0
        self.hands = sorted(self.arms, key=lambda side: side != ("r" if right else "l"))
        self.side = self.hands[0]
        # the bones and doorway `_hold` last leaned shoulders toward, and those shoulders by side
        self._shoulders: tuple = (None, None, {})
        # the last path `_trunk_depths` measured, and its depths
        self._depths_of: tuple[np.ndarray | None, tuple[np.ndarray, np.ndarray] | None] = (
            None,
            None,
        )
        # the strides of the slowed cycles and of the free ones, and two slowed cycles walked
        # straight from the start, for `_arrival`
        self.slow = slowest_stride(self.steps, self.stride)
        hi = self.slow + SLOWER * (self.stride - self.slow)
        longest = max(gait.longest, self.stride)
        # (to the door, on from it): slowing and picking up again over a ramp cycle, else at
        # once where the way leaves no room for one (first on the way to the door: the hips'
        # speed falls anyway as the heel strikes at a cycle's join)
        ramped, sudden = (
            Paces((self.slow, hi), longest, ramp, self.stride)
            for ramp in (RAMP * (self.stride - self.slow), longest)
        )
        self.paces = [(ramped, ramped), (sudden, ramped), (ramped, sudden), (sudden, sudden)]
        cycle = (self.slow - self.stride, 0.0, 0.0)
        bones = controller.ground_inverse[0] @ cycle_bodies(controller, self.closure, [cycle] * 2)
        self.straight = (bones, *self.capsules.spheres(bones))

    def _check_scale(self, walker: str, door_name: str, floor: float) -> None:
        """MobilityError when the character cannot use the door at all: the handle above its
        reach, or the doorway narrower than its body (a character and a scene at other scales:
        centimetres against metres)."""
        up = self.door.handle[2] - floor
        reach = self.shoulder_height - floor + max(self.arm_lengths.values())
        if up > reach:
            raise MobilityError(
                "the handle is %.2f m above the floor, out of the reach of '%s' (%.2f m at "
                "most): are the character and the scene at the same scale?" % (up, walker, reach)
            )
        across = 2 * float(self.widths.max())
        if across > self.door.width:
            raise MobilityError(
                "'%s' is %.2f m wide, narrower than '%s' (%.2f m across): widen the door, or "
                "check that the character and the scene are at the same scale"
                % (door_name, self.door.width, walker, across)
            )

    def _half_widths(self, controller: Controller) -> np.ndarray:
        """(2,) how far the body reaches either side of its ground path on the clip's cycle,
        its capsules below and above half way from the hips to the shoulders (swinging hands
        and feet below, the shoulders and elbows above): the screen's widths."""
        centres, radii, _ = self.capsules.spheres(controller.world)
        local = np.einsum("nij,npj->npi", controller.ground_inverse[:, :3, :3], centres)
        local += controller.ground_inverse[:, None, :3, 3]
        side = np.abs(local[..., 0]) + radii
        high = local[..., 2] > (self.hip_height + self.shoulder_height) / 2
        return np.array([side[~high].max(initial=0.0), side[high].max(initial=0.0)])

    def walk(self, rng: np.random.Generator) -> tuple[tuple | None, str]:
        """(schedule, '') of a random path the walk follows to the goal, or (None, cause)."""
        room = 0.5 * self.door.width - self.widths.max()  # where the body fits through
        candidate = candidate_path(
            rng, self.door, self.goal, self.size, self.radius, self._blocked, room
        )
        path = candidate.path
        if sharpest_turn(path) > 1.0 / self.radius:
            return None, "turning more sharply than the walk can in dark blue"
        cause = self._screen(path)
        if cause:
            return None, cause
        # the walk slows for the door: the arrival moved along the path to where the cycles
        # before it (the last ones slowed) cover the way there, the push screened walking on
        # from there slowed, then the way cut into the paces' pieces
        paced = self._paced(candidate)
        if paced is None:
            return None, "no dark-blue pace through the door"
        candidate, pieces = paced
        cause = self._arrival(candidate)
        if cause:
            return None, cause
        self.walked += 1
        # walked unchecked and checked dark blue at once (one quality evaluation), or again
        # checked where a cycle is not
        for checked in (False, True):
            cycles, state = [], np.zeros(3)
            for points, stride in pieces:
                walked = follow_path(points, self.steps, state, lookahead=stride, checked=checked)
                cycles += walked.schedule
                state = walked.placements[-1]
            if not self.off_full_steps:  # (checked below, once)
                break
            if checked or not cycles or self.steps.valid_many(np.array(cycles)).all():
                break
        miss = np.hypot(*(state[:2] - self.goal))
        if not cycles or miss > GOAL_TOLERANCE * self.size:
            return None, "ending away from the goal"
        # walked unchecked: its full steps checked dark blue before the test (more walks leave
        # them than fail the test, and the check costs less than the bodies and the test)
        if not self.off_full_steps and not self.steps.valid_many(np.array(cycles)).all():
            return None, "leaving the walk's full dark-blue steps"
        return tuple(cycles), ""

    def _paced(self, candidate: Candidate):
        """(the candidate with its arrival moved, the pieces of path the walk follows one
        after another with their strides (points, stride)), or None where no pace fits: the
        arrival moved to the nearest point of the path before the door (PAST before its line)
        to which free cycles, a ramp cycle, then 1 to SLOWED_BEFORE slowed ones
        (``Paces.pace``) cover the way, and from which slowed cycles until the hips are PAST
        beyond the line, a ramp cycle and free ones cover the way on to the goal (no ramp to
        the door, or from it, or either, where no such arrival is)."""
        path = candidate.path
        arcs = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        through = (path - self.door.centre) @ self.door.through
        if through.max() < PAST * self.size:
            return None
        past = arcs[int(np.argmax(through >= PAST * self.size))]
        # the slowed cycles from each point until past the door, and the way on from there
        needed = np.maximum(np.ceil((past - arcs) / self.slow - 1e-9), 1).astype(int)
        ahead = arcs[-1] - arcs
        before, free = range(1, SLOWED_BEFORE + 1), range(FREE_CYCLES + 1)
        for approach, onward in self.paces:  # ramped where the way allows
            ok = (through < -PAST * self.size) & approach.covered(arcs, before, free)
            for n in np.unique(needed[ok]):
                at = ok & (needed == n)
                ok[at] = onward.covered(ahead[at], (n, n + 1), free)
            if ok.any():
                break
        else:
            return None
        reachable = np.flatnonzero(ok)
        k = int(reachable[np.argmin(np.abs(reachable - candidate.arrival))])
        # to the arrival: free, the ramp, then slowed; on: slowed until past the door, the
        # ramp, then free
        to = approach.pace(arcs[k], before, free)
        on = onward.pace(ahead[k], (needed[k], needed[k] + 1), free)
        assert to is not None and on is not None  # (covered)
        ends = np.cumsum([0.0] + [c * stride for c, stride in to[::-1] + on])
        ends = ends + arcs[k] - ends[len(to)]
        ends[0], ends[-1] = 0.0, arcs[-1]
        strides = [stride for _, stride in to[::-1] + on]
        pieces = [(path_piece(path, arcs, a, b), x) for a, b, x in zip(ends, ends[1:], strides)]
        return replace(candidate, arrival=k), pieces

    def _arrival(self, candidate: Candidate) -> str:
        """Why walking on from the candidate's arrival would not let either hand open the door
        ('' when it would): straight cycles of the slowed stride walked on from there, a screen
        for the walk that follows the path from there; the hand that does first is tested
        first on the walk. Then the arm solved on the push: an elbow turning too fast there
        (or a hold then too brief) turns most walks down: where it keeps the hand on the door
        for less than SCREENED of the time the tries want, the walk is turned down."""
        door = self.door.seen_from(candidate.placement(self.travel))
        bones, spheres = self.straight[0], self.straight[1:]
        failed, holds = [], {}
        for side in self.hands:
            hold = holds[side] = self._hold(door, side, bones, *spheres)
            problem = hold.problem or self._brief(hold)
            if not problem:
                self.side = side
                break
            failed.append((problem, hold))
        else:
            return "on arrival, " + decisive(failed)
        if not self.pushing:  # (no push too brief to walk: the found hand's will do)
            return ""
        failed = []
        for side in sorted(self.arms, key=lambda side: side != self.side):
            hold, pushed, cause = self._pushing(door, side, bones, spheres, holds.get(side))
            kept = hold.held[1] - hold.held[0]
            if pushed is not None or kept >= SCREENED * self.pushing * self.fps - 1e-9:
                return ""
            failed.append((cause, hold))
        return "on arrival, " + decisive(failed)

    def _brief(self, hold: DoorHold) -> str:
        """Why the hand is on the door too briefly for the search's first tries ('' if not)."""
        if hold.held[1] - hold.held[0] < self.pushing * self.fps - 1e-9:
            return BRIEF % self.pushing
        return ""

    def _hold(
        self,
        door: Doorway,
        side: str,
        world_s,
        body,
        radii,
        owner,
        latest: int | None = None,
        smooth: bool = True,
    ) -> DoorHold:
        """The hand of `side` on `door` for bones (T, B, 4, 4) and their body spheres (T, P, 3)
        of `radii` (P,) and capsules `owner` (P,) (all in the door's frame): the spheres of
        that arm, which takes the handle, left out (`smooth` False: pushed at once, whatever
        `gathering` the search is at)."""
        arm, margin = self.arm_lengths[side], MARGIN * self.size
        if self._beyond_reach(world_s, side, door.handle, REACH * arm):
            return _failed(len(world_s), OUT_OF_REACH, however_pushed=True)
        others = ~self.arm_capsules[side][owner]
        return hold_door(
            door,
            self._shoulder(world_s, door, side),
            arm,
            self.fps,
            body[:, others],
            radii[others],
            margin,
            self.size,
            latest,
            self.gathering if smooth else None,
        )

    def _shoulder(self, world_s: np.ndarray, door: Doorway, side: str) -> np.ndarray:
        """``_reaching_shoulder`` toward `door`'s handle, worked out once per bones, doorway
        and side: `_pushing` asks `_hold` again for every release it tries, and `_arrival` asks
        for both sides, in any order. Held by identity (kept alive here, so never mistaken for
        another): the doorway is frozen, and no one writes into bones once made."""
        bones, seen, by_side = self._shoulders
        if bones is not world_s or seen is not door:
            by_side = {}
            self._shoulders = (world_s, door, by_side)
        if side not in by_side:
            by_side[side] = self._reaching_shoulder(world_s, side, door.handle)
        return by_side[side]

    def _trunk_depths(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(S, P) how deep the body on every other point (P, 2) of `path` enters each static
        mesh, a sphere as wide as the body's half width (`widths`) at the hips and at the
        shoulders, and those points."""
        seen, depths = self._depths_of
        if seen is path and depths is not None:  # the path `_blocked` saw goes on to `_screen`
            return depths
        along = path[::SCREEN_STEP]
        heights = (self.hip_height, self.shoulder_height)
        points = np.concatenate([np.c_[along, np.full(len(along), z)] for z in heights])
        world = points @ self.start[:3, :3].T + self.start[:3, 3]
        radii = np.repeat(self.widths, len(along))
        depth = self.obstacles.static_depths(world[None], radii)[:, 0]
        found = depth.reshape(len(depth), 2, len(along)).max(axis=1), along
        self._depths_of = (path, found)
        return found

    def _blocked(self, path: np.ndarray) -> np.ndarray | None:
        """The point (2,) of `path` where the trunk enters a static mesh deepest, if any."""
        depth, along = self._trunk_depths(path)
        if not depth.size or depth.max() <= 0:
            return None
        return along[int(np.argmax(depth.max(axis=0)))]

    def _screen(self, path: np.ndarray) -> str:
        """Why a path is not worth walking, from the path alone ('' when it may be): the trunk
        on the path would enter a mesh, or the path never passes within an arm and a shoulder
        of the handle. A heuristic: the walk keeps near its path, not on it."""
        depth, _ = self._trunk_depths(path)
        for k in range(len(depth)):  # the static obstacles come first in `names`
            if depth[k].max() > 0:
                return "passing '%s' too near to walk by" % self.obstacles.names[k]
        rise = self.door.handle[2] - self.shoulder_height
        reach = np.sqrt(max(max(self.arm_lengths.values()) ** 2 - rise**2, 0.0))
        gap = np.hypot(*(path - self.door.handle[:2]).T).min()
        if gap > reach + self.shoulder_width + self.stride / 4:
            return "out of the handle's reach"
        return ""

    def _reaches(self, side: str) -> list[tuple[int, tuple[int, ...], float]]:
        """(pivot bone, the bones it turns, the most it turns) of the joints that bring the
        `side` shoulder toward the door before the arm reaches: the trunk leaning about the
        spine, then the clavicle turning forward."""
        return [r for r in (self.trunk, self.clavicles[side]) if r[1]]

    def _beyond_reach(self, world_s: np.ndarray, side: str, toward, reach: float) -> bool:
        """Whether `toward` (3,) is farther than `reach` from the `side` shoulder of bones (N, B,
        4, 4) on every frame however the trunk and clavicle turn it (``_reaching_shoulder``): a
        turn by at most `angle` about a pivot `r` away moves it at most 2 r sin(angle / 2), so
        the handle is out of reach without the turns worked out."""
        shoulder = world_s[:, self.arms[side].upper, :3, 3]
        moved = np.zeros(len(world_s))
        for pivot, _, angle in self._reaches(side):
            r = np.linalg.norm(shoulder - world_s[:, pivot, :3, 3], axis=-1)
            moved += (r + moved) * 2 * np.sin(angle / 2)
        gap = np.linalg.norm(shoulder - toward, axis=-1) - moved
        return bool(gap.min() > reach + 1e-6)

    def _reaching_shoulder(self, world_s: np.ndarray, side: str, toward) -> np.ndarray:
        """(N, 3) the `side` shoulder of bones (N, B, 4, 4) with the trunk and the clavicle
        turned toward `toward` (3,) as far as they go (``_reaching`` at full weight)."""
        upper = self.arms[side].upper
        shoulder = world_s[:, upper, :3, 3]
        pivots = {p: world_s[:, p, :3, 3] for p, _, _ in self._reaches(side)}
        for pivot, bones, angle in self._reaches(side):
            at = pivots[pivot]
            axis, theta = lean_axis_angle(shoulder, at, toward, angle)
            for p in pivots:
                if p != pivot and p in bones:  # (a pivot carried by this turn)
                    pivots[p] = at + turned_vectors(pivots[p] - at, axis, theta)
            shoulder = at + turned_vectors(shoulder - at, axis, theta)
        return shoulder

    def _reaching(self, world_s: np.ndarray, arm, weight: np.ndarray, handle) -> np.ndarray:
        """Bones (N, B, 4, 4) with the trunk and the pushing arm's clavicle turned toward the
        `handle` (3,), `weight` (N,) of the way: the shoulder that reaches."""
        for pivot, bones, angle in self._reaches(arm.side):
            world_s = lean_trunk(world_s, bones, pivot, arm.upper, handle, angle, weight)
        return world_s

    def _within_reach(self, leaned: np.ndarray, arm, hold: DoorHold, first: int) -> np.ndarray:
        """(N, 3) `hold`'s palm targets on frames `first`.. of bones `leaned` (N, B, 4, 4; the
        trunk and clavicle turned as far as the arm's weight turns them), those before the grab
        and after the release drawn toward the shoulder to within REACH of the arm, smoothly
        (as they near it the arm stretches out toward them, never snapping straight: a target
        crossing the arm's full length turns the elbow without limit there)."""
        target = hold.target[first : first + len(leaned)].copy()
        shoulder = leaned[:, arm.upper, :3, 3]
        rel = target - shoulder
        d = np.linalg.norm(rel, axis=-1)
        frames = first + np.arange(len(leaned))
        reach = REACH * self.arm_lengths[arm.side]
        for held, outside in zip(hold.held, (frames < hold.held[0], frames > hold.held[1])):
            k = held - first
            if not 0 <= k < len(d) or not outside.any():
                continue
            near = min(d[k], reach - 1e-3 * self.size)  # as far as it is at the grab/release
            soft = near + (reach - near) * np.tanh((d - near) / (reach - near))
            scale = np.where(outside & (d > near), soft / np.maximum(d, 1e-12), 1.0)
            target = np.where(outside[:, None], shoulder + rel * scale[:, None], target)
        return target

    def _pushed(self, arm, world_s: np.ndarray, hold: DoorHold, handle):
        """((weight, bones (N, B, 4, 4) with the arm solved, fastest elbow rad/s), -1) of the arm
        on `hold`'s targets, eased in and out over EASE, or twice as long where the elbow would
        turn faster than ELBOW times the capture's; (None, the first frame it turns faster from,
        eased over EASE) when it turns faster either way."""
        fast = -1
        for ease in (EASE, 2 * EASE):
            weight = reach_weights(len(world_s), hold.held, round(ease * self.fps))
            # solved on the frames the arm reaches on and one either side (for their elbow
            # rates): elsewhere the trunk and the arm keep the walk's pose
            reaching = np.flatnonzero(weight > 0)
            span = slice(max(reaching[0] - 1, 0), reaching[-1] + 2)
            leaned = self._reaching(world_s[span], arm, weight[span], handle)
            target = self._within_reach(leaned, arm, hold, span.start)
            part = solve_arm(arm, leaned, target, weight[span], self.grip)
            pushing = (weight[1:] > 0) | (weight[:-1] > 0)  # (the chain's own joins aside)
            rates = np.zeros(len(world_s) - 1)
            rates[span.start : span.start + len(part.world) - 1] = elbow_rates(
                arm, part.world, self.fps
            )
            rates = np.where(pushing, rates, 0.0)
            if rates.max() <= ELBOW * self.elbow:
                solved = world_s.copy()
                solved[span] = part.world
                return (weight, solved, float(rates.max())), -1
            fast = int(np.argmax(rates > ELBOW * self.elbow)) if fast < 0 else fast
        return None, fast

    def _pushing(self, door: Doorway, side: str, world_s: np.ndarray, spheres, hold=None):
        """(hold, (weight, solved bones, fastest elbow), '') of the `side` hand pushing `door`
        open for bones `world_s` (N, B, 4, 4) and their spheres, or (hold, None, why not).
        `hold`: its ``_hold`` at the search's `gathering`, if found already."""
        arm = self.arms[side]
        hold = self._hold(door, side, world_s, *spheres) if hold is None else hold
        smooth = True
        retry = hold.problem and not hold.however_pushed and self.gathering is not None
        if retry:  # walked: a push at once will do
            hold, smooth = self._hold(door, side, world_s, *spheres, smooth=False), False
        cause = hold.problem or self._brief(hold)
        if cause:
            return hold, None, cause
        # a push followed through that turns the elbow too fast lets go before the frame it
        # does (the door's free swing permitting), as late as the elbow allows
        pushed, fast = self._pushed(arm, world_s, hold, door.handle)
        while pushed is None and fast > hold.held[0]:
            latest = min(fast, hold.held[1]) - 1
            shorter = self._hold(door, side, world_s, *spheres, latest=latest, smooth=smooth)
            if shorter.problem or shorter.held == hold.held:
                break
            hold = shorter
            if self._brief(hold):  # (once let go earlier, no later release follows: too brief)
                return hold, None, CUT_SHORT
            pushed, fast = self._pushed(arm, world_s, hold, door.handle)
        if pushed is None:
            return hold, None, ELBOW_FAST
        return hold, pushed, ""

    def test(self, schedule, world: np.ndarray) -> tuple[DoorPlan | None, str]:
        """(plan, '') when the chained frames' bones (T, B, 4, 4, world) of `schedule` reach
        the handle with either hand, which walks the door open ahead of the body, and stay
        clear of every mesh, else (None, cause) of the hand that came closest."""
        world_s = self.to_start @ world
        spheres = self.capsules.spheres(world_s)
        failed = []
        for side in sorted(self.arms, key=lambda side: side != self.side):
            # (the hand the arrival's screen found first)
            hold, pushed, cause = self._pushing(self.door, side, world_s, spheres)
            if pushed is None:
                failed.append((cause, hold))
                continue
            weight, solved, elbow = pushed
            hold = replace(hold, weight=weight)
            centres, radii, owner = self.capsules.spheres(solved)
            centres = centres @ self.start[:3, :3].T + self.start[:3, 3]
            skip = (hold.weight[:, None] > 0) & self.held_capsules[side][owner][None]
            depths = self.obstacles.depths(centres, radii, hold.swing, skip)
            worst = depths.max(axis=(1, 2))
            k = int(np.argmax(worst))
            if worst[k] <= PENETRATION * self.size:
                world = self.start @ solved
                return DoorPlan(tuple(schedule), world, hold, side, float(worst[k]), elbow), ""
            failed.append((HITTING % self.obstacles.names[k], hold, float(worst[k])))
        return None, decisive(failed)


@dataclass(frozen=True)
class DoorFound:
    """The first feasible walk of `search_door`: its plan, its frames as `chain` made them, on
    which try (and how many were walked), the rejections by cause, and the times (s)."""

    plan: DoorPlan
    poses: list
    tries: int
    walked: int
    rejections: Counter
    seconds: float  # paths, walks and tests until the first feasible one
    verify_seconds: float  # that walk's frames made by `chain` and tested again
    processor_seconds: float = 0.0  # `seconds` in processor time (what load does not inflate)


def search_door(
    search: DoorSearch,
    chain: Callable[[Sequence], list],
    seed: int = 1,
    tries: int = TRIES,
    progress: Callable[[int, int], None] | None = None,
) -> DoorFound:
    """The first of `tries` random walks (`seed`) that opens the door and stays clear of the
    meshes, on the fast chain (`cycle_bodies`) and again on the frames `chain(schedule)` makes
    (poses with `.world`: the legs solved, as they are baked). MobilityError when none is.
    `progress(done, total)` is called before every try."""
    rng = np.random.default_rng(seed)
    rejections: Counter = Counter()
    started, processor = time.perf_counter(), time.process_time()
    for attempt in range(1, tries + 1):
        if progress is not None:
            progress(attempt - 1, tries)
        # the hand in time to push the door open from rest smoothly, else (after
        # SMOOTH_TRIES) in time to push it as fast as the body needs
        search.gathering = GATHERING if attempt <= SMOOTH_TRIES else None
        search.pushing = PUSHING if attempt <= PUSHING_TRIES else 0.0
        search.off_full_steps = attempt > PUSHING_TRIES
        schedule, cause = search.walk(rng)
        if schedule is None:
            rejections[cause] += 1
            continue
        world = search.carry @ cycle_bodies(search.controller, search.closure, schedule)
        candidate, cause = search.test(schedule, world)
        if candidate is None:
            rejections[cause] += 1
            continue
        searched = time.perf_counter() - started
        processed = time.process_time() - processor
        # the walk as it will be baked (legs solved): tested again
        checking = time.perf_counter()
        poses = chain(schedule)
        plan, cause = search.test(schedule, np.array([p.world for p in poses]))
        if plan is None:
            rejections[cause + " once the legs are solved"] += 1
            continue
        verify = time.perf_counter() - checking
        return DoorFound(
            plan, poses, attempt, search.walked, rejections, searched, verify, processed
        )
    (commonest, most), *others = rejections.most_common()
    summary = ", ".join("%d %s" % (n, c) for c, n in others)
    raise MobilityError(
        "no feasible walk through '%s' in %d tries, the commonest reason (%d of them): %s%s; "
        "nothing was baked. Widen the doorway, move obstacles away or move the goal further "
        "beyond the door"
        % (search.door_name, tries, most, commonest, " (then: %s)" % summary if others else "")
    )
