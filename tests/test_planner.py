"""The step planner (core only): the fewest dark-blue steps onto a placement, ending exactly."""

from dataclasses import replace
from itertools import pairwise
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import core, walk_steps


def replay(plan, shape):
    """Where the planned steps end, composed from each step's own end placement."""
    deform, planner = core("deform"), core("planner")
    state = np.zeros(3)
    for step in plan.steps:
        state = planner.compose(state, deform.end_placement(shape, *step.params))
    return state


@pytest.mark.parametrize(
    ("target", "ahead"),
    [
        ((-2.0, 4.0, np.pi), True),  # 4 m ahead and 2 m left, facing back
        ((0.0, 3.9, 0.0), True),
        ((4.0, 6.0, -2.0), True),
        ((0.1, 1.2, 0.1), True),  # one step
        ((1.5, -1.0, -np.pi / 2), False),  # behind and to the right: a loop
        ((0.0, -3.0, np.pi), False),
    ],
)
def test_a_plan_ends_exactly_on_the_target_in_dark_blue_steps(target, ahead):
    steps, shape = walk_steps()
    plan = core("planner").plan_to(np.array(target), [steps])
    end = replay(plan, shape)
    np.testing.assert_allclose(end[:2], target[:2], atol=1e-6)
    assert np.angle(np.exp(1j * (end[2] - target[2]))) == pytest.approx(0, abs=1e-6)
    assert all(steps.valid(np.array(s.params)) for s in plan.steps)
    # No plan can be shorter than the distance over the longest stride (or turn per step).
    stride = np.hypot(*steps.moves[:, :2].T).max()
    turn = np.abs(steps.moves[:, 2]).max()
    fewest = max(np.hypot(*target[:2]) / stride, abs(np.angle(np.exp(1j * target[2]))) / turn)
    assert len(plan.steps) >= np.ceil(fewest - 1e-9)
    if ahead:  # a target behind needs a loop, which this bound does not see
        assert len(plan.steps) <= np.ceil(fewest) + 2


def test_out_of_reach_within_the_step_budget_is_refused():
    steps, _ = walk_steps()
    with pytest.raises(core("clip").MobilityError, match="no plan of at most 3 dark-blue steps"):
        core("planner").plan_to(np.array([0.0, 20.0, 0.0]), [steps], max_steps=3)


def test_the_budget_is_work_not_time_and_running_out_is_told_apart_from_no_plan():
    """(issue 25, item 4) Bounded by placements expanded, a search plans the same on any
    machine: the same plan and the same count twice; a budget too small for the plan says the
    budget ran out (a plan may exist), a target beyond the steps says no plan exists."""
    steps, _ = walk_steps()
    planner = core("planner")
    target = np.array([4.0, 6.0, -2.0])
    first, again = (planner.plan_to(target, [steps]) for _ in range(2))
    assert first.steps == again.steps and first.expanded == again.expanded > 1
    assert first.expanded <= planner.MAX_EXPANSIONS
    with pytest.raises(core("clip").MobilityError) as short:
        planner.plan_to(target, [steps], max_expansions=first.expanded - 1)
    assert "the search budget ran out" in str(short.value) and "a plan may exist" in str(
        short.value
    )
    assert "%d placements expanded" % (first.expanded - 1) in str(short.value)
    enough = planner.plan_to(target, [steps], max_expansions=first.expanded)
    assert enough.steps == first.steps
    with pytest.raises(core("clip").MobilityError) as none:  # a step behind: none walks back
        planner.plan_to(np.array([0.0, -1.0, 0.0]), [steps], max_steps=2)
    assert "tried every placement" in str(none.value) and "budget" not in str(none.value)
    with pytest.raises(core("clip").MobilityError) as far:  # beyond 3 of the longest strides
        planner.plan_to(np.array([0.0, 20.0, 0.0]), [steps], max_steps=3)
    assert "no plan of at most 3" in str(far.value) and "budget" not in str(far.value)
    assert "at least 13 at the longest stride" in str(far.value)  # 20 m / 1.6 m, rounded up


