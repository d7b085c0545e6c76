"""The door planner's geometry in core, imported directly (no bpy): the handle's reach found
by a formula against sampled openings, the hand's hold of the door, path curvature."""

import numpy as np
from helpers import core

door = core("door")

DEG = np.pi / 180


def doorway(sign=1.0):
    """A 0.9 m door hinged at the origin along +x (free edge at x = 0.9), the walker on -y, the
    handle 5 cm off its face at 1.1 m; it swings away (toward +y) with `sign` Z rotations."""
    along = np.array([1.0, 0.0]) * sign
    return door.Doorway(
        hinge=np.zeros(2),
        handle=np.array([0.85 * sign, -0.05, 1.1]),
        sign=sign,
        centre=np.array([0.45 * sign, 0.0]),
        through=np.array([0.0, 1.0]),
        along=along,
        width=0.9,
    )


def test_reachable_openings_match_sampled_swings():
    rng = np.random.default_rng(3)
    openings = np.linspace(-np.pi / 2, np.pi / 2, 1801)  # 0.1 degree apart
    for sign in (1.0, -1.0):
        d = doorway(sign)
        count = 60
        shoulders = np.c_[
            rng.uniform(0.2, 1.2, count) * sign, rng.uniform(-0.6, 0.6, count), np.full(count, 1.35)
        ]
        lo, hi = d.reachable_openings(shoulders, 0.45)
        handles = d.handle_at(sign * openings)  # (A, 3)
        within = np.linalg.norm(handles[None] - shoulders[:, None], axis=-1) <= 0.45
        for k in range(count):
            if not within[k].any():
                assert lo[k] > hi[k]
                continue
            found = openings[within[k]]
            assert abs(found.min() - lo[k]) < 0.2 * DEG and abs(found.max() - hi[k]) < 0.2 * DEG


def test_the_hand_holds_the_handle_within_reach_while_the_door_swings_open():
    d = doorway()
    fps = 30.0
    # a shoulder walking at 1.1 m/s toward the door, 25 cm left of the handle
    t = np.arange(150) / fps
    shoulder = np.c_[np.full(150, 0.6), -1.6 + 1.1 * t, np.full(150, 1.35)]
    hold = door.hold_door(d, shoulder, 0.5, fps, speed=90 * DEG)
    assert hold.problem == ""
    grab, release = hold.held
    assert release - grab >= round(door.HOLD * fps)
    opening = hold.swing * d.sign
    assert np.all(np.diff(opening) >= -1e-12)  # the door never closes again
    assert np.all(opening[:grab] == 0.0) and abs(opening[-1] - door.OPEN) < 1e-9
    gap = np.linalg.norm(hold.target - shoulder, axis=-1)
    assert np.all(gap[grab : release + 1] <= door.REACH * 0.5 + 1e-9)
    np.testing.assert_allclose(hold.target, d.handle_at(hold.swing))
    assert np.all(hold.weight[grab : release + 1] == 1.0)
    # the grab follows the walk: the same walk started a frame later grabs a frame earlier
    early = door.hold_door(d, shoulder[1:], 0.5, fps, speed=90 * DEG)
    assert early.held[0] == grab - 1


def test_a_handle_never_in_reach_is_a_reason():
    d = doorway()
    shoulder = np.c_[np.full(60, 3.0), np.linspace(-2, 2, 60), np.full(60, 1.35)]
    hold = door.hold_door(d, shoulder, 0.5, 30.0)
    assert "out of the hand's reach" in hold.problem and hold.held == (0, -1)
    assert not hold.weight.any() and not hold.swing.any()


def test_the_curvature_of_a_sampled_circle_is_one_over_its_radius():
    a = np.linspace(0.0, np.pi, 400)
    circle = 1.7 * np.c_[np.cos(a), np.sin(a)]
    assert abs(door.sharpest_turn(circle) - 1 / 1.7) < 1e-3
    line = door.hermite_path(np.array([[0.0, 0.0], [0.0, 2.0]]), np.array([[0.0, 2.0]] * 2), 0.05)
    assert door.sharpest_turn(line) < 1e-9
    np.testing.assert_allclose(line[[0, -1]], [[0.0, 0.0], [0.0, 2.0]])


def test_candidate_paths_keep_the_radius_and_detour_around_a_blocked_point():
    """A doorway 3 m ahead, a goal 4.5 m beyond it and a 0.3 m post half way: every path is no
    sharper than the radius, ends on the goal, and where the straight way passes the post
    (the `blocked` callback, as the Blender side's trunk screen) the path goes around it."""
    d = door.Doorway(
        hinge=np.array([-0.45, 3.0]),
        handle=np.array([0.4, 2.95, 1.1]),
        sign=1.0,
        centre=np.array([0.0, 3.0]),
        through=np.array([0.0, 1.0]),
        along=np.array([1.0, 0.0]),
        width=0.9,
    )
    goal, post, radius = np.array([0.0, 7.5]), np.array([0.0, 5.25]), 1.6

    def blocked(path):
        gap = np.hypot(*(path - post).T)
        return path[np.argmin(gap)] if gap.min() < 0.45 else None

    rng = np.random.default_rng(7)
    straight = [door.candidate_path(rng, d, goal, 0.9, radius) for _ in range(40)]
    around = [door.candidate_path(rng, d, goal, 0.9, radius, blocked) for _ in range(40)]
    for path in straight + around:
        assert door.sharpest_turn(path) <= 1 / radius + 1e-9
        np.testing.assert_allclose(path[0], [0.0, 0.0])
        np.testing.assert_allclose(path[-1], goal, atol=1e-9)

    def gaps(paths):
        return np.array([np.hypot(*(p - post).T).min() for p in paths])

    assert (gaps(straight) < 0.45).sum() > 30  # the straight way mostly passes the post
    assert np.median(gaps(around)) > np.median(gaps(straight)) + 0.2
    assert (gaps(around) >= 0.45).sum() >= 15, "few paths go around the post"
