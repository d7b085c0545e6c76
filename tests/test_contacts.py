"""Foot contacts and phases: synthetic feet (core only, no bpy) and every sample clip."""

from itertools import pairwise

import numpy as np
import pytest
from helpers import (
    SAMPLE_BLENDS,
    bone_map,
    core,
    posed_world,
    read_sample,
    skeleton,
    submodule,
)

# Plants from /work/shared/mocap/SOURCES.md, file frames (Blender frame = file frame + 1).
SOURCE_PLANTS = {
    "cmu_walk.blend": {
        "l": [(12, 80), (148, 212), (279, 342)],
        "r": [(1, 11), (80, 146), (214, 277)],
    },
    "accad_walk.blend": {
        "l": [(19, 37), (57, 74), (95, 112), (133, 151), (169, 187), (206, 224)],
        "r": [(0, 19), (39, 57), (76, 95), (115, 132), (152, 169), (188, 206), (225, 229)],
    },
    "accad_stand_to_walk.blend": {
        "l": [(0, 36), (53, 76), (97, 119), (140, 165)],
        "r": [(0, 55), (76, 98), (119, 141), (163, 187)],
    },
    "accad_walk_to_stand.blend": {
        "l": [(1, 24), (43, 63), (83, 104), (121, 165)],
        "r": [(0, 3), (23, 44), (63, 83), (104, 165)],
    },
    "accad_stand_to_walk_back.blend": {
        "l": [(0, 53), (64, 89), (107, 133), (154, 176), (196, 219)],
        "r": [(0, 70), (86, 110), (130, 155), (175, 198), (218, 220)],
    },
    "accad_walk_back_to_stand.blend": {
        "l": [(0, 21), (36, 62), (81, 103), (123, 143), (164, 204), (209, 245)],
        "r": [(0, 42), (60, 83), (101, 124), (142, 167), (187, 245)],
    },
    "accad_sidestep_left.blend": {
        "l": [(0, 33), (57, 108), (127, 151), (173, 193), (215, 235), (256, 265)],
        "r": [(0, 60), (76, 129), (152, 173), (194, 214), (236, 255)],
    },
    "accad_sidestep_right.blend": {
        "l": [(0, 28), (47, 89), (109, 129), (151, 170), (191, 209), (230, 250)],
        "r": [(0, 2), (27, 71), (88, 109), (130, 149), (171, 189), (210, 229)],
    },
    "accad_turn_left_90.blend": {
        "l": [(0, 13), (32, 54), (73, 93), (112, 133), (153, 170), (190, 209)],
        "r": [(0, 35), (54, 73), (92, 112), (133, 152), (172, 190), (209, 213)],
    },
    "accad_turn_right_90.blend": {
        "l": [(0, 24), (40, 62), (81, 99), (120, 138), (157, 175), (194, 211)],
        "r": [(0, 43), (62, 80), (100, 119), (139, 158), (177, 194), (213, 233)],
    },
}
SOURCE_PLANTS["retarget_walk.blend"] = SOURCE_PLANTS["accad_walk.blend"]  # same take, other rig
SOURCE_PLANTS["door.blend"] = SOURCE_PLANTS["accad_walk.blend"]  # the same walk before a door


def file_frames(clip, intervals):
    """Contact intervals as BVH file frames."""
    to_file = clip.frames.astype(int) - 1
    return [(int(to_file[a]), int(to_file[b])) for a, b in intervals]


# --- synthetic feet -------------------------------------------------------------------------

FLOOR = 0.04


def walking_ball(fps, plants=((0.0, 0.5), (1.1, 1.7), (2.3, 3.0)), stride=1.3):
    """(N, 3) ball positions over 3 s: planted, then smooth swings of `stride` metres."""
    t = np.arange(round(3.0 * fps) + 1) / fps
    ball = np.zeros((len(t), 3))
    ball[:, 2] = FLOOR + 0.01
    for (_, lift), (land, _) in pairwise(plants):
        u = np.clip((t - lift) / (land - lift), 0.0, 1.0)
        ball[:, 1] += stride * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
        ball[:, 2] += 0.12 * np.sin(np.pi * u) ** 2
    return ball


def ball_from_speed(speed, fps, height=FLOOR + 0.01):
    """A ball moving along +Y on the floor at the given per-frame speeds (m/s)."""
    ball = np.zeros((len(speed), 3))
    ball[:, 1] = np.cumsum(speed) / fps
    ball[:, 2] = height
    return ball