def test_the_floor_box_rules_out_only_placements_near_no_move():
    """``_Options.near`` first tests a floor box (the moves' extent widened by their reach): on
    placements around the moves and just beyond their reach, it finds the sets and samples the
    per-move test alone finds, and it rules out some placements on its own."""
    planner = core("planner")
    walk, _ = walk_steps()
    side = replace(walk, name="side", moves=walk.moves[:, [1, 0, 2]] * [1.0, 0.5, 1.0])
    options = planner._Options.of([walk, side], 48)
    unboxed = replace(options, box=(-np.inf, np.inf, -np.inf, np.inf))
    # each move's reach just within and just beyond, along x and along y (the box's edges are
    # the outermost moves' reach)
    shifts = np.array([[a * u, (1 - a) * u, 0.0] for a in (0, 1) for u in (-1, 1)])
    wanted = np.concatenate(
        [options.every_move + f * s * options.reach for s in shifts for f in (0.9999, 1.0001)]
    )
    outside = near = 0
    for w in wanted:
        found, alone = options.near(w), unboxed.near(w)
        assert [(s.name, c, p.tolist()) for s, c, p in found] == [
            (s.name, c, p.tolist()) for s, c, p in alone
        ]
        x0, x1, y0, y1 = options.box
        outside += not (x0 <= w[0] <= x1 and y0 <= w[1] <= y1)
        near += bool(found)
    assert outside >= 4 and near > 100  # (beyond each edge)


@pytest.mark.parametrize("knob", ["COMPOSED_AHEAD", "FEW_POINTS"])
def test_composing_ahead_and_the_heuristics_layout_change_no_plan(knob, monkeypatch):
    """(issue 26) An expansion composes the moves of the placements first in the frontier with
    its own, and the heuristic measures few points in one array, many axis by axis: without
    either (or with every point in one array), the plans and their work are the same; on one
    set, and on two whose moves differ in what may follow them."""
    planner = core("planner")
    walk, _ = walk_steps()
    side = replace(walk, name="side", moves=walk.moves[:, [1, 0, 2]] * [1.0, 0.5, 1.0])
    cases = [[walk], [walk, replace(side, first="r", last="l")]]
    targets = [np.array(t) for t in ((2.0, 4.0, 1.0), (-3.0, 2.0, -2.5), (1.0, -2.0, np.pi))]

    def plans():
        return [
            (p.steps, p.expanded) for p in (planner.plan_to(t, s) for s in cases for t in targets)
        ]

    found = plans()
    assert any(expanded > 20 for _, expanded in found)
    for value in (0, 10**6) if knob == "FEW_POINTS" else (0,):
        monkeypatch.setattr(planner, knob, value)
        assert plans() == found


def test_the_least_deformed_of_equal_plans_wins():
    """Straight ahead by exactly two undeformed strides: the plan is two undeformed steps."""
    steps, _ = walk_steps()
    plan = core("planner").plan_to(np.array([0.0, 2.6, 0.0]), [steps])
    assert len(plan.steps) == 2
    assert np.abs(np.array([s.params for s in plan.steps])).max() < 1e-6


def test_steps_follow_each_other_by_the_support_at_their_ends():
    """A left-foot walk that only turns left and a right-foot walk that only turns right (no
    step switches the foot): a plan keeps to one of them, though mixing them is what it takes
    when any step may follow any (the same sets with unknown ends)."""
    planner, library = core("planner"), core("library")
    base, _ = walk_steps()

    def turning(name, sign, first, last):
        keep = sign * base.params[:, 1] >= 0
        return replace(
            base, name=name, params=base.params[keep], moves=base.moves[keep], first=first,
            last=last,
        )  # fmt: skip

    sets = [turning("left walk", 1, "l", "l"), turning("right walk", -1, "r", "r")]
    free = [replace(s, first=None, last=None) for s in sets]
    target = np.array([3.0, 6.0, 0.0])  # a right turn then a left one
    assert len({s.controller for s in planner.plan_to(target, free).steps}) == 2
    plan = planner.plan_to(target, sets)
    ends = {s.name: (s.first, s.last) for s in sets}
    names = [s.controller for s in plan.steps]
    assert all(library.follows(ends[a][1], ends[b][0]) for a, b in pairwise(names))
    assert len(set(names)) == 1
    assert (
        library.follows("r", "r") and library.follows(None, "l") and library.follows("REST", None)
    )
    assert not library.follows("l", "r") and not library.follows("REST", "l")


