"""The arm IK and the body capsules of core, imported directly (no bpy), against independent
constructions: distances and angles between the solved joints, a hand-made capsule layout."""

import numpy as np
from helpers import core

arm = core("arm")
body = core("body")
clip = core("clip")


def arm_skeleton():
    names = ("chest", "upper", "fore", "hand", "finger")
    return clip.Skeleton(
        names=names,
        parents=np.array([-1, 0, 1, 2, 3]),
        rest=np.tile(np.eye(4), (5, 1, 1)),
        rotation_modes=("QUATERNION",) * 5,
    )


def look(direction):
    """A rotation whose Y axis is `direction` (as a Blender bone points along its Y)."""
    y = direction / np.linalg.norm(direction)
    x = np.cross(y, (1.0, 0.0, 0.0) if abs(y[0]) < 0.9 else (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def bent_arm(frames=5):
    """World matrices (N, 5, 4, 4) of an arm hanging down from a shoulder at 1.4 m, elbow
    bent 30 degrees forward (+y), a finger 8 cm beyond the wrist."""
    shoulder = np.array([0.2, 0.0, 1.4])
    elbow = shoulder + 0.28 * np.array([0.0, -0.2, -1.0]) / np.linalg.norm([0.0, -0.2, -1.0])
    wrist = elbow + 0.25 * np.array([0.0, 0.5, -0.85]) / np.linalg.norm([0.0, 0.5, -0.85])
    finger = wrist + np.array([0.0, 0.04, -0.07])
    heads = [shoulder + [-0.2, 0.0, 0.0], shoulder, elbow, wrist, finger]
    tails = [shoulder, elbow, wrist, finger, finger + [0.0, 0.0, -0.03]]
    world = np.tile(np.eye(4), (frames, 5, 1, 1))
    for b, (h, t) in enumerate(zip(heads, tails)):
        world[:, b, :3, :3] = look(np.asarray(t) - h)
        world[:, b, :3, 3] = h
    return world


def test_the_arm_reaches_a_target_keeping_its_lengths_plane_and_hand():
    sk = arm_skeleton()
    chain = arm.arm_chains(sk, {"upper_arm_l": "upper", "forearm_l": "fore", "hand_l": "hand"})["l"]
    assert chain.below == (4,)
    world = bent_arm()
    target = np.array([[0.35, 0.3, 1.1]] * 5)
    solved = arm.solve_arm(chain, world, target, np.ones(5))
    out = solved.world
    np.testing.assert_allclose(out[:, 3, :3, 3], target, atol=1e-9)
    np.testing.assert_allclose(solved.grip, target, atol=1e-9)
    np.testing.assert_allclose(solved.shortfall, 0.0, atol=1e-9)
    for a, b in ((1, 2), (2, 3), (3, 4)):  # bone lengths
        np.testing.assert_allclose(
            np.linalg.norm(out[:, b, :3, 3] - out[:, a, :3, 3], axis=-1),
            np.linalg.norm(world[:, b, :3, 3] - world[:, a, :3, 3], axis=-1),
            atol=1e-9,
        )
    # each bone's Y axis still points at its child's head
    for a, b in ((1, 2), (2, 3)):
        d = out[:, b, :3, 3] - out[:, a, :3, 3]
        np.testing.assert_allclose(out[:, a, :3, 1], d / np.linalg.norm(d, axis=-1)[:, None])
    # the hand and the finger keep their pose in the forearm
    for b in (3, 4):
        np.testing.assert_allclose(
            np.linalg.inv(out[:, 2]) @ out[:, b],
            np.linalg.inv(world[:, 2]) @ world[:, b],
            atol=1e-9,
        )

    # the elbow stays in the clip arm's plane turned about the shoulder onto the target: the
    # plane's normal (shoulder-wrist x shoulder-elbow) keeps its angle to the horizontal
    def normal(w):
        n = np.cross(w[:, 3, :3, 3] - w[:, 1, :3, 3], w[:, 2, :3, 3] - w[:, 1, :3, 3])
        return n / np.linalg.norm(n, axis=-1)[:, None]

    assert np.all(np.abs(normal(out)[:, 2] - normal(world)[:, 2]) < 0.25)
    assert np.all(normal(out)[:, 0] * normal(world)[:, 0] > 0)  # the same side


def test_weight_zero_is_the_clip_and_an_out_of_reach_target_is_a_shortfall():
    sk = arm_skeleton()
    chain = arm.arm_chains(sk, {"upper_arm_r": "upper", "forearm_r": "fore", "hand_r": "hand"})["r"]
    world = bent_arm()
    far = np.array([[1.5, 0.0, 1.4]] * 5)
    weight = arm.reach_weights(5, (2, 2), 2)
    np.testing.assert_allclose(weight, [0.0, 0.5, 1.0, 0.5, 0.0])
    solved = arm.solve_arm(chain, world, far, weight)
    np.testing.assert_allclose(solved.world[[0, 4]], world[[0, 4]], atol=1e-12)
    reach = 0.28 + 0.25
    assert solved.shortfall[2] > np.linalg.norm(far[2] - world[2, 1, :3, 3]) - reach - 1e-6
    assert np.linalg.norm(solved.grip[2] - world[2, 1, :3, 3]) <= reach + 1e-9
    assert abs(arm.arm_length(chain, world) - reach) < 1e-9


def test_capsules_follow_the_joints_and_scale_with_the_character():
    sk = clip.Skeleton(
        names=("hips", "thigh", "shin", "foot", "toe"),
        parents=np.array([-1, 0, 1, 2, 3]),
        rest=np.tile(np.eye(4), (5, 1, 1)),
        rotation_modes=("QUATERNION",) * 5,
    )
    world = np.tile(np.eye(4), (2, 5, 1, 1))
    world[:, :, :3, 3] = [
        [0, 0, 1.0],
        [0.1, 0, 0.95],
        [0.1, 0, 0.5],
        [0.1, 0, 0.08],
        [0.1, 0.15, 0],
    ]
    bone_map = {"hips": "hips"} | {
        "%s_%s" % (r, s): r for r in ("thigh", "shin", "foot", "toe") for s in "lr"
    }
    capsules = body.body_capsules(sk, bone_map, 2.0)
    assert capsules.names == (
        "thigh_l", "shin_l", "foot_l", "toe_l", "thigh_r", "shin_r", "foot_r", "toe_r"
    )  # fmt: skip
    assert capsules.radii[1] == 2 * body.RADII["shin"]
    seg = capsules.segments(world)
    np.testing.assert_allclose(seg[0, 0], [[0.1, 0, 0.95], [0.1, 0, 0.5]])  # hip to knee
    # the toes: from the ball along the toe bone (its Y axis, here +y), the length scaled
    np.testing.assert_allclose(seg[0, 3], [[0.1, 0.15, 0], [0.1, 0.15 + 2 * body.TOE_LENGTH, 0]])
    centres, radii, owner = capsules.spheres(world)
    shin = centres[1, owner == 1]
    # spheres from knee to ankle, at most half a radius apart
    np.testing.assert_allclose(shin[[0, -1]], [[0.1, 0, 0.5], [0.1, 0, 0.08]])
    assert (
        np.diff(shin[:, 2]).max() < 0
        and np.abs(np.diff(shin[:, 2])).max() <= radii[owner == 1][0] / 2
    )
    depth = body.penetration(np.array([0.05, 0.2, 0.01]), np.array([False, False, True]), 0.1)
    np.testing.assert_allclose(depth, [0.05, 0.0, 0.11])


def test_a_grip_point_on_the_hand_reaches_the_target_with_the_hand_kept_in_the_forearm():
    sk = arm_skeleton()
    chain = arm.arm_chains(sk, {"upper_arm_l": "upper", "forearm_l": "fore", "hand_l": "hand"})["l"]
    world = bent_arm()
    target = np.array([[0.3, 0.45, 1.25]] * 5)
    solved = arm.solve_arm(chain, world, target, np.ones(5), grip=0.05)
    palm = arm.grip_points(chain, solved.world, 0.05)
    np.testing.assert_allclose(palm, target, atol=1e-9)
    np.testing.assert_allclose(solved.grip, target, atol=1e-9)
    np.testing.assert_allclose(
        np.linalg.inv(solved.world[:, 2]) @ solved.world[:, 3],
        np.linalg.inv(world[:, 2]) @ world[:, 3],
        atol=1e-9,
    )
    longer = arm.arm_length(chain, world, 0.05)
    assert arm.arm_length(chain, world) < longer < arm.arm_length(chain, world) + 0.05 + 1e-9


def test_the_trunk_leans_into_a_reach_rigidly_about_its_pivot():
    """The trunk (the chest bone and all it carries) turns about the chest's head so that the
    shoulder moves `angle` toward the target, in the plane of pivot, shoulder and target (no
    further than onto the line to it); at weight 0 nothing moves, and the bones keep their
    shapes (the turn is rigid): checked against the angle measured between the vectors."""
    sk = arm_skeleton()
    chain = arm.arm_chains(sk, {"upper_arm_l": "upper", "forearm_l": "fore", "hand_l": "hand"})["l"]
    world = bent_arm()
    pivot = world[:, 0, :3, 3] - [0.0, 0.0, 0.45]  # (the chest's head is the pivot below)
    world[:, 0, :3, 3] = pivot
    target = np.array([0.6, 0.5, 1.2])
    weight = np.array([0.0, 0.25, 0.5, 1.0, 1.0])
    out = arm.lean_trunk(world, range(5), 0, chain.upper, target, np.radians(15.0), weight)
    before, after = world[:, 1, :3, 3] - pivot, out[:, 1, :3, 3] - pivot

    def angle(a, b):
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    np.testing.assert_allclose(angle(before, after), 15.0 * weight, atol=1e-6)
    # toward the target: the angle to it shrinks by as much
    to = target - pivot
    np.testing.assert_allclose(angle(before, to) - angle(after, to), 15.0 * weight, atol=1e-6)
    np.testing.assert_allclose(out[0], world[0], atol=1e-12)
    # rigid: every bone keeps its place relative to the chest
    np.testing.assert_allclose(
        np.linalg.inv(out[:, :1]) @ out, np.linalg.inv(world[:, :1]) @ world, atol=1e-9
    )
    np.testing.assert_allclose(
        arm.leaned_points(world[:, 1, :3, 3], pivot, target, np.radians(15.0), weight),
        out[:, 1, :3, 3],
        atol=1e-12,
    )
    # a target nearer than the angle: the shoulder turns onto the line to it, no further
    near = pivot[0] + 1.0 * (world[0, 1, :3, 3] - pivot[0]) + [0.0, 0.05, 0.0]
    onto = arm.leaned_points(world[:, 1, :3, 3], pivot, near, np.radians(40.0))
    np.testing.assert_allclose(angle(onto - pivot, near - pivot), 0.0, atol=1e-5)
