"""The curve follower (core only), on a synthetic walk whose dark-blue region is a box of
parameters and whose forward map is exact (helpers.walk_steps)."""

import dataclasses

import numpy as np
import pytest
from helpers import (
    HAIRPIN_MIDDLE,
    STRETCH,
    TURN,
    core,
    hairpin,
    hairpin_gap,
    sequential_follow,
    walk_steps,
)

DEG = np.pi / 180


def circle(radius, turn, points=200):
    """A left-turning arc from the origin heading +y (centre to its left), as (P, 2) points."""
    a = np.linspace(0.0, turn, points)
    return np.stack([radius * np.cos(a) - radius, radius * np.sin(a)], -1)


def replayed(result, shape):
    """Cycle ends composed from each cycle's own parameters by the exact forward map."""
    deform, planner = core("deform"), core("planner")
    state, out = np.zeros(3), [np.zeros(3)]
    for params in result.schedule:
        state = planner.compose(state, deform.end_placement(shape, *params))
        out.append(state)
    return np.array(out)


def test_the_sharpest_radius_is_the_shortest_stride_over_the_largest_turn():
    steps, _ = walk_steps()
    # a straight 1.3 m path bent uniformly by the turn is an arc: radius = length / turn
    expected = (1.3 + STRETCH[0]) / TURN
    assert core("follow").sharpest_radius(steps) == pytest.approx(expected, rel=0.01)


def test_a_curve_within_the_bound_is_walked_on_the_curve_in_dark_blue():
    steps, shape = walk_steps()
    radius = 1.6  # the bound is 1.31 m
    points = circle(radius, 1.5 * np.pi)
    result = core("follow").follow_path(points, steps)
    ends = replayed(result, shape)
    np.testing.assert_allclose(ends, result.placements, atol=1e-6)
    # every cycle ends on the circle, facing along it (the walk travels along its facing; the
    # curve's direction is its segments', within a degree)
    gap = np.abs(np.hypot(ends[:, 0] + radius, ends[:, 1]) - radius)
    assert gap.max() < 1e-3
    tangent = np.arctan2(ends[:, 1], ends[:, 0] + radius)  # yaw of the tangent = polar angle
    np.testing.assert_allclose(np.angle(np.exp(1j * (ends[1:, 2] - tangent[1:]))), 0, atol=DEG)
    assert all(steps.valid(np.array(p)) for p in result.schedule)
    assert result.departures == ()
    assert result.reached == pytest.approx(radius * 1.5 * np.pi, abs=1e-3)
    assert np.hypot(*(ends[-1, :2] - points[-1])) < 1e-3


def test_a_bend_sharper_than_the_bound_is_reported_where_it_departs():
    steps, shape = walk_steps()
    points = hairpin()
    result = core("follow").follow_path(points, steps)
    assert all(steps.valid(np.array(p)) for p in result.schedule)
    np.testing.assert_allclose(replayed(result, shape), result.placements, atol=1e-6)
    assert len(result.departures) >= 1
    worst = max(result.departures, key=lambda d: d.distance)
    assert abs(worst.at - HAIRPIN_MIDDLE) < 1.3  # within a stride of the hairpin's middle
    assert worst.distance > 0.13  # more than the tolerance, a tenth of the stride
    assert worst.start <= worst.at <= worst.end
    assert hairpin_gap(np.array(worst.point)) < 1e-3  # the point is the curve's
    # the walk rejoins the curve: its last cycle ends at the curve's end
    assert np.hypot(*(result.placements[-1, :2] - points[-1])) < 0.05


@pytest.mark.parametrize("points", [[[0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [[0.0, np.nan]] * 3])
def test_a_curve_without_two_distinct_points_is_refused(points):
    steps, _ = walk_steps()
    with pytest.raises(core("clip").MobilityError, match="curve"):
        core("follow").follow_path(np.array(points), steps)


def test_the_optimistic_walk_is_the_walk_checked_cycle_by_cycle():
    steps, _ = walk_steps()
    batches = []

    def recorded(params, check=steps.valid_many):
        batches.append(check(params))
        return batches[-1]

    steps = dataclasses.replace(steps, valid_many=recorded)
    follow = core("follow")
    corner = np.array([[0.0, 0.0], [0.0, 3.0], [-3.0, 3.0], [-3.0, 6.0]])
    for points in (hairpin(), corner, circle(1.6, 1.5 * np.pi)):
        result = follow.follow_path(points, steps)
        schedule, placements, reached = sequential_follow(follow, points, steps)
        np.testing.assert_allclose(np.array(result.schedule), schedule, rtol=0, atol=1e-9)
        np.testing.assert_allclose(result.placements, placements, rtol=0, atol=1e-9)
        assert result.reached == pytest.approx(reached, abs=1e-9)
    # the walks did take full steps ahead that a later check refused (and walked them again)
    assert any(len(b) > 1 and b.all() for b in batches)
    assert any(b[0] and not b.all() for b in batches)


def test_a_path_is_projected_as_point_by_point_within_its_window():
    """The whole ground path at once (departures) against ``project`` of each point in turn
    within a window of the last point's arc length, on a hairpin whose legs pass 1 m apart:
    a path down the middle, wandering off and back, must stay on the leg it walks."""
    follow = core("follow")
    curve = follow.Polyline(hairpin())
    rng = np.random.default_rng(5)
    walked = curve.at(np.linspace(0.0, curve.length, 90)) + rng.normal(0.0, 0.3, (90, 2))
    arcs, gaps = curve.project_path(walked, 0.8)
    last, expected = 0.0, []
    for xy in walked:
        last, gap = curve.project(xy, last - 0.8, last + 0.8)
        expected.append((last, gap))
    np.testing.assert_allclose(np.c_[arcs, gaps], expected, rtol=0, atol=1e-12)
    # the window decided: some points took its end, nearer than any segment inside it
    assert np.isclose(np.abs(np.diff(arcs)), 0.8).sum() >= 3
    assert arcs[-1] > curve.length - 1.0