@pytest.mark.parametrize("fps", [24, 30, 60, 120])
def test_synthetic_walk_contacts_in_seconds_at_any_frame_rate(fps):
    contacts = core("contacts")
    found = contacts.detect_contacts(walking_ball(fps), fps, FLOOR)
    seconds = np.array(found) / fps
    # The swing eases in and out: contact is when the ball slows below 0.3 m/s, about 0.05 s
    # from the nominal lift and landing.
    expected = np.array([(0.0, 0.55), (1.05, 1.75), (2.25, 3.0)])
    np.testing.assert_allclose(seconds, expected, atol=1.5 / 30)


def test_hysteresis_keeps_a_rolling_ball_planted():
    contacts = core("contacts")
    fps = 30
    t = np.arange(60) / fps
    s = contacts.ContactSettings()
    peak = 0.5 * (s.enter_speed + s.exit_speed)  # between the enter and exit speeds
    speed = peak * np.abs(np.sin(2 * np.pi * 2 * t))
    ball = ball_from_speed(speed, fps)
    assert contacts.detect_contacts(ball, fps, FLOOR) == [(0, 59)]
    without = contacts.ContactSettings(exit_speed=s.enter_speed)
    assert len(contacts.detect_contacts(ball, fps, FLOOR, without)) > 1


@pytest.mark.parametrize("fps", [30, 120])
def test_short_stops_in_the_air_are_not_contacts(fps):
    contacts = core("contacts")

    def ball_with_stop(stop_seconds):
        speed = np.full(fps, 2.0)
        first = fps // 2
        speed[first : first + round(stop_seconds * fps)] = 0.0
        return ball_from_speed(speed, fps)

    assert contacts.detect_contacts(ball_with_stop(0.05), fps, FLOOR) == []
    (found,) = contacts.detect_contacts(ball_with_stop(0.2), fps, FLOOR)
    # The speed window (1/15 s) shortens the stop a little.
    assert (found[1] - found[0] + 1) / fps == pytest.approx(0.2, abs=0.05)


def test_a_one_frame_glitch_does_not_split_a_plant():
    contacts = core("contacts")
    ball = ball_from_speed(np.zeros(40), 30)
    ball[20, 1] += 0.04  # a marker swap: 4 cm for one frame, 0.6 m/s either side
    assert contacts.detect_contacts(ball, 30, FLOOR) == [(0, 39)]
    no_bridging = contacts.ContactSettings(min_gap=0.0)
    assert len(contacts.detect_contacts(ball, 30, FLOOR, no_bridging)) == 2


def test_raised_feet_do_not_make_contact():
    contacts = core("contacts")
    ball = ball_from_speed(np.zeros(30), 30, height=FLOOR + 0.2)
    assert contacts.detect_contacts(ball, 30, FLOOR) == []
    assert contacts.detect_contacts(ball, 30, FLOOR + 0.15) == [(0, 29)]


def test_cyclic_contact_across_the_clip_end_is_one_interval():
    contacts = core("contacts")
    speed = np.full(40, 2.0)
    speed[:2] = speed[-2:] = 0.0  # planted 2 frames at each end: blips unless joined
    ball = ball_from_speed(speed, 30)
    assert contacts.detect_contacts(ball, 30, FLOOR) == []
    ((start, end),) = contacts.detect_contacts(ball, 30, FLOOR, cyclic=True)
    assert start > end and (end - start) % 40 + 1 >= 3  # frames 38, 39 and 0
    mask = contacts.contact_mask([(start, end)], 40)
    assert mask[0] and mask[-1] and not mask[20]


def test_cyclic_walk_joins_the_first_and_last_contacts():
    contacts = core("contacts")
    ball = walking_ball(30)[:-1]
    first, middle, last = contacts.detect_contacts(ball, 30, FLOOR)
    assert contacts.detect_contacts(ball, 30, FLOOR, cyclic=True) == [middle, (last[0], first[1])]


def test_settings_are_checked():
    contacts = core("contacts")
    clip = core("clip")
    with pytest.raises(clip.MobilityError, match="enter_height <= exit_height"):
        contacts.ContactSettings(enter_height=0.2, exit_height=0.1)
    with pytest.raises(clip.MobilityError, match="enter_speed <= exit_speed"):
        contacts.ContactSettings(enter_speed=0.5)


def test_both_feet_from_world_matrices():
    contacts = core("contacts")
    sk = skeleton()
    balls = {"l": walking_ball(30), "r": walking_ball(30, plants=((0, 0.8), (1.4, 3.0)))}
    balls["r"][:, 0] = 0.3
    world = posed_world(sk, balls)
    found = contacts.foot_contacts(world, sk, bone_map(sk), 30)
    assert found.floor == pytest.approx(FLOOR + 0.01)
    assert found.intervals["l"] == tuple(contacts.detect_contacts(balls["l"], 30, found.floor))
    assert len(found.intervals["r"]) == 2 and found.mask("r")[0] and not found.mask("r")[33]


