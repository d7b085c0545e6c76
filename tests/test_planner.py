"""The step planner (core only): the fewest dark-blue steps onto a placement, ending exactly."""

from dataclasses import replace
from itertools import pairwise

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
