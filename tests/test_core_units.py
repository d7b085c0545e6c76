"""Direct unit tests of the core, numpy only: the deformations against closed forms, the placement
inverse, contact intervals and bone-name splitting."""

import numpy as np
import pytest
from helpers import core

RNG = np.random.default_rng(7)


def straight_walk(n=40, length=1.2, theta0=0.0, origin=(0.0, 0.0)):
    """A trajectory of n equal steps along the facing (yaw theta0; 0 faces +Y)."""
    forward = np.array([-np.sin(theta0), np.cos(theta0)])
    xy = np.asarray(origin) + np.linspace(0.0, length, n + 1)[:, None] * forward
    return core("trajectory").GroundTrajectory(xy=xy, theta=np.full(n + 1, theta0))


def wavy_walk(n=60):
    """A walk whose speed and heading vary (a captured cycle's root is never uniform)."""
    t = np.linspace(0, 1, n + 1)
    xy = np.stack([0.05 * np.sin(4 * np.pi * t), 1.3 * t + 0.04 * np.sin(2 * np.pi * t)], -1)
    theta = 0.08 * np.sin(2 * np.pi * t) + 0.1 * t
    origin, yaw = np.array([2.0, -1.0]), 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    xy = origin + xy @ np.array([[c, s], [-s, c]])
    return core("trajectory").GroundTrajectory(xy=xy, theta=theta + yaw)


def test_turn_bends_a_straight_walk_into_the_closed_form_polygon():
    deform = core("deform")
    n, length, phi = 40, 1.2, np.radians(50)
    shape = deform.TrajectoryShape.of(straight_walk(n, length), "UNIFORM")
    k = np.arange(1, n + 1) * phi / n
    step = length / n * np.exp(1j * k)  # forward (+Y) as the real axis, left as imaginary
    expected = np.sum(step)
    x, y, theta = deform.end_placement(shape, 0.0, phi, 0.0)
    assert y == pytest.approx(expected.real, abs=1e-9)
    assert x == pytest.approx(-expected.imag, abs=1e-9)  # a left turn ends on the left
    assert theta == pytest.approx(phi)


def test_a_step_to_rest_turns_while_it_moves_and_orients_evenly():
    """Issue 12: the turn goes with the share of the path (a body standing still on its plant
    does not turn over it), the final orientation evenly over the frames (packed into the
    moving frames it doubled the yaw rate there)."""
    deform = core("deform")
    walk = straight_walk(20, 1.0)
    rest = core("trajectory").GroundTrajectory(
        xy=np.concatenate([walk.xy, np.repeat(walk.xy[-1:], 20, axis=0)]),
        theta=np.zeros(len(walk.xy) + 20),
    )
    shape = deform.TrajectoryShape.of(rest)
    phi, psi = np.radians(40), np.radians(-60)
    turned = deform.deform_trajectory(shape, 0.0, phi, 0.0).theta
    oriented = deform.deform_trajectory(shape, 0.0, 0.0, psi).theta
    frames = np.arange(len(turned))
    np.testing.assert_allclose(turned[:21], phi * frames[:21] / 20, atol=1e-12)
    np.testing.assert_allclose(turned[20:], phi, atol=1e-12)  # standing: no more turn
    np.testing.assert_allclose(oriented, psi * frames / frames[-1], atol=1e-12)
    end = deform.end_placement(shape, 0.0, phi, psi)
    assert end[2] == pytest.approx(phi + psi)


def test_stretch_and_orientation_on_a_straight_walk():
    deform = core("deform")
    for weighting in deform.STRETCH_WEIGHTINGS:
        shape = deform.TrajectoryShape.of(straight_walk(30, 1.0), weighting)
        x, y, theta = deform.end_placement(shape, 0.35, 0.0, np.radians(-20))
        assert (x, y, theta) == pytest.approx((0.0, 1.35, np.radians(-20)), abs=1e-12)
        traj = deform.deform_trajectory(shape, 0.35, 0.0, np.radians(-20))
        assert traj.path_length() == pytest.approx(1.35)
        np.testing.assert_allclose(traj.xy[:, 0], 0.0, atol=1e-12)  # orientation keeps the path


@pytest.mark.parametrize("weighting", ["DISPLACEMENT", "UNIFORM"])
def test_deformed_last_frame_is_the_end_placement(weighting):
    deform = core("deform")
    shape = deform.TrajectoryShape.of(wavy_walk(), weighting)
    params = np.stack(
        [RNG.uniform(-0.5, 0.8, 50), RNG.uniform(-1.2, 1.2, 50), RNG.uniform(-1, 1, 50)]
    )
    traj = deform.deform_trajectory(shape, *params)
    np.testing.assert_allclose(
        traj.in_start_frame()[:, -1], deform.end_placement(shape, *params), atol=1e-12
    )
    # Stretch adds exactly its length to the path, whatever the weighting and the turn.
    base = deform.deform_trajectory(shape, 0.0, params[1], 0.0).path_length()
    np.testing.assert_allclose(traj.path_length() - base, params[0], atol=1e-9)


def test_placements_do_not_depend_on_where_the_clip_was_captured():
    deform = core("deform")
    a = deform.TrajectoryShape.of(straight_walk(25, 1.1))
    b = deform.TrajectoryShape.of(straight_walk(25, 1.1, theta0=2.1, origin=(-3.0, 5.0)))
    for p in ((0.2, 0.4, -0.3), (-0.3, -0.8, 0.5)):
        np.testing.assert_allclose(deform.end_placement(a, *p), deform.end_placement(b, *p))