def test_foot_without_toes_uses_the_foot_tail():
    contacts = core("contacts")
    clip = core("clip")
    sk = skeleton(with_toes=False)
    balls = {"l": walking_ball(30), "r": walking_ball(30) + [0.3, 0, 0]}
    world = posed_world(sk, balls)
    world[..., :3, :3] *= 1.25  # an armature scaled up: lengths scale with the world matrix
    with pytest.raises(clip.MobilityError, match=r"no toe bone.*map a toe bone or pass the bone"):
        contacts.ball_positions(world, sk, bone_map(sk))
    found = contacts.ball_positions(world, sk, bone_map(sk), {"foot_l": 0.12, "foot_r": 0.12})
    np.testing.assert_allclose(found["l"], balls["l"], atol=1e-12)
    np.testing.assert_allclose(found["r"], balls["r"], atol=1e-12)


def test_pose_held_in_the_air_raises_a_clear_error():
    contacts = core("contacts")
    clip = core("clip")
    sk = skeleton()
    still = ball_from_speed(np.zeros(30), 30)
    world = posed_world(sk, {"l": still, "r": still + [0.3, 0, 0]}, lift=1.0)
    with pytest.raises(clip.MobilityError, match=r"stay 1\.\d+ m above the floor.*touch the floor"):
        contacts.foot_contacts(world, sk, bone_map(sk), 30)


def test_jump_without_landing_raises_a_clear_error():
    contacts = core("contacts")
    clip = core("clip")
    sk = skeleton()
    t = np.arange(60) / 30
    ball = ball_from_speed(np.full(60, 1.5), 30)
    ball[:, 2] += 0.4 + 0.3 * np.sin(np.pi * t / t[-1])  # always 0.4 m or more up
    world = posed_world(sk, {"l": ball, "r": ball + [0.3, 0, 0]})
    with pytest.raises(clip.MobilityError, match="no foot contact"):
        contacts.foot_contacts(world, sk, bone_map(sk), 30)
    # Given the true floor, the error names the foot and what to change.
    with pytest.raises(clip.MobilityError, match=r"left foot: its ball is never within 0\.13 m"):
        contacts.foot_contacts(world, sk, bone_map(sk), 30, floor=0.0)


def test_sliding_foot_raises_naming_the_foot():
    contacts = core("contacts")
    clip = core("clip")
    sk = skeleton()
    planted = ball_from_speed(np.zeros(40), 30)
    sliding = ball_from_speed(np.full(40, 0.8), 30) + [0.3, 0, 0]
    world = posed_world(sk, {"l": planted, "r": sliding})
    message = r"right foot.*never slower than 0\.34 m/s.*Contact Speed"
    with pytest.raises(clip.MobilityError, match=message):
        contacts.foot_contacts(world, sk, bone_map(sk), 30)


# --- synthetic phases -------------------------------------------------------------------------


def test_phases_and_weights_of_one_foot():
    phases = core("phases")
    timing = phases.PhaseTiming(landing=0.1, ease_in=0.2, ease_out=0.2, mean_swing=0.6)
    codes, weights = phases.foot_phases(((10, 30), (50, 70)), 90, 30, timing, cyclic=False)
    strip = phases.phase_strip(codes)
    assert strip == "T" * 10 + "LLL" + "S" * 18 + "D" * 6 + "T" * 13 + "LLL" + "S" * 18 + (
        "D" * 6 + "T" * 13
    )
    assert codes.dtype == np.int8 and weights.shape == (90,)
    contact = (codes == phases.LANDING) | (codes == phases.SUPPORTING)
    assert np.all(weights[contact] == 1.0)
    assert np.all(weights[37:44] == 0.0) and np.all(weights[77:] == 0.0)
    assert np.all(np.diff(weights[30:38]) < 0) and np.all(np.diff(weights[43:51]) > 0)
    assert np.abs(np.diff(weights)).max() < 0.3  # smooth: no jump between frames
    assert 0 < weights[9] < 1 and weights[3] == 0  # eases in before the first contact


def test_a_plant_under_way_at_the_start_is_supporting_not_landing():
    phases = core("phases")
    timing = phases.PhaseTiming(landing=0.1, ease_in=0.0, ease_out=0.0, mean_swing=0.5)
    codes, weights = phases.foot_phases(((0, 10), (20, 29)), 30, 30, timing, cyclic=False)
    assert phases.phase_strip(codes) == "S" * 11 + "T" * 9 + "LLL" + "S" * 7
    assert weights.tolist() == contact_weights(codes)


def contact_weights(codes):
    return [1.0 if c in (1, 2) else 0.0 for c in codes]


