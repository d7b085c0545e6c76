"""The leg IK and rotation algebra of core, imported directly (no bpy), against independent
constructions: law-of-cosines knees, Rodrigues' formula and quaternion products."""

import dataclasses

import numpy as np
import pytest
from helpers import core

ik = core("ik")
rotations = core("rotations")
RNG_SEED = 7


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rodrigues(axis, angle):
    """R = I + sin(a) K + (1 - cos(a)) K^2, K the cross-product matrix of the unit axis."""
    axis, angle = unit(np.asarray(axis, dtype=float)), np.asarray(angle, dtype=float)
    x, y, z = np.moveaxis(axis, -1, 0)
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(axis.shape + (3,))
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def random_rotations(rng, count):
    axis = unit(rng.normal(size=(count, 3)))
    angle = rng.uniform(-np.pi, np.pi, count)
    return axis, angle, rodrigues(axis, angle)


def hamilton(p, q):
    pw, pv, qw, qv = p[..., :1], p[..., 1:], q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, -1, keepdims=True)
    return np.concatenate([w, pw * qv + qw * pv + np.cross(pv, qv)], -1)


def quaternion_rotate(q, v):
    """q v q*, the vector part."""
    conj = q * [1.0, -1.0, -1.0, -1.0]
    return hamilton(hamilton(q, np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], -1)), conj)[
        ..., 1:
    ]


# --- two-bone IK ------------------------------------------------------------------------------


def random_legs(rng, count, reach_fraction):
    """Hips, bone lengths, unit plane normals and targets at `reach_fraction` (count,) of the
    full extension from the hip."""
    hip = rng.normal(size=(count, 3))
    upper, lower = rng.uniform(0.3, 0.6, count), rng.uniform(0.3, 0.6, count)
    normal = unit(rng.normal(size=(count, 3)))
    direction = unit(rng.normal(size=(count, 3)))
    target = hip + (reach_fraction * (upper + lower))[:, None] * direction
    return hip, upper, lower, normal, target


def test_two_bone_reaches_a_target_in_reach_with_the_law_of_cosines_knee():
    rng = np.random.default_rng(RNG_SEED)
    count = 500
    # from a deeply bent leg to the original extension (reached exactly, no soft zone)
    fraction = rng.uniform(0.3, 0.99, count)
    hip, upper, lower, normal, target = random_legs(rng, count, fraction)
    lower = np.maximum(lower, upper * 0.8)  # so that 0.3 of the full length is within reach
    dist = np.linalg.norm(target - hip, axis=-1)
    knee, ankle, shortfall = ik.solve_two_bone(hip, upper, lower, dist, normal, target)

    np.testing.assert_allclose(ankle, target, atol=1e-12)
    np.testing.assert_allclose(shortfall, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(knee - hip, axis=-1), upper, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ankle - knee, axis=-1), lower, rtol=1e-12)
    # the oracle: the hip's angle from the law of cosines, toward the pole normal x direction
    d = unit(target - hip)
    pole = unit(np.cross(normal, d))
    alpha = np.arccos((upper**2 + dist**2 - lower**2) / (2 * upper * dist))
    expected = hip + upper[:, None] * (np.cos(alpha)[:, None] * d + np.sin(alpha)[:, None] * pole)
    np.testing.assert_allclose(knee, expected, atol=1e-9)
    # the knee is in the plane through the hip and the target that keeps the given normal's
    # part perpendicular to the hip-target line
    in_plane = unit(normal - np.sum(normal * d, -1, keepdims=True) * d)
    np.testing.assert_allclose(np.sum((knee - hip) * in_plane, -1), 0.0, atol=1e-12)