def test_doubling_every_length_doubles_every_distance():
    deform = core("deform")
    walk = wavy_walk()
    big = core("trajectory").GroundTrajectory(xy=2 * walk.xy, theta=walk.theta)
    one, two = deform.TrajectoryShape.of(walk), deform.TrajectoryShape.of(big)
    end1 = deform.end_placement(one, 0.3, 0.6, -0.2)
    end2 = deform.end_placement(two, 0.6, 0.6, -0.2)
    np.testing.assert_allclose(end2[:2], 2 * end1[:2], atol=1e-12)
    assert end2[2] == pytest.approx(end1[2])


@pytest.mark.parametrize("weighting", ["DISPLACEMENT", "UNIFORM"])
def test_placement_inverse_recovers_reachable_targets(weighting):
    deform = core("deform")
    shape = deform.TrajectoryShape.of(wavy_walk(), weighting)
    limits = deform.ParameterLimits()
    lo, hi = limits.stretch_range(shape.path_length)
    truth = np.stack(
        [
            RNG.uniform(0.8 * lo, 0.8 * hi, 200),
            RNG.uniform(-0.9 * limits.turn, 0.9 * limits.turn, 200),
            RNG.uniform(-0.9 * limits.orientation, 0.9 * limits.orientation, 200),
        ]
    )
    targets = deform.end_placement(shape, *truth)
    solution = deform.solve_placement(shape, targets, limits)
    assert solution.reachable.all()
    reached = deform.end_placement(shape, solution.stretch, solution.turn, solution.orientation)
    np.testing.assert_allclose(reached[:, :2], targets[:, :2], atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (reached[:, 2] - targets[:, 2]))), 0, atol=1e-9)
    assert (solution.stretch >= lo).all() and (solution.stretch <= hi).all()


def test_placement_inverse_out_of_reach_gives_the_nearest_reachable():
    deform = core("deform")
    shape = deform.TrajectoryShape.of(straight_walk(40, 1.2))
    limits = deform.ParameterLimits()
    far = np.array([0.0, 10.0, 0.0])  # far beyond the longest stretch, straight ahead
    solution = deform.solve_placement(shape, far, limits)
    assert not solution.reachable
    assert solution.placement[1] == pytest.approx(1.2 + limits.stretch_range(1.2)[1], abs=1e-6)
    # No sampled reachable placement is nearer to the target than the one returned.
    s_lo, s_hi = limits.stretch_range(1.2)
    grid = np.meshgrid(np.linspace(s_lo, s_hi, 41), np.linspace(-limits.turn, limits.turn, 61))
    ends = deform.end_placement(shape, grid[0], grid[1], 0.0)
    nearest = np.linalg.norm(ends[..., :2] - far[:2], axis=-1).min()
    assert np.linalg.norm(solution.placement[:2] - far[:2]) <= nearest + 1e-6


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_parameters_must_be_finite(bad):
    deform = core("deform")
    shape = deform.TrajectoryShape.of(straight_walk())
    with pytest.raises(core("clip").MobilityError, match="finite"):
        deform.deform_trajectory(shape, bad, 0.0, 0.0)


def test_contact_mask_and_runs_are_inverse():
    contacts = core("contacts")
    mask = RNG.random(200) < 0.6
    starts, ends = contacts.runs(mask)
    np.testing.assert_array_equal(contacts.contact_mask(list(zip(starts, ends)), 200), mask)
    assert np.all(ends >= starts) and np.all(starts[1:] > ends[:-1] + 1)


def test_a_wrapping_interval_covers_both_ends():
    contacts = core("contacts")
    mask = contacts.contact_mask([(8, 1), (4, 5)], 10)
    assert mask.tolist() == [1, 1, 0, 0, 1, 1, 0, 0, 1, 1]


def test_intervals_from_marker_events():
    contacts = core("contacts")
    # A plant held from the start, two plants, one with no release that holds to the end;
    # events outside the clip are dropped.
    assert contacts.intervals_from_events([10, 30, 55, 99], [4, 20, 41, -1], 60) == [
        (0, 4),
        (10, 20),
        (30, 41),
        (55, 59),
    ]
    assert contacts.intervals_from_events([], [], 10) == []


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("DEF-thigh.L.001", ("DEF", "l", "thigh001", False)),
        ("ORG-shin.R", ("ORG", "r", "shin", False)),
        ("MCH-foot_ik.L", ("MCH", "l", "footik", True)),
        ("mixamorig:LeftUpLeg", ("", "l", "upleg", False)),
        ("mixamorig:RightToeBase", ("", "r", "toebase", False)),
        ("thigh_l", ("", "l", "thigh", False)),
        ("calf_r", ("", "r", "calf", False)),
        ("Bip01 L Thigh", ("", "l", "bip01thigh", False)),
        ("L_Knee", ("", "l", "knee", False)),
        ("foot.R", ("", "r", "foot", False)),
        ("Hips", ("", "", "hips", False)),
        ("LeftFoot_IK_pole", ("", "l", "footikpole", True)),
    ],
)
def test_bone_names_split_into_prefix_side_and_stem(name, expected):
    assert core("bonemap").split_name(name) == expected