def test_cyclic_phases_wrap_across_the_clip_end():
    phases = core("phases")
    timing = phases.PhaseTiming(landing=0.1, ease_in=0.1, ease_out=0.1, mean_swing=0.5)
    codes, weights = phases.foot_phases(((25, 4),), 30, 30, timing, cyclic=True)
    assert phases.phase_strip(codes) == "S" * 5 + "DDD" + "T" * 17 + "LLL" + "SS"
    assert weights[5] == pytest.approx(weights[24]) and 0 < weights[5] < 1


def test_default_blend_lengths_follow_the_swing():
    contacts = core("contacts")
    phases = core("phases")

    def timing_of(intervals, fps=30.0, frames=100):
        found = contacts.FootContacts(
            fps=fps, frame_count=frames, floor=0.0, cyclic=False, intervals=intervals
        )
        return found, phases.clip_phases(found).timing

    intervals = {"l": ((0, 20), (41, 60)), "r": ((10, 40), (61, 99))}
    found, timing = timing_of(intervals)
    assert timing.mean_swing == pytest.approx(20 / 30)  # frames 21-40 and 41-60 in the air
    # in seconds: the same contacts at 60 fps (every frame index doubled) give the same
    doubled = {s: tuple((2 * a, 2 * b) for a, b in found) for s, found in intervals.items()}
    _, fast = timing_of(doubled, fps=60.0, frames=200)
    for name in ("mean_swing", "ease_in", "ease_out", "landing"):
        assert getattr(fast, name) == pytest.approx(
            getattr(timing, name), abs=1.01 / 60
        )  # one frame: a doubled interval is one frame longer
    # following the swing: swings twice as long at 30 fps, blends twice as long
    _, slow = timing_of(doubled, fps=30.0, frames=200)
    assert slow.mean_swing == pytest.approx(2 * timing.mean_swing, abs=1.01 / 30)
    for name in ("ease_in", "ease_out", "landing"):
        assert getattr(timing, name) > 0
        assert getattr(slow, name) / getattr(timing, name) == pytest.approx(2, rel=0.1)
    result = phases.clip_phases(found)
    fixed = phases.clip_phases(found, phases.PhaseSettings(landing=0.0, ease_in=0.5))
    assert fixed.timing.landing == 0.0 and fixed.timing.ease_in == 0.5
    assert all("L" not in line[6:] for line in fixed.strip().splitlines())
    lines = result.strip(step=10).splitlines()
    assert [line[:6] for line in lines] == ["left  ", "right "] and len(lines[0]) == 6 + 10


# --- the sample clips -----------------------------------------------------------------------


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_contacts_match_the_documented_plants(addon, sample, blend):
    contacts, size = submodule(addon, "core.contacts"), submodule(addon, "core.size")
    clip, world, bone_map = read_sample(addon, sample, blend)
    leg = size.leg_length(world, clip.skeleton, bone_map)
    settings = size.scaled(contacts.ContactSettings(), leg / size.REFERENCE_LEG)
    found = contacts.foot_contacts(world, clip.skeleton, bone_map, clip.fps, settings)
    tolerance = round(3 * clip.fps / 30)  # 3 frames at 30 fps, 12 at 120 fps
    assert -0.25 < found.floor < 0.25
    for side, plants in SOURCE_PLANTS[blend].items():
        detected = file_frames(clip, found.intervals[side])
        assert len(detected) == len(plants), (side, detected, plants)
        errors = np.abs(np.array(detected) - np.array(plants))
        assert errors.max() <= tolerance, (side, detected, plants)


def test_contacts_agree_at_30_and_120_fps(addon, sample):
    contacts = submodule(addon, "core.contacts")
    clip, world, bone_map = read_sample(addon, sample, "cmu_walk.blend")
    balls = contacts.ball_positions(world, clip.skeleton, bone_map)
    floor = contacts.estimate_floor(list(balls.values()), 5.0)
    for ball in balls.values():
        fast = np.array(contacts.detect_contacts(ball, 120.0, floor)) / 120
        slow = np.array(contacts.detect_contacts(ball[::4], 30.0, floor)) / 30
        np.testing.assert_allclose(fast, slow, atol=1.01 / 30)


def test_phases_of_a_sample(addon, sample):
    phases = submodule(addon, "core.phases")
    clip, _, bone_map = read_sample(addon, sample, "accad_walk.blend")
    found = submodule(addon, "core.analysis").analyze_clip(clip, bone_map).contacts
    result = phases.clip_phases(found)
    assert 0.5 < result.timing.mean_swing < 0.7  # about 19 frames in the air
    for side, intervals in found.intervals.items():
        codes, weights = result.codes[side], result.weights[side]
        np.testing.assert_array_equal(weights == 1.0, found.mask(side))
        landings = [s for s, _ in intervals if s > 0]
        assert np.all(codes[landings] == phases.LANDING)
        assert set(phases.phase_strip(codes)) == set("TLSD")