def test_two_bone_out_of_reach_extends_fully_and_reports_the_shortfall():
    rng = np.random.default_rng(RNG_SEED + 1)
    count = 300
    hip, upper, lower, normal, target = random_legs(rng, count, rng.uniform(1.5, 3.0, count))
    full = upper + lower
    knee, ankle, shortfall = ik.solve_two_bone(hip, upper, lower, 0.95 * full, normal, target)
    dist = np.linalg.norm(target - hip, axis=-1)
    d = unit(target - hip)
    # well past the soft zone the reach is full extension, to exp(-(0.5 * full) / soft zone)
    np.testing.assert_allclose(ankle, hip + full[:, None] * d, atol=1e-9)
    np.testing.assert_allclose(knee, hip + upper[:, None] * d, atol=1e-4)  # straight leg
    np.testing.assert_allclose(shortfall, dist - full, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(knee - hip, axis=-1), upper, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ankle - knee, axis=-1), lower, rtol=1e-12)


def test_two_bone_reach_eases_out_continuously_and_never_overshoots():
    """Through the soft zone the ankle's distance rises monotonically and smoothly to full
    extension; the shortfall is what is left of the distance."""
    hip, normal = np.zeros(3), np.array([1.0, 0.0, 0.0])
    upper, lower = 0.45, 0.42
    full = upper + lower
    dist = np.linspace(0.8 * full, 1.5 * full, 2001)
    target = dist[:, None] * unit(np.array([0.0, 0.3, -1.0]))
    _, ankle, shortfall = ik.solve_two_bone(hip, upper, lower, 0.9 * full, normal, target)
    reach = np.linalg.norm(ankle, axis=-1)
    step = np.diff(reach)
    assert np.all(step >= 0) and np.all(reach <= full + 1e-12)
    assert step.max() <= np.diff(dist).max() * (1 + 1e-9)  # no jump: slope at most 1
    held = dist <= (1 - ik.SOFT_ZONE) * full
    np.testing.assert_allclose(reach[held], dist[held], rtol=1e-12)
    np.testing.assert_allclose(shortfall, dist - reach, atol=1e-12)


def test_two_bone_broadcasts_over_leading_axes():
    rng = np.random.default_rng(RNG_SEED + 2)
    hip, upper, lower, normal, target = random_legs(rng, 24, rng.uniform(0.5, 1.4, 24))
    dist = np.linalg.norm(target - hip, axis=-1)
    flat = ik.solve_two_bone(hip, upper, lower, dist, normal, target)
    shaped = ik.solve_two_bone(
        *(a.reshape((4, 6) + a.shape[1:]) for a in (hip, upper, lower, dist, normal, target))
    )
    for a, b in zip(flat, shaped):
        np.testing.assert_array_equal(a, b.reshape(a.shape))


def test_partial_rotation_turns_part_of_the_angle_about_the_same_axis():
    rng = np.random.default_rng(RNG_SEED + 3)
    axis = unit(rng.normal(size=(200, 3)))
    angle = rng.uniform(-0.95 * np.pi, 0.95 * np.pi, 200)
    weight = rng.uniform(0.0, 1.0, 200)
    got = ik.partial_rotation(rodrigues(axis, angle), weight)
    np.testing.assert_allclose(got, rodrigues(axis, weight * angle), atol=1e-12)
    none = ik.partial_rotation(rodrigues(axis, angle), np.zeros(200))
    np.testing.assert_array_equal(none, np.broadcast_to(np.eye(3), none.shape))


# --- rotation conversions ---------------------------------------------------------------------


@pytest.fixture
def random():
    return random_rotations(np.random.default_rng(RNG_SEED + 4), 400)