def test_a_step_never_follows_one_that_refuses_it():
    """The same two walks with unknown ends (any may follow any by the support), but each one's
    join onto the other refused (as a library refuses a join that slides a planted foot): the
    plan keeps to one walk; refused one way only, the plan mixes them the other way."""
    planner = core("planner")
    base, _ = walk_steps()

    def turning(name, sign, refused):
        keep = sign * base.params[:, 1] >= 0
        return replace(
            base, name=name, params=base.params[keep], moves=base.moves[keep],
            refused=frozenset(refused),
        )  # fmt: skip

    target = np.array([3.0, 6.0, 0.0])  # a right turn then a left one
    both = [turning("left walk", 1, ["right walk"]), turning("right walk", -1, ["left walk"])]
    names = [s.controller for s in planner.plan_to(target, both).steps]
    assert len(set(names)) == 1
    one_way = [turning("left walk", 1, ["right walk"]), turning("right walk", -1, [])]
    plan = planner.plan_to(target, one_way)
    names = [s.controller for s in plan.steps]
    assert len(set(names)) == 2
    refused = {s.name: s.refused for s in one_way}
    assert not any(b in refused[a] for a, b in pairwise(names))
    np.testing.assert_allclose(plan.end[:2], target[:2], atol=1e-6)


def test_a_plan_its_accept_check_refuses_is_searched_past_without_the_refused_step(
    monkeypatch,
):
    """(issue 26) A plan found is judged as a whole (Plan: its chain's heel after every join):
    refused at a step, the search goes on and no plan it returns goes through that step's link
    (the same steps up to it); refused at its last step, another last step or path is found;
    refused every time, the planner gives up after ``MAX_REFUSED`` with that reason."""
    planner = core("planner")
    steps, shape = walk_steps()
    target = np.array([0.0, 3.9, 0.0])  # three strides
    found = []

    def accept(plan_steps):
        found.append(list(plan_steps))
        return {1: 1, 2: len(plan_steps) - 1}.get(len(found))  # refuse two, then take one

    monkeypatch.setattr(planner, "MAX_REFUSED", 5)  # (this walk finds 11 plans in its budget)
    plan = planner.plan_to(target, [steps], accept=accept)
    assert len(found) == 3 and plan.refused == 2 and list(plan.steps) == found[-1]
    first, second = found[0], found[1]
    assert len(first) >= 3
    assert [s.params for s in plan.steps[:2]] != [s.params for s in first[:2]]
    assert [s.params for s in plan.steps] != [s.params for s in second]
    end = replay(plan, shape)
    np.testing.assert_allclose(end[:2], target[:2], atol=1e-6)
    calls = []
    with pytest.raises(core("clip").MobilityError, match="holds its feet across its joins"):
        planner.plan_to(target, [steps], accept=lambda s: calls.append(s) or len(s) - 1)
    assert len(calls) == planner.MAX_REFUSED == 5
    firsts = []  # every first step refused: no plan found after comes through one of them
    with pytest.raises(core("clip").MobilityError, match="holds its feet across its joins"):
        planner.plan_to(target, [steps], accept=lambda s: firsts.append(s[0].params) or 0)
    assert len(set(firsts)) == len(firsts) == 5


