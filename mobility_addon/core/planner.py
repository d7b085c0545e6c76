"""Plan steps to a placement: the fewest chained steps, each inside its controller's dark-blue
region, that end on the target, the last one by the controller's exact inverse.

A best-first search over states (placement: x right, y forward, facing, the start frame's; and
the controller of the last step) whose moves are each controller's dark-blue deformations (what
its maps found fully valid), from the controllers that can follow the last one (a library's:
``library.follows`` on the support at their ends, and not among the last one's ``refused``, the
joins that would slide a planted foot, ``library.join_refused``). The heuristic counts the steps
still needed at the longest dark-blue stride and the largest dark-blue turn, so plans with fewer
steps come first; among equal counts, the least deformation wins.

The fewest steps is not always the walk a person takes: a plan's cost counts, besides its
steps, what a person avoids, in steps: a change of controller (``GAIT_CHANGE``), a stop step
followed by more steps (a stop and restart mid-route, ``RESTART``), and ending mid-stride when a
stop step could end it at rest (``MID_STRIDE``). A plan ends at rest only on a stop step
(``Plan.at_rest``).
"""

from __future__ import annotations

import heapq
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import MobilityError
from .library import REST, follows
from .rotations import wrap_angle

# Weight of the heuristic: above 1 the search heads for the target first (a plan may then take
# a step or two more than the fewest), which keeps planning within tens of milliseconds.
GREED = 2.5
# What a person avoids, in steps: changing gait (another controller), stopping mid-route and
# starting again, and arriving mid-stride where a stop step could arrive at rest
GAIT_CHANGE = 0.5
RESTART = 2.0
MID_STRIDE = 3.0


@dataclass(frozen=True)
class StepSet:
    """What the planner needs of one controller.

    ``params`` (S, 3): dark-blue (stretch m, turn rad, orientation rad); ``moves`` (S, 3): the
    placement each reaches from the step's start, in that start's frame. ``solve(target, guess)``
    gives the exact parameters reaching a placement (or None when out of reach), `guess` (or
    None) the parameters of a sample that lands near it; ``valid_many(params)`` says for each of
    (K, 3) parameters whether it lies in the dark-blue region, in one go (``valid``: one
    step's). ``first`` and ``last``: the support at the step's ends (``library.support_ends``;
    None: it follows and is followed by anything); ``refused``: the names of the sets that may
    not follow this one although the support allows it (their join would slide a planted
    foot: ``library.join_refused``)."""

    name: str
    params: np.ndarray
    moves: np.ndarray
    solve: Callable[[np.ndarray, np.ndarray | None], np.ndarray | None]
    valid_many: Callable[[np.ndarray], np.ndarray]  # (K, 3) -> (K,) bool
    scale: np.ndarray  # (3,) typical size of each parameter, to weigh the deformation
    first: str | None = None
    last: str | None = None
    refused: frozenset[str] = frozenset()

    def valid(self, params: np.ndarray) -> bool:
        """Whether one step's parameters (3,) lie in the dark-blue region."""
        return bool(self.valid_many(np.asarray(params, dtype=float)[None])[0])

    def cost(self, params: np.ndarray) -> float:
        """How much a step is deformed: the parameters relative to their typical size."""
        return float(np.abs(np.asarray(params) / self.scale).sum())


@dataclass(frozen=True)
class PlannedStep:
    controller: str
    params: tuple[float, float, float]
    placement: tuple[float, float, float]  # where the step ends, in the start frame


@dataclass(frozen=True)
class Plan:
    steps: tuple[PlannedStep, ...]
    seconds: float
    expanded: int
    at_rest: bool = False  # the last step is a stop step: both feet planted (else mid-stride)
    refused: int = 0  # plans found before it that the `accept` check refused (``plan_to``)

    @property
    def end(self) -> np.ndarray:
        return np.array(self.steps[-1].placement) if self.steps else np.zeros(3)