def test_quaternion_round_trip_and_vector_rotation(random):
    axis, angle, m = random
    q = rotations.matrix_to_quaternion(m)
    half = angle[:, None] / 2
    expected = np.concatenate([np.cos(half), np.sin(half) * axis], -1)
    expected *= np.where(expected[:, :1] < 0, -1.0, 1.0)  # w >= 0
    np.testing.assert_allclose(q, expected, atol=1e-12)
    np.testing.assert_allclose(rotations.quaternion_to_matrix(q), m, atol=1e-12)
    v = np.random.default_rng(1).normal(size=(len(m), 3))
    np.testing.assert_allclose(quaternion_rotate(q, v), np.einsum("nij,nj->ni", m, v), atol=1e-12)
    # Blender normalises quaternion channels before use
    np.testing.assert_allclose(rotations.quaternion_to_matrix(3.0 * q), m, atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_round_trip_in_every_order(random, order):
    _, _, m = random
    angles = rotations.matrix_to_euler(m, order)
    assert np.all(np.abs(angles) <= np.pi + 1e-12)
    basis = np.eye(3)
    # the first letter's axis is applied first: R = R_3 R_2 R_1 about the fixed axes
    expected = np.eye(3)
    for letter in order:
        a = "XYZ".index(letter)
        expected = rodrigues(basis[a], angles[:, a]) @ expected
    np.testing.assert_allclose(expected, m, atol=1e-9)
    np.testing.assert_allclose(rotations.euler_to_matrix(angles, order), m, atol=1e-9)
    channels = np.concatenate([angles, np.zeros((len(m), 1))], -1)
    np.testing.assert_allclose(rotations.channels_to_matrix(channels, order), m, atol=1e-9)


def test_axis_angle_round_trip(random):
    axis, angle, m = random
    scaled = np.concatenate([angle[:, None], 2.5 * axis], -1)  # the axis need not be unit
    np.testing.assert_allclose(rotations.axis_angle_to_matrix(scaled), m, atol=1e-12)
    channels = rotations.matrix_to_channels(m, "AXIS_ANGLE")
    np.testing.assert_allclose(np.linalg.norm(channels[:, 1:], axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotations.channels_to_matrix(channels, "AXIS_ANGLE"), m, atol=1e-12)
    identity = rotations.axis_angle_to_matrix(np.array([0.7, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(identity, np.eye(3))  # a zero axis, as in Blender


@pytest.mark.parametrize("mode", rotations.ROTATION_MODES)
def test_channels_are_continuous_and_round_trip_in_every_mode(mode):
    """A smooth turn through several full revolutions: channels that give the same matrices
    back, quaternions that keep their hemisphere and angles that do not wrap."""
    t = np.linspace(0.01, 1.0, 240)
    axis = unit(np.stack([np.cos(3 * t), np.sin(2 * t), 0.5 + t], -1))
    m = rodrigues(axis, 5 * np.pi * t)
    channels = rotations.matrix_to_channels(m, mode)
    np.testing.assert_allclose(rotations.channels_to_matrix(channels, mode), m, atol=1e-9)
    if mode == "QUATERNION":
        assert np.all(np.sum(channels[1:] * channels[:-1], -1) > 0)
    else:
        assert np.abs(np.diff(channels, axis=0)).max() < np.pi


@pytest.mark.parametrize("mode", rotations.ROTATION_MODES)
def test_channels_of_several_bones_at_once_are_each_bones_own(mode):
    """Bones of one mode converted in one go (frames first, then bones) get the channels each
    bone gets alone, each kept close to its own reference (its hemisphere, its Euler turn)."""
    rng = np.random.default_rng(RNG_SEED)
    t = np.linspace(0.0, 1.0, 40)
    bones = [rodrigues(unit(rng.normal(size=3)) + 0.2 * t[:, None], 3 * t + k) for k in range(3)]
    m = np.stack(bones, axis=1)  # (frames, bones, 3, 3)
    alone = [rotations.matrix_to_channels(b, mode) for b in bones]
    turn = [2 * np.pi, 0.0, 0.0, 0.0] if mode == "AXIS_ANGLE" else [2 * np.pi] * 3 + [0.0]
    reference = np.stack([-a[0] if mode == "QUATERNION" else a[0] + turn for a in alone])
    together = rotations.matrix_to_channels(m, mode, reference)
    for k, b in enumerate(bones):
        own = rotations.matrix_to_channels(b, mode, reference[k])
        np.testing.assert_array_equal(together[:, k], own)
        np.testing.assert_allclose(rotations.channels_to_matrix(own, mode), b, atol=1e-9)
        assert not np.allclose(own, alone[k])  # the reference decided: a sign or a turn


def test_rotation_angle_between(random):
    _, angle, m = random
    _, _, other = random_rotations(np.random.default_rng(2), len(m))
    np.testing.assert_allclose(
        rotations.rotation_angle_between(other, other @ m), np.abs(angle), atol=1e-9
    )
    tiny = rodrigues(np.array([0.0, 0.0, 1.0]), 1e-9)
    np.testing.assert_allclose(rotations.rotation_angle_between(np.eye(3), tiny), 1e-9, rtol=1e-6)


def test_a_planted_foot_pivots_on_its_ball_within_the_capture_and_its_rate():
    """Issue 24: the body turns 1 rad over a planted foot; the foot swivels about its ball (the
    ball stays) so its heading against the pelvis stays within the capture's range, never
    changing faster than the pivot rate, from 0 at the contact's first frame."""
    legs = core("legs")
    n, rate = 30, 0.2
    frames = np.ones(n)

    def column(*v):
        return np.array(v, dtype=float)[:, None] * frames

    hip, knee, ankle = column(0, 0, 0.85), column(0, 0.1, 0.45), column(0, 0, 0.08)
    ball = column(0, 0.15, 0.0)
    twist = np.linspace(0.0, 1.0, n)
    c, s = np.cos(twist), np.sin(twist)
    turn = np.zeros((3, 3, n))
    turn[0, 0] = turn[1, 1] = c
    turn[0, 1], turn[1, 0], turn[2, 2] = -s, s, 1.0
    rel = ankle - ball
    plant = ball + np.stack([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
    held = np.arange(n) > 0
    timing = legs.FootTiming(
        hold=np.arange(n),
        roll_rises=np.full(n - 1, 1.0),
        roll_falls=np.full(n - 1, 1.0),
        joint_rates=np.ones(3),
        facing=np.full(n, np.pi / 2),
        heading_lo=np.full(n, -0.1),
        heading_hi=np.full(n, 0.1),
        plant_start=np.zeros(n, dtype=int),
        held=held,
        pivot_rates=np.full(n - 1, rate),
        continued=np.zeros(n, dtype=bool),  # no plant begun before the first frame
        pivot=True,
    )
    out = legs.solve_joints_cf(hip, knee, ankle, ball - ankle, ball, plant, turn, frames, timing)
    foot, target = out[2], out[5]
    forward = np.einsum("ij...,j...->i...", foot, ball - ankle)
    heading = np.arctan2(forward[1], forward[0]) - np.pi / 2
    np.testing.assert_allclose(heading, np.clip(twist, -0.1, 0.1), atol=1e-9)
    new_ball = target + np.einsum("ij...,j...->i...", foot, ball - ankle)
    np.testing.assert_allclose(new_ball, ball, atol=1e-9)  # the ball held
    # without the pivot the foot turns with the plant
    off = legs.solve_joints_cf(
        hip, knee, ankle, ball - ankle, ball, plant, turn, frames, timing.without_pivot()
    )
    forward = np.einsum("ij...,j...->i...", off[2], ball - ankle)
    np.testing.assert_allclose(np.arctan2(forward[1], forward[0]) - np.pi / 2, twist, atol=1e-9)
    # a body turning faster than the rate: the pivot rises early but never faster
    fast = dataclasses.replace(timing, pivot_rates=np.full(n - 1, 0.02))
    out = legs.solve_joints_cf(hip, knee, ankle, ball - ankle, ball, plant, turn, frames, fast)
    forward = np.einsum("ij...,j...->i...", out[2], ball - ankle)
    pivot = (np.arctan2(forward[1], forward[0]) - np.pi / 2) - twist
    assert pivot[0] == 0.0 and np.abs(np.diff(pivot)).max() <= 0.02 + 1e-9
    assert pivot.min() < -0.5  # as far as the rate lets it from the contact on
