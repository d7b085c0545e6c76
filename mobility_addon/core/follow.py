"""Follow a curve with one controller's dark-blue steps (pure pursuit).

The paper's door planner walks generated paths with the mobility controller, "the
coverage-quality map ... used to control the maximum curvature accepted by the generated paths,
such that the forward walking motion stays in its high-quality dark blue region", and turning
deformations keep the path "closely followed". Here the walk goes along a polyline cycle by
cycle: each cycle's parameters land its end on the curve one stride ahead, facing along it (the
exact inverse), when that step is dark blue; where the curve is sharper than the controller can
walk in dark blue, the cycle ends as close to that goal as the dark-blue region allows, the walk
rejoins the curve further on, and the stretch where it strayed is recorded as a departure.

Placements are (x right, y forward, yaw) in the controller's start frame, metres and radians,
yaw 0 facing +y and positive to the left (as ``planner``). No bpy.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass

import numpy as np

from .errors import MobilityError
from .planner import StepSet, compose, relative
from .rotations import steady_arctan2, turn_angle

SEARCH_STEPS = 4  # halvings towards an out-of-bounds goal: within 1/16 of the way to it
SEARCH_BATCH = 2  # halvings solved ahead (every way they may go) and checked at once
SHORTER = 4  # strides tried, from the full one down to the shortest, before leaving the curve
PATH_SAMPLES = 8  # points per cycle of the estimated ground path, to measure departures
DEPARTURE = 0.1  # of the stride: a walk farther than this from its curve departs from it
# An arc whose parameters are within this many grid steps of a dark-blue sample on every axis
# is taken as likely dark blue (the sample's halvings then wait for it to fail): on the sample
# walk the dark-blue arcs were 0.5-0.7 grid steps from one, the others 0.9-1.6. Only the
# quality evaluations' grouping depends on it, never the walk.
AMONG_SAMPLES = 0.75


@dataclass(frozen=True)
class Departure:
    """Where the walk strays from the curve by more than the tolerance: from arc length
    `start` to `end` (m along the curve), farthest (`distance`, m) at arc length `at`, whose
    curve point is `point` (x, y in the start frame)."""

    start: float
    end: float
    at: float
    point: tuple[float, float]
    distance: float


@dataclass(frozen=True)
class FollowResult:
    """The walk: one (stretch, turn, orientation) per cycle, ready for ``generate_steps(...,
    at_once=True)`` (each cycle's parameters from its first frame, so the chain ends exactly on
    `placements`; the streamer's eased ``run`` strays from them, 0.3 m over a 9 m S), the
    cycle ends, the departures of the estimated ground path and the planning time."""

    schedule: tuple[tuple[float, ...], ...]  # (stretch m, turn rad, orientation rad) per cycle
    placements: np.ndarray  # (K + 1, 3) the start and every cycle's end
    departures: tuple[Departure, ...]
    seconds: float
    length: float  # the curve's arc length, m
    reached: float  # arc length of the walk's end on the curve, m


class Polyline:
    """A floor curve (P, 2) by arc length: points, headings and projections."""

    def __init__(self, points):
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
            raise MobilityError("a curve is a list of finite (x, y) points")
        keep = np.concatenate([[True], np.hypot(*np.diff(points, axis=0).T) > 1e-9])
        points = points[keep]  # repeated points have no direction
        if len(points) < 2:
            raise MobilityError("a curve needs at least two distinct points")
        self.points = points
        step = np.diff(points, axis=0)
        self.arc = np.concatenate([[0.0], np.cumsum(np.hypot(*step.T))])
        self.length = float(self.arc[-1])
        self._middle = (self.arc[:-1] + self.arc[1:]) / 2
        self._yaw = np.unwrap(steady_arctan2(-step[:, 0], step[:, 1]))

    def at(self, s) -> np.ndarray:
        """(..., 2) points at arc lengths `s` (clamped to the curve)."""
        s = np.clip(s, 0.0, self.length)
        return np.stack([np.interp(s, self.arc, self.points[:, k]) for k in (0, 1)], axis=-1)

    def heading(self, s) -> np.ndarray:
        """Yaw of the curve's direction at arc lengths `s`: each segment's direction holds at
        its middle (a tessellated arc's tangent there), interpolated in between, so the
        corners of a poly curve turn over the segments that meet there."""
        return np.interp(s, self._middle, self._yaw)

    def project(self, xy: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
        """(arc length, distance) of the curve point nearest to `xy` between arc lengths lo and
        hi: a window, so that a curve passing near itself is not mistaken for its other leg."""
        s = np.clip(self._nearest(xy), lo, hi)  # segments outside offer their nearest allowed point
        gap = np.hypot(*(self.at(s) - xy).T)
        k = int(np.argmin(gap))
        return float(s[k]), float(gap[k])

    def project_path(self, path: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray]:
        """(Q,) arc lengths and distances of the points of `path` (Q, 2) projected in order,
        each as ``project`` within `window` metres back or ahead of the last one's (the
        first's, of arc length 0). Every segment's nearest point is found for all points at
        once; in order, each point takes its nearest segment point inside its window, or a
        window end where segments lie outside it and that end is nearer."""
        nearest = self._nearest(path)  # (Q, S)
        gaps = np.hypot(*np.moveaxis(self.at(nearest) - path[:, None], -1, 0))
        order = np.argsort(gaps, axis=1, kind="stable").tolist()
        below, above = nearest.min(axis=1).tolist(), nearest.max(axis=1).tolist()
        nearest_rows, gap_rows = nearest.tolist(), gaps.tolist()
        arc, points = self.arc.tolist(), self.points.tolist()

        def point_at(s: float) -> tuple[float, float]:  # ``at`` for one arc length, unvectorised
            s = min(max(s, 0.0), self.length)
            j = min(max(bisect.bisect_right(arc, s) - 1, 0), len(arc) - 2)
            u = (s - arc[j]) / (arc[j + 1] - arc[j])
            (ax, ay), (bx, by) = points[j], points[j + 1]
            return ax + u * (bx - ax), ay + u * (by - ay)

        arcs, out = np.empty(len(path)), np.empty(len(path))
        last = 0.0
        for q, (x, y) in enumerate(path.tolist()):
            lo, hi = last - window, last + window
            s_row = nearest_rows[q]
            k = next((k for k in order[q] if lo <= s_row[k] <= hi), None)
            # in the order of the segments, as ``project`` takes the first of equal distances
            options = [(math.dist(point_at(lo), (x, y)), lo)] if below[q] < lo else []
            options += [(gap_rows[q][k], s_row[k])] if k is not None else []
            options += [(math.dist(point_at(hi), (x, y)), hi)] if above[q] > hi else []
            out[q], last = min(options, key=lambda option: option[0])
            arcs[q] = last
        return arcs, out

    def _nearest(self, xy: np.ndarray) -> np.ndarray:
        """(..., S) the arc length of each segment's point nearest to points `xy` (..., 2)."""
        a, b = self.points[:-1], self.points[1:]
        seg = b - a
        t = np.clip(((xy[..., None, :] - a) * seg).sum(-1) / (seg * seg).sum(-1), 0.0, 1.0)
        return self.arc[:-1] + t * (self.arc[1:] - self.arc[:-1])


@dataclass(frozen=True)
class Gait:
    """What the follower reads off a step set: the undeformed stride (m), the longest and
    shortest dark-blue strides, how far the walk's travel heads off its facing at the cycle
    ends (rad; the pelvis turns with the gait) and the range of dark-blue turns (rad)."""

    stride: float
    longest: float
    shortest: float
    travel: float
    turns: tuple[float, float]

    @classmethod
    def of(cls, step_set: StepSet) -> Gait:
        chord = np.hypot(*step_set.moves[:, :2].T)
        least = int(np.argmin(np.abs(step_set.params / step_set.scale).sum(axis=1)))
        x, y, yaw = step_set.moves[least]
        # stretch adds its metres to the path: the least deformed step less its stretch
        return cls(
            stride=float(chord[least] - step_set.params[least, 0]),
            longest=float(chord.max()),
            shortest=float(chord.min()),
            travel=float(np.arctan2(-x, y) - yaw / 2),  # an arc's chord halves its turn
            turns=(float(step_set.params[:, 1].min()), float(step_set.params[:, 1].max())),
        )


def sharpest_radius(step_set: StepSet) -> float:
    """The smallest radius (m) the controller walks in dark blue: over its dark-blue steps that
    walk forward (no final orientation of their own, so the body turns with its path), the
    circle that repeating a step walks, chord over twice the sine of half its turn (about
    stride over turn per step). Infinite when no forward step turns."""
    params, moves = step_set.params, step_set.moves
    if not len(params):
        return float("inf")
    forward = np.abs(params[:, 2]) <= np.abs(params[:, 2]).min() + 1e-9
    chord = np.hypot(*moves[forward, :2].T)
    half = np.abs(np.sin(moves[forward, 2] / 2))
    turning = half > 1e-9
    return float((chord[turning] / (2 * half[turning])).min()) if turning.any() else float("inf")


def _halvings(step_set: StepSet, near, way, low: float, high: float, guess, depth: int):
    """{outcomes: (fraction, move, params or None)} of the next `depth` halvings of the way
    (fractions low..high of the move `way` from `near`), every way they may go: `outcomes`
    is the halvings before (True: dark blue), each solved from the last dark-blue parameters
    on its way, as halving one at a time solves it."""
    nodes = {}
    todo: list[tuple[tuple[bool, ...], float, float, np.ndarray | None]] = [((), low, high, guess)]
    while todo:
        outcomes, low, high, guess = todo.pop()
        mid = (low + high) / 2
        goal = compose(near, mid * way)
        params = step_set.solve(goal, guess)
        nodes[outcomes] = (mid, goal, params)
        if len(outcomes) + 1 < depth:
            todo.append((outcomes + (False,), low, mid, guess))
            if params is not None:
                todo.append((outcomes + (True,), mid, high, params))
    return nodes


class _Toward:
    """From a dark-blue move `near` (reached by `params`), halving the way towards the move `far`
    for as long as the exact inverse stays dark blue (``result``: (params, move); None when
    `near` is not dark blue after all: `checked` False, it is checked with the first
    halvings). The halvings are solved SEARCH_BATCH at a time every way they may go, and checked
    in one quality evaluation (``rows``, then ``take`` their validity), so that they take fewer
    evaluations than one each; the rows of several searches may share one evaluation."""

    ROUNDS = SEARCH_STEPS // SEARCH_BATCH

    def __init__(self, step_set: StepSet, near, params, far, checked: bool = True):
        self.step_set, self.near, self.params = step_set, near, params
        self.best, self.low, self.high = (params, near), 0.0, 1.0
        self.way = relative(near, far)
        self.checked, self.rounds = checked, 0
        self.done, self.result = False, None
        self._solve_round()

    def _solve_round(self) -> None:
        self.nodes = _halvings(
            self.step_set, self.near, self.way, self.low, self.high, self.best[0], SEARCH_BATCH
        )
        self.solved = [key for key, node in self.nodes.items() if node[2] is not None]
        self.rows = [self.nodes[key][2] for key in self.solved]
        if not self.checked:
            self.rows.append(self.params)

    def take(self, valid) -> None:
        """This round's rows' validity: the halvings go on (the next round's rows solved), or
        the search is ``done``."""
        if not self.checked and not valid[-1]:
            self.done = True
            return
        self.checked, known = True, dict(zip(self.solved, valid))
        outcomes = ()
        for _ in range(SEARCH_BATCH):
            mid, goal, found = self.nodes[outcomes]
            ok = known.get(outcomes, False)
            if ok:
                self.low, self.best = mid, (found, goal)
            else:
                self.high = mid
            outcomes += (ok,)
        self.rounds += 1
        if self.rounds == self.ROUNDS:
            self.done, self.result = True, self.best
        else:
            self._solve_round()

    def run(self):
        """The rest of the search, a quality evaluation a round: its result."""
        while not self.done:
            self.take(self.step_set.valid_many(np.array(self.rows).reshape(-1, 3)))
        return self.result


class _Closest:
    """A dark-blue step ending as close to `wanted` as the region allows, when the exact one is
    not dark blue (``result``: (params, move)). First the pure-pursuit arc: onto the same point
    with no orientation of its own (arriving turned as much as its path), turned towards the
    wanted facing as far as dark blue allows (``_Toward``); when even that arc is not dark
    blue, the dark-blue sample ending nearest (position, and heading weighed as the stride's
    arc), moved towards `wanted` as far as dark blue allows. When the arc's parameters lie
    outside the dark-blue samples' grid cells (``_among_samples``), it is likely not dark
    blue: the sample's first halvings are solved beside the arc's and checked in the same
    evaluation (``rows``, then ``take``), as a quality evaluation costs several solves."""

    def __init__(self, step_set: StepSet, wanted: np.ndarray, gait: Gait):
        self.step_set, self.wanted = step_set, wanted
        x, y = wanted[:2]
        arc = np.array([x, y, 2 * (np.arctan2(-x, y) - gait.travel)])  # its chord halves its turn
        params = step_set.solve(arc, None)
        self.arc = None if params is None else _Toward(step_set, arc, params, wanted, False)
        moves = step_set.moves
        heading = np.abs(turn_angle(moves[:, 2] - wanted[2]))
        gap = np.hypot(*(moves[:, :2] - wanted[:2]).T) + gait.stride * heading / np.pi
        self.nearest = int(np.argmin(gap))
        self.sample = None
        if params is None or not _among_samples(step_set, params):
            self.sample = self._sample()
        self.rows = (self.arc.rows if self.arc else []) + (self.sample.rows if self.sample else [])

    def _sample(self) -> _Toward:
        k = self.nearest  # a dark-blue sample is not checked again
        return _Toward(self.step_set, self.step_set.moves[k], self.step_set.params[k], self.wanted)

    def take(self, valid):
        """The result, from the validity of ``rows`` (and further evaluations)."""
        valid = list(valid)
        if self.arc is not None:
            first = len(self.arc.rows)
            self.arc.take(valid[:first])
            valid = valid[first:]
            found = self.arc.run()
            if found is not None:
                return found
        if self.sample is None:
            self.sample = self._sample()
            valid = self.step_set.valid_many(np.array(self.sample.rows).reshape(-1, 3))
        self.sample.take(valid)
        found = self.sample.run()
        assert found is not None  # a dark-blue sample is found
        return found


def _among_samples(step_set: StepSet, params: np.ndarray) -> bool:
    """Whether a dark-blue sample lies within ``AMONG_SAMPLES`` grid steps of `params` on
    every axis (the step of each axis: the smallest gap between the samples' values on it),
    as the parameters of a dark-blue step mostly are."""
    step = step_set.__dict__.get("_grid_step")
    if step is None:
        step = np.array([
            np.diff(np.unique(axis)).min(initial=np.inf) for axis in step_set.params.T
        ])  # fmt: skip
        step_set.__dict__["_grid_step"] = step  # a cache on the frozen set, not a field
    near = np.abs(step_set.params - params) <= AMONG_SAMPLES * step
    return bool(near.all(axis=1).any())


class _OffStep:
    """A cycle from `state` (at arc length `arc`) whose full step onto the curve (to
    `goal(arc + step)`; solved as `full`, or None when it does not solve) is not dark blue: a
    shorter step that still lands on the curve, else the closest dark-blue step (``_Closest``).
    The shorter steps and the closest step's first halvings are solved up front and checked in
    one evaluation (``rows``, then ``take``: (params, move)), which may be another's too."""

    def __init__(self, step_set: StepSet, gait: Gait, state, goal, arc, step, guess, full):
        self.step_set = step_set
        self.solved: list[tuple[np.ndarray, np.ndarray]] = []
        if full is None or not gait.turns[0] <= full[1] <= gait.turns[1]:
            # a bend sharper than the turns of dark blue may be walked in shorter steps that
            # still land on the curve (a shorter step turns less); solved up to the first whose
            # turn is within dark blue's (the last tried)
            tried = []
            lengths = np.linspace(step, gait.shortest, SHORTER)[1:] if step > gait.shortest else []
            for length in lengths:
                wanted = relative(state, goal(arc + length))
                tried.append((step_set.solve(wanted, guess), wanted))
                if tried[-1][0] is not None and gait.turns[0] <= tried[-1][0][1] <= gait.turns[1]:
                    break  # dark blue or not, the turn is not what leaves it
            self.solved = [pair for pair in tried if pair[0] is not None]
        # else sharper than the bound: as close to the full step as it allows
        self.closest = _Closest(step_set, relative(state, goal(arc + step)), gait)
        self.rows = [p for p, _ in self.solved] + self.closest.rows

    def take(self, valid):
        """(params, move), from the validity of ``rows`` (and further evaluations)."""
        for (params, wanted), ok in zip(self.solved, valid):
            if ok:
                return params, wanted
        return self.closest.take(valid[len(self.solved) :])

    def run(self):
        return self.take(self.step_set.valid_many(np.array(self.rows).reshape(-1, 3)))


def estimated_path(placements: np.ndarray, travel: float, samples: int = PATH_SAMPLES):
    """(K * samples + 1, 2) ground path through cycle ends (K + 1, 3): each cycle a circular
    arc leaving its start along the walk's travel (facing + `travel`) and ending on the next
    placement, as a turned cycle bends its path."""
    p0, p1 = placements[:-1, :2], placements[1:, :2]
    yaw = placements[:-1, 2] + travel
    d = np.stack([-np.sin(yaw), np.cos(yaw)], -1)  # the travel direction
    n = np.stack([-d[:, 1], d[:, 0]], -1)  # its left
    chord = p1 - p0
    length = np.hypot(*chord.T)
    alpha = np.arctan2((n * chord).sum(-1), (d * chord).sum(-1))  # chord off the travel
    arc = length / np.sinc(alpha / np.pi)  # arc length of that circle
    kappa = 2 * alpha / np.maximum(arc, 1e-12)
    u = arc[:, None] * (np.arange(1, samples + 1) / samples)[None]  # (K, samples)
    along = u * np.sinc(kappa[:, None] * u / np.pi)  # sin(k u) / k
    side = kappa[:, None] * u**2 / 2 * np.sinc(kappa[:, None] * u / (2 * np.pi)) ** 2
    pts = p0[:, None] + along[..., None] * d[:, None] + side[..., None] * n[:, None]
    return np.concatenate([placements[:1, :2], pts.reshape(-1, 2)])


def departures(
    curve: Polyline, path: np.ndarray, tolerance: float, window: float
) -> tuple[np.ndarray, np.ndarray, tuple[Departure, ...]]:
    """Each point of a walked ground path (Q, 2) against the curve: its arc length and distance
    (projected in order, at most `window` metres back or ahead of the last point's, so the walk
    is matched to the part of the curve it is on), and the runs farther than `tolerance`."""
    arcs, gaps = curve.project_path(path, window)
    out = []
    away = gaps > tolerance
    edges = np.flatnonzero(np.diff(np.concatenate([[0], away.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        k = a + int(np.argmax(gaps[a:b]))
        point = curve.at(arcs[k])
        out.append(
            Departure(
                start=float(arcs[a]),
                end=float(arcs[b - 1]),
                at=float(arcs[k]),
                point=(float(point[0]), float(point[1])),
                distance=float(gaps[k]),
            )
        )
    return arcs, gaps, tuple(out)


def follow_path(
    points,
    step_set: StepSet,
    start=(0.0, 0.0, 0.0),
    lookahead: float | None = None,
    tolerance: float | None = None,
    checked: bool = True,
) -> FollowResult:
    """Walk along the polyline `points` (P, 2) from its start, cycle by cycle, starting at the
    placement `start`; each cycle ends `lookahead` metres further along the curve (default: the
    controller's own stride, evened out so the last cycle ends on the curve's end) facing along
    it, in dark blue. Departures are where the estimated ground path strays farther than
    `tolerance` (default: DEPARTURE of the stride) from the curve. `checked` False: the cycles
    taking their full step are taken unchecked (the caller checks them, with others, in one
    quality evaluation: ``StepSet.valid_many``; where one is not dark blue, it walks again
    checked)."""
    started = time.perf_counter()
    curve = Polyline(points)
    if not len(step_set.params):
        raise MobilityError("'%s' has no dark-blue steps to follow a curve with" % step_set.name)
    gait = Gait.of(step_set)
    stride = float(lookahead) if lookahead else gait.stride
    if not stride > 0:
        raise MobilityError("the lookahead must be a positive distance (got %r)" % lookahead)
    longest = max(gait.longest, stride)
    tolerance = DEPARTURE * gait.stride if tolerance is None else tolerance

    def curve_goal(at: float) -> np.ndarray:
        """The placement on the curve at arc length `at`, travelling along it."""
        return np.array([*curve.at(at), curve.heading(at) - gait.travel])

    state = np.asarray(start, dtype=float)
    arc, _ = curve.project(state[:2], 0.0, stride)
    schedule: list[tuple[float, ...]] = []
    placements: list[np.ndarray] = [state]
    arcs: list[float] = [arc]  # arcs[k]: where cycle k starts on the curve
    cycles = int(2 * curve.length / gait.shortest) + 8  # departures need a few more
    # Optimistic: a cycle whose full step solves takes it unchecked; the unchecked cycles are
    # checked together (one quality evaluation of many costs little more than of one) before
    # any other work and at the end. From the first that is not dark blue the walk goes on
    # again, knowing that cycle's full step is not: the same walk as checking every cycle.
    unchecked = 0
    refused: np.ndarray | None = None
    # the off-step of the cycle the walk goes on from, solved and checked with the check that
    # refused its full step: (that cycle, its search, the validity of the search's rows)
    prepared: tuple[int, _OffStep, np.ndarray] | None = None

    def step_from(at: float) -> tuple[float, int]:
        """(the step along the curve, the cycles left) of a cycle starting at arc length
        `at`: evened out so the last cycle ends on the curve's end."""
        remaining = curve.length - at
        left = max(int(np.ceil(remaining / longest)), round(remaining / stride), 1)
        return remaining / left, left

    def rolled_back() -> bool:
        """Check the unchecked cycles; from the first not dark blue, undo the walk. The first
        of them likely not dark blue (its parameters off the dark-blue samples' grid:
        ``_among_samples``) has its off-step solved now and checked with them."""
        nonlocal unchecked, refused, state, arc, prepared
        if not unchecked or not checked:
            return False
        first, unchecked = len(schedule) - unchecked, 0
        rows = [np.array(p) for p in schedule[first:]]
        likely = next((j for j, p in enumerate(rows) if not _among_samples(step_set, p)), None)
        off = None
        if likely is not None:
            j = first + likely
            guess = np.array(schedule[j - 1]) if j else None
            off = _OffStep(step_set, gait, placements[j], curve_goal, arcs[j],
                           step_from(arcs[j])[0], guess, rows[likely])  # fmt: skip
        valid = step_set.valid_many(np.array(rows + (off.rows if off else [])).reshape(-1, 3))
        valid, known = valid[: len(rows)], valid[len(rows) :]
        if valid.all():
            return False
        k = first + int(np.argmin(valid))
        if off is not None and likely is not None and k == first + likely:
            prepared = (k, off, known)
        refused = np.array(schedule[k])
        del schedule[k:], placements[k + 1 :], arcs[k + 1 :]
        state, arc = placements[k], arcs[k]
        return True

    while True:
        remaining = curve.length - arc
        if len(schedule) >= cycles or remaining < gait.shortest / 2:
            if rolled_back():
                continue
            break
        step, left = step_from(arc)
        wanted = relative(state, curve_goal(arc + step))
        # along a curve one cycle's parameters are close to the last one's
        guess = np.array(schedule[-1]) if schedule else None
        known = refused is not None  # this cycle's full step, found not dark blue
        full, refused = refused if known else step_set.solve(wanted, guess), None
        if full is not None and not known:
            params, move = full, wanted
            unchecked += 1
        elif not known and rolled_back():
            continue
        elif prepared is not None and prepared[0] == len(schedule):  # solved, checked already
            params, move = prepared[1].take(prepared[2])
        else:
            params, move = _OffStep(step_set, gait, state, curve_goal, arc, step, guess, full).run()
        prepared = None
        state = compose(state, move)
        schedule.append(tuple(float(v) for v in params))
        placements.append(state)
        ahead, _ = curve.project(state[:2], arc, arc + 2 * longest)
        arcs.append(ahead)
        if ahead - arc < 1e-3 and left == 1:  # the end is out of any dark-blue step's reach
            if rolled_back():
                continue
            break
        arc = ahead
    placed = np.array(placements)
    path = estimated_path(placed, gait.travel)
    _, _, found = departures(curve, path, tolerance, stride)
    return FollowResult(
        schedule=tuple(schedule),
        placements=placed,
        departures=found,
        seconds=time.perf_counter() - started,
        length=curve.length,
        reached=arc,
    )


def unfollowed(result: FollowResult, points, step_set: StepSet) -> str | None:
    """Why the walk `result` (``follow_path`` of `points` with `step_set`) does not follow its
    curve, or None when it does: it follows when its last cycle ends within half a stride of
    the curve's end (departures on the way, where it rejoins, are reported, not refused).
    Otherwise it would wander: the reason names where it loses the curve, the step it needs
    there (one stride on along the curve, facing along it), the nearest dark-blue step to
    that, and how far along the curve it can walk."""
    curve = Polyline(points)
    gait = Gait.of(step_set)
    miss = float(np.hypot(*(result.placements[-1, :2] - curve.points[-1])))
    if miss <= gait.stride / 2:
        return None
    # where it loses the curve: where it strays for good, else where it stops getting on
    lost = result.departures[-1].start if result.departures else result.reached
    near = result.placements[:-1, :2] - curve.at(lost)
    state = result.placements[int(np.argmin(np.hypot(*near.T)))]
    on = min(lost + gait.stride, curve.length)
    wanted = relative(state, np.array([*curve.at(on), curve.heading(on) - gait.travel]))
    moves = step_set.moves
    heading = np.abs(turn_angle(moves[:, 2] - wanted[2]))
    gap = np.hypot(*(moves[:, :2] - wanted[:2]).T)
    k = int(np.argmin(gap + gait.stride * heading / np.pi))  # as ``_Closest`` weighs them
    turns = np.degrees(moves[:, 2])
    return (
        "%.2f m along it (of %.2f m) the next cycle should end %.2f m ahead and %+.2f m to the "
        "right, turned %+.0f deg, and no dark-blue step does: the nearest ends %.2f m and %.0f "
        "deg from that (this walk's dark-blue steps turn %+.0f to %+.0f deg a cycle, strides "
        "%.2f to %.2f m). Walked anyway it would end %.2f m from the curve's end after %d "
        "cycles. It can follow the curve up to %.2f m"
        % (
            lost,
            curve.length,
            wanted[1],
            wanted[0],
            math.degrees(wanted[2]),
            gap[k],
            math.degrees(heading[k]),
            turns.min(),
            turns.max(),
            gait.shortest,
            gait.longest,
            miss,
            len(result.schedule),
            lost,
        )
    )
