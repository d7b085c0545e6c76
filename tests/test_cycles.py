"""Clip kinds and cycle extraction: synthetic takes (core only, no bpy) and every sample clip."""

from types import SimpleNamespace

import numpy as np
import pytest
from helpers import SAMPLE_BLENDS, bone_map, core, read_sample, skeleton, submodule

# --- synthetic takes ------------------------------------------------------------------------

N, PERIOD = 160, 40


def foot_contacts(intervals, n=N, cyclic=False):
    return core("contacts").FootContacts(
        fps=30.0, frame_count=n, floor=0.0, cyclic=cyclic, intervals=intervals
    )


def local_pose(positions, root_speed):
    cycles = core("cycles")
    return cycles.LocalPose(
        positions=positions,
        velocities=np.gradient(positions, axis=0) * 30.0,
        feet=(3, 4),
        root_speed=np.asarray(root_speed, dtype=float),
        frames=np.arange(len(positions)) + 1.0,  # scene frames start at 1
        fps=30.0,
    )


def gait(amplitude):
    """(N, 5, 3) positions swinging with the gait period, `amplitude` (N,) metres."""
    phase = 2 * np.pi * np.arange(N) / PERIOD
    positions = np.zeros((N, 5, 3))
    positions[:, :, 1] = (amplitude * np.sin(phase))[:, None] * np.linspace(0.2, 1, 5)
    positions[:, :, 2] = np.linspace(1, 0, 5)
    return positions


WALK = {
    "l": ((5, 20), (45, 60), (85, 100), (125, 140)),
    "r": ((0, 0), (25, 40), (65, 80), (105, 120), (145, 159)),
}


def test_the_steadiest_gait_cycle_wins():
    cycles = core("cycles")
    # The stride grows over the first cycle (a start from a walk), then stays.
    amplitude = np.minimum(0.3 + np.arange(N) / 60.0, 0.8)
    choice = cycles.extract_cycle(foot_contacts(WALK), local_pose(gait(amplitude), np.ones(N)))
    assert choice.kind == cycles.CYCLE
    assert (choice.start, choice.end) in ((45, 85), (65, 105), (85, 125), (105, 145))
    assert choice.foot_mismatch < 1e-9 and choice.joint_mismatch < 1e-9
    assert choice.start in [c[0] for found in choice.contacts.values() for c in found]
    assert "Cycle frames %d-%d" % (choice.start + 1, choice.end + 1) in choice.reason


def test_the_end_moves_to_the_best_matching_frame():
    cycles = core("cycles")
    late = {"l": ((5, 20), (46, 60), (85, 100), (125, 140)), "r": WALK["r"]}
    positions = gait(np.full(N, 0.5))
    choice = cycles.extract_cycle(foot_contacts(late), local_pose(positions, np.ones(N)))
    assert choice.end - choice.start == PERIOD and choice.foot_mismatch < 1e-9


def test_rest_step_rest_is_a_step():
    cycles = core("cycles")
    intervals = {"l": ((0, 30), (46, 159)), "r": ((0, 49), (65, 159))}
    root_speed = np.where((np.arange(N) > 30) & (np.arange(N) < 65), 0.8, 0.02)
    pose = local_pose(gait(np.zeros(N)), root_speed)
    contacts = foot_contacts(intervals)
    assert cycles.rest_segments(contacts, pose) == [(0, 30), (65, 159)]
    choice = cycles.extract_cycle(contacts, pose)
    assert (choice.kind, choice.start, choice.end) == (cycles.STEP, 0, 159)
    assert "left step 31-47, right step 50-66" in choice.reason


def test_a_short_double_support_rests_only_at_the_clip_ends():
    cycles = core("cycles")
    intervals = {"l": ((0, 4), (20, 40), (46, 159)), "r": ((0, 22), (36, 52))}
    contacts = foot_contacts(intervals)
    pose = local_pose(gait(np.zeros(N)), np.full(N, 0.05))
    # Double supports 0-4 (at the start), 20-22, 36-40 and 46-52 (7 frames, 0.23 s).
    assert cycles.rest_segments(contacts, pose) == [(0, 4)]
    shorter = cycles.CycleSettings(min_rest=0.2)
    assert cycles.rest_segments(contacts, pose, shorter) == [(0, 4), (46, 52)]
    moving = local_pose(gait(np.zeros(N)), np.full(N, 0.5))
    assert cycles.rest_segments(contacts, moving) == []