def heel_controller(frames, lifts, contacts):
    """A stand-in controller of two feet (bones: left foot, toe, right foot, toe), each foot's
    heel lifted by `lifts[side]` (rad per frame, the capture) about its ball, planted on
    `contacts[side]` (intervals of frames)."""
    legs = core("legs")
    world = np.tile(np.eye(4), (frames, 4, 1, 1))
    for k, side in enumerate("lr"):
        lift = np.asarray(lifts[side], dtype=float)
        world[:, 2 * k + 1, 0, 3] = 0.15 * np.cos(lift)  # the toe 15 cm ahead, the heel up
        world[:, 2 * k + 1, 2, 3] = -0.15 * np.sin(lift)
    return SimpleNamespace(
        world=world, frame_count=frames, contacts=SimpleNamespace(intervals=contacts),
        chains=(legs.LegChain("l", -1, -1, 0, 1), legs.LegChain("r", -1, -1, 2, 3)),
    )  # fmt: skip


def test_the_heel_after_a_join_is_judged_against_its_cycles_capture():
    """``joins.heel_excess`` on a chain of two stand-in cycles: the chain's heel on its contact
    frames against each cycle's capture's highest on its own contact frames (a join frame the
    earlier cycle's); a heel lifted 30 deg beyond that in the second cycle's stance is refused
    there (the quality's 20 deg margin), one lifted 15 deg is not; off contact frames, anything."""
    joins = core("joins")
    deg = np.pi / 180
    n = 11
    lift = (10 + 30 * np.sin(np.linspace(0, np.pi, n))) * deg  # the capture: 40 deg on frame 5
    contacts = {"l": [(0, 6)], "r": [(4, 10)]}
    c = heel_controller(n, {"l": lift, "r": lift}, contacts)
    chained = np.concatenate([c.world, c.world[1:]])  # two cycles, sharing the join frame 10
    np.testing.assert_allclose(joins.heel_excess(chained, [c, c]), [0, 0], atol=1e-9)
    for extra, refused in ((30, 1), (15, None)):
        world = chained.copy()  # the second cycle's frame 3: the left foot planted, the right not
        highest = lift[5]  # the left's capture on its contact frames 0-6
        world[n + 2, 1] = heel_controller(n, {"l": np.full(n, highest + extra * deg), "r": lift},
                                          contacts).world[0, 1]  # fmt: skip
        np.testing.assert_allclose(joins.heel_excess(world, [c, c]) / deg, [0, extra], atol=1e-6)
        assert joins.heel_refused(world, [c, c]) == refused
    world = chained.copy()  # the right foot, in the air on that frame, is not judged there
    world[n + 2, 3] = heel_controller(n, {"l": lift, "r": np.full(n, 80 * deg)}, contacts).world[
        0, 3
    ]
    assert joins.heel_refused(world, [c, c]) is None


def test_a_heel_on_a_join_frame_the_next_cycle_touches_down_on_is_judged():
    """A foot the next cycle plants on its first frame (the join) is planted on the join frame,
    which counts as the cycle before: ``joins.cycle_heel_excess`` judges a cycle as it is made,
    with the next cycle's contacts (the cycle judged without them misses that heel)."""
    joins = core("joins")
    deg = np.pi / 180
    n = 11
    lift = np.full(n, 10 * deg)
    contacts = {"l": [(0, 6)], "r": [(4, 8)]}
    c = heel_controller(n, {"l": lift, "r": lift}, contacts)
    world = np.concatenate([c.world, c.world[1:]])
    world[n - 1, 1] = heel_controller(n, {"l": np.full(n, 40 * deg), "r": lift},
                                      contacts).world[0, 1]  # fmt: skip
    np.testing.assert_allclose(joins.heel_excess(world, [c, c]) / deg, [30, 0], atol=1e-6)
    first = world[1:n]  # the first cycle's frames after the chain's first
    assert joins.cycle_heel_excess(first, [c, c], 0) / deg == pytest.approx(30, abs=1e-6)
    assert joins.cycle_heel_excess(first, [c], 0) == pytest.approx(0, abs=1e-9)
    assert joins.heel_refused(world, [c, c]) == 0