def compose(state: np.ndarray, move: np.ndarray) -> np.ndarray:
    """Placement after `move` (in the frame of `state`), both (..., 3): (x right, y forward, yaw);
    yaw 0 faces +y, positive turns left."""
    state, move = np.asarray(state, dtype=float), np.asarray(move, dtype=float)
    c, s = np.cos(state[..., 2]), np.sin(state[..., 2])
    x = state[..., 0] + c * move[..., 0] - s * move[..., 1]
    y = state[..., 1] + s * move[..., 0] + c * move[..., 1]
    return np.stack([x, y, state[..., 2] + move[..., 2]], axis=-1)


def undo(end: np.ndarray, moves: np.ndarray) -> np.ndarray:
    """(S, 3) placements from which each of `moves` (S, 3) ends on `end` (3,)."""
    yaw = end[2] - moves[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    x = end[0] - (c * moves[:, 0] - s * moves[:, 1])
    y = end[1] - (s * moves[:, 0] + c * moves[:, 1])
    return np.stack([x, y, yaw], axis=-1)


def relative(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    """`target` (3,) in the frame of `state` (3,) (the inverse of ``compose``), its yaw wrapped
    to [-pi, pi)."""
    c, s = math.cos(state[2]), math.sin(state[2])
    dx, dy = target[0] - state[0], target[1] - state[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(target[2] - state[2])])


def spread(step_set: StepSet, count: int) -> np.ndarray:
    """Indices of `count` moves spread over the set (farthest-point sampling, from the least
    deformed one), so a handful of moves stands for the whole dark-blue region. The order is
    found once per set (its first `count` are the spread of any smaller count)."""
    order = step_set.__dict__.get("_spread")
    if order is None or (len(order) < count and len(order) < len(step_set.moves)):
        order = _farthest_points(step_set, max(count, SPREAD_ORDER))
        step_set.__dict__["_spread"] = order  # a cache on the frozen set, not a field
    return order[:count]


SPREAD_ORDER = 64  # moves ordered once per step set
# The search's budget, in placements expanded: over twice the most the sample walk needs (40
# placements 1-8 m away at any facing: median 140, worst 1739; the sample library 57 and 706),
# about a second on a loaded 2-core machine. Counted, not timed, so a plan found on one machine
# is found on every machine.
MAX_EXPANSIONS = 4000
# Plans the `accept` check may refuse before the planner gives up: each check bakes a chain
# (tens of milliseconds); refused plans are rare (1 of the 40 placements of bench_plan.py)
MAX_REFUSED = 12
# the options of the last few groups of sets that may follow a step (a library has a dozen)
_OPTIONS: OrderedDict[tuple, tuple] = OrderedDict()
OPTIONS_KEPT = 64
# the most points one step before the target the heuristic measures in one array for all axes
FEW_POINTS = 64
# the placements first in the frontier whose moves' ends an expansion composes with its own
COMPOSED_AHEAD = 7
_CELL_OFFSET = 1 << 20  # a cell's indices made positive to be packed in 21 bits each
_CELL_PACKING = np.array([1 << 42, 1 << 21, 1], dtype=np.int64)  # (x, y, yaw) indices: one int


def _farthest_points(step_set: StepSet, count: int) -> np.ndarray:
    moves = step_set.moves
    first = int(np.argmin(np.abs(step_set.params / step_set.scale).sum(axis=1)))
    if len(moves) <= count:
        rest = np.delete(np.arange(len(moves)), first)
        return np.concatenate([[first], rest])
    scaled = moves / np.maximum(moves.std(axis=0), 1e-9)
    chosen = [first]
    gap = np.linalg.norm(scaled - scaled[first], axis=1)
    for _ in range(count - 1):
        k = int(np.argmax(gap))
        chosen.append(k)
        gap = np.minimum(gap, np.linalg.norm(scaled - scaled[k], axis=1))
    return np.array(chosen)


@dataclass(frozen=True)
class _Options:
    """The step sets that may follow one step, side by side: the moves the search takes
    (a spread of each set's) and, to tell which sets may end on the target in one more step,
    all their moves."""

    sets: tuple[StepSet, ...]
    owner: np.ndarray  # (K,) which of `sets` each searched move is
    index: np.ndarray  # (K,) the move's index in its set
    moves: np.ndarray  # (K, 3)
    # (2, 3, K) the same by axis, as a step composes them (``compose``): rows (x, x, yaw) and
    # (y, y, 0), for (cos, sin, 1) and (-sin, cos, 0) of the step's start facing
    columns: np.ndarray
    costs: np.ndarray  # (K,) each move's deformation
    every_move: np.ndarray  # (M, 3) all the sets' moves, set after set
    reach: np.ndarray  # (M, 3) how near a placement is to count as among them, per axis
    offsets: np.ndarray  # (len(sets),) where each set's rows begin
    farthest: float  # no placement farther than this (m) is near any of them
    # nor one outside (x lowest, x highest, y lowest, y highest): their moves' box, widened by
    # their reach (and a nanometre, so rounding never rules out a placement near one)
    box: tuple[float, float, float, float] = (-np.inf, np.inf, -np.inf, np.inf)

    @classmethod
    def of(cls, sets, per_set: int) -> _Options:
        picked = [spread(s, per_set) for s in sets]
        # within about half the spacing of the samples: a sixteenth of their spread per axis
        reach = [np.broadcast_to(np.ptp(s.moves, axis=0) / 16 + 1e-6, s.moves.shape) for s in sets]
        empty = np.zeros((0, 3))
        moves = np.concatenate([s.moves[k] for s, k in zip(sets, picked)] or [empty])
        return cls(
            sets=tuple(sets),
            owner=np.concatenate([np.full(len(k), n) for n, k in enumerate(picked)] or [[]]),
            index=np.concatenate(picked or [[]]).astype(int),
            moves=moves,
            columns=np.stack([moves[:, [0, 0, 2]].T, moves[:, [1, 1, 2]].T * [[1], [1], [0]]]),
            costs=np.concatenate(
                [np.abs(s.params[k] / s.scale).sum(axis=1) for s, k in zip(sets, picked)]
                or [np.zeros(0)]
            ),
            every_move=np.concatenate([s.moves for s in sets] or [empty]),
            reach=np.concatenate(reach or [empty]),
            offsets=np.cumsum([0] + [len(s.moves) for s in sets[:-1]]).astype(int),
            farthest=max(
                (float((np.hypot(*s.moves[:, :2].T) + np.hypot(*r[0, :2])).max())
                 for s, r in zip(sets, reach)),
                default=0.0,
            ),
            box=_box(np.concatenate([s.moves for s in sets] or [empty]),
                     np.concatenate(reach or [empty])),
        )  # fmt: skip

    @classmethod
    def cached(cls, sets, per_set: int) -> _Options:
        """``of``, kept for the next plans: the same sets plan again and again (a library's,
        Plan, Follow and Door in a row), and their options do not change (step sets are
        frozen). The sets are kept with their options, so their ids stay theirs."""
        key = (tuple(map(id, sets)), per_set)
        if key not in _OPTIONS:
            _OPTIONS[key] = (cls.of(sets, per_set), tuple(sets))
            while len(_OPTIONS) > OPTIONS_KEPT:
                _OPTIONS.popitem(last=False)
        _OPTIONS.move_to_end(key)
        return _OPTIONS[key][0]

    def near(self, wanted: Sequence[float]) -> list[tuple[StepSet, float, np.ndarray]]:
        """The sets with a move near `wanted` (x, y, yaw), each with the deformation and
        parameters of its nearest: a cheap test before the exact inverse (which costs
        milliseconds)."""
        x, y = wanted[0], wanted[1]
        if not self.sets or math.hypot(x, y) > self.farthest:
            return []
        if not (self.box[0] <= x <= self.box[1] and self.box[2] <= y <= self.box[3]):
            return []
        gap = np.abs(self.every_move - np.asarray(wanted))
        gap[:, 2] = np.abs(wrap_angle(self.every_move[:, 2] - wanted[2]))
        worst = np.maximum.reduce(gap / self.reach, axis=1)
        out = []
        for n in np.nonzero(np.minimum.reduceat(worst, self.offsets) <= 1.0)[0]:
            step_set = self.sets[n]
            first = self.offsets[n]
            k = int(np.argmin(worst[first : first + len(step_set.moves)]))
            out.append((step_set, step_set.cost(step_set.params[k]), step_set.params[k]))
        return out


def _box(moves: np.ndarray, reach: np.ndarray) -> tuple[float, float, float, float]:
    """(x lowest, x highest, y lowest, y highest) of the placements within `reach` (M, 3) of
    `moves` (M, 3) on the floor, a nanometre wider."""
    if not len(moves):
        return (np.inf, -np.inf, np.inf, -np.inf)
    low, high = (moves[:, :2] - reach[:, :2]).min(axis=0), (moves[:, :2] + reach[:, :2]).max(axis=0)
    return (
        float(low[0]) - 1e-9,
        float(high[0]) + 1e-9,
        float(low[1]) - 1e-9,
        float(high[1]) + 1e-9,
    )


def _links(path) -> list[tuple]:
    """The links of a linked path (the path before, its step set, the move's index), from the
    first step's."""
    links = []
    while path is not None:
        links.append(path)
        path = path[0]
    return links[::-1]


def _through(path, refused: dict) -> bool:
    """Whether a linked path goes through one of the `refused` links (by id)."""
    while path is not None:
        if id(path) in refused:
            return True
        path = path[0]
    return False


def _unwind(path) -> list[PlannedStep]:
    """The steps of a linked path (the path before, its step set, the move's index), from the
    start (0, 0, 0)."""
    steps, state = [], np.zeros(3)
    for _, step_set, k in _links(path):
        state = compose(state, step_set.moves[k])
        steps.append(
            PlannedStep(step_set.name, tuple(step_set.params[k].tolist()), tuple(state.tolist()))
        )
    return steps


def _thinned(points: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """One of `points` (K, 3) per cell of size `cell` (3,): what a nearest-point bound needs
    (each cell's first point, in their order)."""
    keys = np.round(points / cell).astype(np.int64)
    if np.abs(keys).max(initial=0) < _CELL_OFFSET:  # a cell's indices packed in one integer
        _, first = np.unique((keys + _CELL_OFFSET) @ _CELL_PACKING, return_index=True)
    else:
        _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def _avoided(previous: StepSet | None, step_set: StepSet) -> float:
    """What taking `step_set` after `previous` (None: the first step) adds to a plan's cost
    besides its step."""
    if previous is None:
        return 0.0
    restart = RESTART if previous.last == REST else 0.0
    return restart + (GAIT_CHANGE if step_set.name != previous.name else 0.0)


def _followers_key(previous: StepSet | None):
    """What decides which sets may follow `previous`: states alike in it are the same state."""
    return None if previous is None else (previous.last, previous.refused)


def plan_to(
    target,
    sets: Sequence[StepSet],
    max_steps: int = 40,
    moves_per_set: int = 48,
    resolution: tuple[float, float] = (0.3, np.radians(30)),
    max_expansions: int = MAX_EXPANSIONS,
    moves_per_step: int = 192,
    accept: Callable[[list[PlannedStep]], int | None] | None = None,
) -> Plan:
    """The fewest steps (counting what a person avoids: ``GAIT_CHANGE``, ``RESTART``,
    ``MID_STRIDE``) from the start (0, 0, 0) to `target` (x, y, yaw); MobilityError when no plan
    is found within `max_steps` steps, saying whether the search tried every placement its
    steps reach (no plan exists at its resolution) or ran out of its budget of
    `max_expansions` placements expanded (work, not time: the same scene plans the same on any
    machine, however busy). Each set offers `moves_per_set` moves, fewer when many sets could
    follow one step (at most about `moves_per_step` in all).

    `accept(steps)` judges a plan found as a whole (its chain as baked: ``joins``): None to
    take it, else the index of its first step refused; the search then goes on without any
    plan through that step's link (so without the join into it), at most `MAX_REFUSED` times."""
    started = time.perf_counter()
    target = np.asarray(target, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise MobilityError("the target placement must be three finite numbers")
    sets = [s for s in sets if len(s.params)]
    if not sets:
        raise MobilityError("no dark-blue steps to plan with: compute the controllers' maps first")
    stride = max(float(np.hypot(*s.moves[:, :2].T).max()) for s in sets)
    turn = max(float(np.abs(s.moves[:, 2]).max()) for s in sets)
    where = "%.2f m forward, %.2f m right, facing %+.0f deg" % (
        target[1], target[0], np.degrees(target[2])
    )  # fmt: skip
    # no step goes further than the longest stride or turns more than the sharpest turn
    fewest = max(np.hypot(*target[:2]) / stride, abs(wrap_angle(target[2])) / max(turn, 1e-9))
    if fewest > max_steps + 1e-9:
        raise MobilityError(
            "no plan of at most %d dark-blue steps reaches %s: it takes at least %d at the "
            "longest stride (%.2f m) and sharpest turn (%.0f deg) of its steps"
            % (max_steps, where, int(np.ceil(fewest - 1e-9)), stride, np.degrees(turn))
        )

    # The placements one dark-blue step before the target: the search heads for these, and the
    # steps still needed are counted to the nearest of them at the longest stride and turn
    # (one of them per cell of 0.3 of the longest stride and turn is enough: the plans keep their
    # step counts on the sample library, and it is several times faster).
    # Each kept with the set that finishes from it: a state whose last step no finishing set may
    # follow needs one more step (a join refused or the wrong support), which the count knows.
    thin = np.array([0.3 * stride, 0.3 * stride, 0.3 * turn])
    befores = [_thinned(undo(target, s.moves[spread(s, moves_per_set)]), thin) for s in sets]
    before = np.concatenate(befores)
    offsets = np.cumsum([0] + [len(b) for b in befores[:-1]])  # each finishing set's points
    # may_finish[p, j]: set j may follow set p (the last row: the start, which any set may)
    may_finish = np.array(
        [[follows(p.last, s.first) and s.name not in p.refused for s in sets] for p in sets]
        + [[True] * len(sets)]
    )
    every_set_may_finish = bool(may_finish.all())  # (then the nearest finish is the count's)
    index_of = {id(s): j for j, s in enumerate(sets)}
    stops = any(s.last == REST for s in sets)  # a plan could end at rest
    # per set, what ending on it costs besides its step
    ending = np.array([MID_STRIDE if stops and s.last != REST else 0.0 for s in sets], np.float32)

    # in float32, the yaw gap in metres of stride: the search spends most of its time here (on
    # a few states at a time, so in as few numpy calls as may be)
    points = np.ascontiguousarray(before.T, dtype=np.float32)[:, None]  # (3, 1, P) by axis
    full_turn, per_radian = np.float32(2 * np.pi), np.float32(stride / turn)
    stride32 = np.float32(stride)
    tx, ty, tyaw = target.tolist()
    # every set may finish after any, each ending alike: the count is the nearest point's
    alike = every_set_may_finish and bool((ending == ending[0]).all())
    few = len(before) <= FEW_POINTS

    def heuristic(states, previous, rows) -> list[float]:
        """Steps still needed, for states by axis (3, K) (`rows`: the same, (x, y, yaw) each)
        whose last steps were of the sets `previous` (K,) (indices into `sets`, -1 at the
        start; None when any set may finish after any): 0 on the target."""
        s = states.astype(np.float32)[:, :, None]
        # max(dx^2 + dy^2, yaw gap^2), in place (a library's states by points are large): few
        # points, the three axes in one array (fewer numpy calls); many, axis by axis (faster)
        whole = s - points if few else None
        gap, dy, yaw = (s[k] - points[k] for k in range(3)) if whole is None else whole
        yaw %= full_turn
        np.minimum(yaw, full_turn - yaw, out=yaw)
        yaw *= per_radian
        if whole is None:
            gap *= gap
            dy *= dy
            yaw *= yaw
        else:
            whole *= whole  # (all three axes)
        gap += dy
        np.maximum(gap, yaw, out=gap)
        if alike:  # (the nearest point's finish: the least of all, as each step below keeps order)
            nearest = np.sqrt(np.minimum.reduce(gap, axis=1)) / stride32 + ending[0]
            return _steps(nearest, rows)
        gap = np.minimum.reduceat(gap, offsets, axis=1)
        finish = np.sqrt(gap) / stride32 + ending  # on each set, what it avoids too
        nearest = np.minimum.reduce(finish, axis=1)
        if previous is not None:
            direct = np.minimum.reduce(np.where(may_finish[previous], finish, np.inf), axis=1)
            nearest = np.minimum(direct, nearest + 1)
        return _steps(nearest, rows)

    def _steps(nearest, rows) -> list[float]:
        steps = [1.0 + n for n in nearest.tolist()]
        for n, (x, y, _) in enumerate(rows):
            if abs(x - tx) < 1e-9 and np.hypot(x - tx, y - ty) < 1e-9:  # (else it is not on it)
                steps[n] = 0.0
        return steps

    cell_size, yaw_size = resolution[0], resolution[1]

    def cells(states) -> list:
        """Each state's cell, its three indices packed in one integer (a cheap dict key), of
        states by axis (..., 3, K)."""
        keys = states / cell_size
        yaw = keys[..., 2, :]  # (``_wrap``, in place)
        np.add(states[..., 2, :], np.pi, out=yaw)
        yaw %= 2 * np.pi
        yaw -= np.pi
        yaw /= yaw_size
        # (``np.round``'s, without its wrapper; below 2^20 cells apart, packed without offsets)
        return (_CELL_PACKING @ np.rint(keys, out=keys).astype(np.int64)).tolist()

    # id(state) -> (the state, its moves' ends, their cells): composed with another's before it
    # came up (the state kept with them, so its id stays its own)
    ahead: dict[int, tuple] = {}

    def composed(state, options: _Options) -> tuple[np.ndarray, list[int]]:
        """The ends (3, K) of the moves of `options` from `state` (``compose``, by axis: x + c mx
        - s my, y + s mx + c my, yaw + myaw, in that order) and their cells; composed with those
        of the placements first in the frontier that take the same moves (in the same numpy
        calls: most come up soon after), kept for when they do."""
        got = ahead.pop(id(state), None)
        if got is not None:
            return got[1], got[2]
        batch = [state]
        for item in frontier[:COMPOSED_AHEAD]:
            if (
                item[7] is None
                and item[2] + 1 < max_steps
                and id(item[4]) not in ahead
                and following(item[6]) is options
            ):
                batch.append(item[4])
        turning = []
        for x, y, yaw in batch:
            c, s = math.cos(yaw), math.sin(yaw)
            turning.append([[c, s, 1.0], [-s, c, 0.0], [x, y, yaw]])
        by_axis = np.array(turning)[:, :, :, None]  # (B, 3, 3, 1)
        ends = by_axis[:, 0] * options.columns[0]
        ends += by_axis[:, 2]
        ends += by_axis[:, 1] * options.columns[1]
        keys = cells(ends)
        for k in range(1, len(batch)):
            ahead[id(batch[k])] = (batch[k], ends[k], keys[k])
        return ends[0], keys[0]

    start = [0.0, 0.0, 0.0]
    allowed: dict = {}  # _followers_key -> _Options: the moves of the sets that may follow

    by_set: dict[int, _Options] = {}  # id(previous) -> following(previous)

    def following(previous: StepSet | None) -> _Options:
        options = by_set.get(id(previous))
        if options is None:
            options = by_set[id(previous)] = followers(previous)
        return options

    def followers(previous: StepSet | None) -> _Options:
        key = _followers_key(previous)
        if key not in allowed:
            able = [
                s for s in sets
                if previous is None
                or (follows(previous.last, s.first) and s.name not in previous.refused)
            ]  # fmt: skip
            per_set = max(8, min(moves_per_set, moves_per_step // max(1, len(able))))
            allowed[key] = _Options.cached(able, per_set)
        return allowed[key]

    def mask(options: _Options) -> int:
        """The sets of `options` as bits (of `sets`): a state whose followers' bits are all
        among another's can take no step the other cannot."""
        return sum(1 << index_of[id(s)] for s in options.sets)

    # per cell, the follower sets of the states reached there: a state is dropped when one
    # reached before in its cell could take every step it could (the same steps or more)
    seen: dict[int, list[int]] = {}
    # the same test by follower sets, for the options whose moves' followers are all alike: the
    # cells where a state with those sets is dropped
    covered: dict[int, set[int]] = {}

    def cover(able: int) -> set[int]:
        """The cells where a state whose followers are `able` is dropped, kept up to date."""
        if able not in covered:
            covered[able] = {
                key for key, reached in seen.items() if any(able | o == o for o in reached)
            }
        return covered[able]

    def note(key: int, able: int) -> None:
        """A state reached in cell `key` with the follower sets `able`, in `covered`."""
        for other, cells_covered in covered.items():
            if other | able == able:
                cells_covered.add(key)

    children: dict[int, tuple] = {}  # id(options) -> per searched move: what its child takes

    def children_of(options: _Options) -> tuple:
        """Per searched move of `options` (found once per options in a plan): the index of its
        set in `sets`, its set, the move's index in it and its deformation, the bits of the
        sets that may follow it, and the cells a state reached makes them all redundant in,
        when all its moves' followers are the same sets (else None)."""
        if id(options) not in children:
            owners = np.array([index_of[id(x)] for x in options.sets], dtype=int)
            masks = [mask(following(x)) for x in options.sets]
            owner = options.owner.astype(int).tolist()
            children[id(options)] = (
                owners[owner],
                [options.sets[n] for n in owner],
                options.index.tolist(),
                options.costs.tolist(),
                [masks[n] for n in owner],
                cover(masks[0]) if len(set(masks)) == 1 else None,
            )
        return children[id(options)]

    # (priority, tie, steps, deformation, state, path, previous, last, avoided): `state` the
    # placement [x, y, yaw] reached; `path` is the steps so far, linked (the path before, its
    # step set, the move's index); `previous` the step set of the last step (None at the
    # start); `last` is a step set that may reach the target from `state` in one more step,
    # tried (exactly) when it comes up, with the parameters of its sample nearest to it;
    # `avoided` what a person avoids, in steps
    first = heuristic(np.zeros((3, 1)), None if every_set_may_finish else [-1], [start])[0]
    frontier: list[tuple] = [(first, 0, 0, 0.0, start, None, None, None, 0.0)]
    for key in cells(np.zeros((3, 1))):  # (the start's)
        seen[key] = [mask(following(None))]
    tie, expanded = 1, 0
    ran_out = False  # the budget spent with placements left to expand
    refused: dict[int, tuple] = {}  # the links `accept` refused, by id (kept, so ids stay theirs)
    refusals = 0
    push, pop = heapq.heappush, heapq.heappop
    while frontier:
        _, _, count, deformation, state, path, previous, last, avoided = pop(frontier)
        if refused and _through(path, refused):
            continue
        if last is not None:
            last, guess = last
            params = last.solve(relative(state, target), guess)
            if params is not None and last.valid(params):
                steps = _unwind(path) + [
                    PlannedStep(last.name, tuple(params.tolist()), tuple(target.tolist()))
                ]
                bad = None if accept is None else accept(steps)
                if bad is None:
                    seconds = time.perf_counter() - started
                    return Plan(tuple(steps), seconds, expanded, last.last == REST, refusals)
                refusals += 1
                if refusals >= MAX_REFUSED:
                    break
                if bad < len(steps) - 1:  # a step of the path: no plan goes through it
                    link = _links(path)[bad]
                    refused[id(link)] = link
            continue
        if expanded >= max_expansions:
            ran_out = True
            break
        expanded += 1
        # the target in the state's frame (``relative``, in floats)
        x, y, yaw = state
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = tx - x, ty - y
        wanted = (
            c * dx + s * dy,
            -s * dx + c * dy,
            (tyaw - yaw + math.pi) % (2 * math.pi) - math.pi,
        )
        options = following(previous)
        for step_set, estimate, guess in options.near(wanted):
            # the exact inverse waits until this comes up
            ends = avoided + _avoided(previous, step_set)
            ends += MID_STRIDE if stops and step_set.last != REST else 0.0
            item = (count + 1 + ends + 1e-3 * (deformation + estimate), tie, count, deformation)
            push(frontier, (*item, state, path, previous, (step_set, guess), ends))
            tie += 1
        if count + 1 >= max_steps or not len(options.moves):
            continue
        ends, keys = composed(state, options)
        owners, move_sets, index, move_costs, masks, same = children_of(options)
        # drop the ends that a state reached before in their cell makes redundant (in order:
        # an end kept here may make a later one redundant), then weigh only those kept
        kept = []
        if same is not None:  # (its moves' followers alike: `same` is each one's cells)
            if same.issuperset(keys):
                continue
            able = masks[0]
            for n, key in enumerate(keys):
                if key not in same:  # (nor made redundant by an end kept before it)
                    seen.setdefault(key, []).append(able)
                    note(key, able)
                    kept.append(n)
        else:
            for n, (key, able) in enumerate(zip(keys, masks)):
                reached = seen.get(key)
                if reached is None:
                    seen[key] = [able]
                elif able in reached or any(able | other == other for other in reached):
                    continue
                else:
                    reached.append(able)
                if covered:
                    note(key, able)
                kept.append(n)
        if not kept:
            continue
        reached = ends[:, kept]
        rows = reached.T.tolist()
        # fewest steps first, then the least deformation (always below one step)
        needed = heuristic(reached, None if every_set_may_finish else owners[kept], rows)
        base = count + 1 + avoided
        for n, end, h in zip(kept, rows, needed):
            step_set = move_sets[n]
            cost = deformation + move_costs[n]
            more = _avoided(previous, step_set)
            priority = base + GREED * h + 1e-3 * cost + more
            link = (path, step_set, index[n])
            push(
                frontier,
                (priority, tie, count + 1, cost, end, link, step_set, None, avoided + more),
            )
            tie += 1
    if refusals >= MAX_REFUSED:
        raise MobilityError(
            "no plan to %s holds its feet across its joins: the %d plans found first each "
            "lift a planted heel beyond its capture's (a step deformed too far for the next "
            "one's stance); put the target nearer or set it in stages" % (where, refusals)
        )
    found = (
        " (%d plans found were refused at a join)" % refusals if refusals else ""
    )  # fmt: skip
    if ran_out:  # stopped with placements left to try: a plan may well exist
        raise MobilityError(
            "the search budget ran out before reaching %s: %d placements expanded (the most a "
            "plan may take) without a plan of at most %d dark-blue steps%s; a plan may exist: "
            "put the target nearer or set it in stages" % (where, expanded, max_steps, found)
        )
    raise MobilityError(
        "no plan of at most %d dark-blue steps reaches %s: the search tried every placement "
        "its steps reach (%d expanded in %.2f s)%s: none exists at its resolution"
        % (max_steps, where, expanded, time.perf_counter() - started, found)
    )