def test_a_cyclic_clip_is_its_own_cycle():
    cycles = core("cycles")
    contacts = foot_contacts({"l": ((30, 10),), "r": ((10, 30),)}, n=PERIOD + 1, cyclic=True)
    positions = gait(np.full(N, 0.5))[: PERIOD + 1]
    choice = cycles.extract_cycle(contacts, local_pose(positions, np.ones(PERIOD + 1)))
    assert (choice.kind, choice.start, choice.end) == (cycles.CYCLE, 0, PERIOD)
    assert choice.contacts["l"] == ((0, 10), (30, 40)) and "cyclic" in choice.reason


def test_no_cycle_and_no_rest_raises_a_clear_error():
    cycles = core("cycles")
    clip = core("clip")
    contacts = foot_contacts({"l": ((5, 20),), "r": ((25, 40),)})
    pose = local_pose(gait(np.full(N, 0.5)), np.ones(N))
    with pytest.raises(clip.MobilityError, match=r"no steady gait cycle.*set the range by hand"):
        cycles.extract_cycle(contacts, pose)


def test_a_range_set_by_hand_is_evaluated():
    cycles = core("cycles")
    clip = core("clip")
    contacts = foot_contacts(WALK)
    pose = local_pose(gait(np.full(N, 0.5)), np.ones(N))
    choice = cycles.evaluate_range(contacts, pose, 50, 70)
    assert choice.kind == cycles.CYCLE and "set by hand" in choice.reason
    feet = cycles.pose_mismatch(pose, 50, 70)[0]
    assert choice.foot_mismatch == pytest.approx(feet) and choice.foot_mismatch > 0.1
    assert choice.contacts == {"l": ((50, 60),), "r": ((65, 70),)}
    with pytest.raises(clip.MobilityError, match="not inside the clip"):
        cycles.evaluate_range(contacts, pose, 70, 50)
    with pytest.raises(clip.MobilityError, match="unknown clip kind"):
        cycles.evaluate_range(contacts, pose, 50, 70, kind="JUMP")


def test_local_pose_removes_the_ground_trajectory():
    cycles = core("cycles")
    trajectory = core("trajectory")
    sk = skeleton()
    n = 3 * PERIOD + 1
    local = np.tile(np.eye(4), (n, len(sk.names), 1, 1))
    local[..., :3, 3] = gait(np.full(N, 0.4))[:n, -1:, :] + np.arange(len(sk.names))[:, None]
    # Walk forward round a circle to the left: in the ground frame, the pose and the velocities
    # repeat every period.
    theta = np.linspace(0, 1.5, n)
    xy = 4 * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    path = trajectory.GroundTrajectory(xy=xy, theta=theta)
    world = path.matrices()[:, None] @ local
    pose = cycles.local_pose(world, sk, bone_map(sk), path, 30.0)
    np.testing.assert_allclose(pose.positions, local[..., :3, 3], atol=1e-9)
    feet, joints, speeds = cycles.pose_mismatch(pose, PERIOD, 2 * PERIOD)
    assert max(feet, joints, speeds) < 1e-9
    assert cycles.pose_mismatch(pose, PERIOD, PERIOD + 10)[0] > 0.1


# --- the sample clips -----------------------------------------------------------------------

# Ranges in file frames; SOURCES.md: "a single step from rest and back to rest is at frames
# 0-108" (sidestep left); the mirrored take steps from rest at 0 and stands at 47-71.
STEPS = {"accad_sidestep_left.blend": ((0, 108), 0), "accad_sidestep_right.blend": ((0, 71), 3)}
WALKS = ("accad_walk.blend", "cmu_walk.blend", "retarget_walk.blend")


def sample_choice(addon, sample, blend):
    """Everything extract_cycle needs on a sample, and its choice."""
    cycles = submodule(addon, "core.cycles")
    clip, world, bone_map = read_sample(addon, sample, blend)
    analysis = submodule(addon, "core.analysis").analyze_clip(clip, bone_map)
    trajectory, found = analysis.trajectory, analysis.contacts
    settings = analysis.settings
    pose = cycles.local_pose(
        world, clip.skeleton, bone_map, trajectory, clip.fps, clip.frames, settings.cycles
    )
    return SimpleNamespace(
        clip=clip,
        world=world,
        bone_map=bone_map,
        trajectory=trajectory,
        contacts=found,
        settings=settings.contacts,
        pose=pose,
        choice=cycles.extract_cycle(found, pose, settings.cycles),
    )


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_every_sample_yields_a_sensible_range(addon, sample, blend):
    cycles = submodule(addon, "core.cycles")
    taken = sample_choice(addon, sample, blend)
    clip, found, choice = taken.clip, taken.contacts, taken.choice
    to_file = clip.frames.astype(int) - 1
    scene_range = (clip.frames[choice.start], clip.frames[choice.end])
    assert choice.reason.startswith(choice.kind.capitalize() + " frames %d-%d: " % scene_range)
    if blend in STEPS:
        (start, end), tolerance = STEPS[blend]
        assert choice.kind == cycles.STEP
        assert abs(to_file[choice.start] - start) <= tolerance
        assert abs(to_file[choice.end] - end) <= tolerance
        return
    assert choice.kind == cycles.CYCLE
    # One full gait cycle: a contact of one foot, one of the other, the next of the first.
    reach = round(0.1 * clip.fps)
    starts = {s: [a for a, _ in found.intervals[s]] for s in ("l", "r")}
    side = "l" if choice.start in starts["l"] else "r"
    other = "r" if side == "l" else "l"
    assert choice.start in starts[side]
    assert sum(choice.start < s < choice.end for s in starts[other]) == 1
    assert min(abs(s - choice.end) for s in starts[side] if s > choice.start) <= reach
    # Steady: away from rest, and (turn takes) before or after the turn.
    rests = cycles.rest_segments(found, taken.pose)
    assert not any(r[0] <= choice.end and choice.start <= r[1] for r in rests)
    theta = taken.trajectory.theta
    assert np.degrees(abs(theta[choice.end] - theta[choice.start])) < 15
    assert choice.foot_mismatch < (0.04 if blend in WALKS else 0.06)
    assert choice.joint_mismatch < 0.03


def test_a_range_set_by_hand_on_a_sample(addon, sample):
    cycles = submodule(addon, "core.cycles")
    step = sample_choice(addon, sample, "accad_sidestep_left.blend")
    again = cycles.evaluate_range(step.contacts, step.pose, step.choice.start, step.choice.end)
    assert again.kind == cycles.STEP and again.foot_mismatch == step.choice.foot_mismatch
    # The documented first walking cycle: left contact 19 to left contact 57.
    walk = sample_choice(addon, sample, "accad_walk.blend")
    hand = cycles.evaluate_range(walk.contacts, walk.pose, 19, 57)
    assert hand.kind == cycles.CYCLE and hand.foot_mismatch < 0.05
    assert hand.contacts["l"][0] == (19, 37) and hand.contacts["r"][-1] == (38, 57)


@pytest.mark.parametrize("blend", WALKS)
def test_the_cycle_played_as_a_loop_has_one_contact_per_foot(addon, sample, blend):
    contacts = submodule(addon, "core.contacts")
    walk = sample_choice(addon, sample, blend)
    start, end = walk.choice.start, walk.choice.end
    # The end frame repeats the start, so the loop plays start .. end - 1.
    looped = contacts.foot_contacts(
        walk.world[start:end],
        walk.clip.skeleton,
        walk.bone_map,
        walk.clip.fps,
        walk.settings,
        cyclic=True,
        floor=walk.contacts.floor,
    )
    assert [len(looped.intervals[s]) for s in ("l", "r")] == [1, 1]
    first = "l" if start in [a for a, _ in walk.contacts.intervals["l"]] else "r"
    # The foot whose contact starts the cycle is planted from the start (within 1/30 s).
    assert looped.mask(first)[: round(walk.clip.fps / 30) + 1].any()
