"""The scene's controller library on Blender's evaluated pose: a plan over several controllers
lands on the target in dark-blue steps with the feet planted across every join (including the
joins between different controllers); the library saves with the .blend, round-trips through
library.json, and refuses a skeleton it cannot chain."""

import json
from itertools import pairwise

import numpy as np
import pytest
from helpers import (
    append_armature,
    place_target,
    pose_placement,
    sequence_measures,
    submodule,
)

DEG = np.pi / 180
HEEL_MARGIN = 20 * DEG  # the quality's documented heel margin over the capture's own lift
ISSUE_PLAN = (1.0, 4.0, 90 * DEG)  # the plan whose heel rose after a join (issue 26)
# walk, sidesteps, walk back and turns: their gait cycles (the ones Analyse picks)
LIBRARY = (
    "accad_sidestep_left.blend",
    "accad_sidestep_right.blend",
    "accad_stand_to_walk_back.blend",
    "accad_turn_left_90.blend",
    "accad_turn_right_90.blend",
)


def add(bpy, obj, kind="AUTO"):
    bpy.context.view_layer.objects.active = obj
    obj.mobility.controller = kind
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert bpy.ops.mobility.library_add() == {"FINISHED"}


def entries(bpy):
    """The scene library as plain data: every property and the stored arrays."""
    out = []
    for e in bpy.context.scene.mobility_library.entries:
        out.append(
            (
                e.name, e.armature.name, e.action.name, e.kind, e.frame_start, e.frame_end,
                e.first_support, e.last_support, round(e.fps, 6), round(e.leg_length, 6),
                tuple(e["bones"]), tuple(np.round(e["rest_lengths_m"], 9)),
                tuple(np.round(e["dark_blue"], 9)),
            )
        )  # fmt: skip
    return out


@pytest.fixture
def walk_library(sample, bpy):
    walk = sample("accad_walk.blend")
    add(bpy, walk)
    for name in LIBRARY:
        add(bpy, append_armature(bpy, name), "CYCLE")
    bpy.context.view_layer.objects.active = walk
    return walk


def landing_miss(end, goal) -> tuple[float, float]:
    """(m, rad) from the placement (x, y, heading) `end` to `goal`, printed."""
    missed = (
        float(np.hypot(*(end[:2] - np.array(goal[:2])))),
        float(abs(np.angle(np.exp(1j * (end[2] - goal[2]))))),
    )
    print("lands %.1f mm, %.2f deg from the goal" % (1000 * missed[0], missed[1] / DEG))
    return missed


def test_a_plan_over_the_library_lands_in_dark_blue_steps_with_planted_feet(
    addon, bpy, walk_library
):
    walk = walk_library
    lib = bpy.context.scene.mobility_library
    assert len(lib.entries) == 1 + len(LIBRARY)
    # each end's support from the clips: walk and turn right start and end on a right contact
    ends = {e.name: (e.first_support, e.last_support) for e in lib.entries}
    assert ends["ACCAD_Walk cycle"] == ("r", "r")
    assert ends["ACCAD_TurnLeft90 cycle"] == ("l", "l")
    analysis = submodule(addon, "blender.analysis")
    controller = analysis.build_controller(walk).controller
    start = controller.first_ground  # the plan starts where the character stands on frame 1
    goal = (2.0, 4.0, np.pi)  # 4 m ahead, 2 m right, facing back: walk, then a side step
    target = bpy.data.objects.new("Goal", None)
    bpy.context.scene.collection.objects.link(target)
    world = start @ np.array([goal[0], goal[1], 0.0, 1.0])
    target.location = (world[0], world[1], 0.0)
    target.rotation_euler = (0.0, 0.0, controller.analysis.trajectory.theta[0] + goal[2])
    bpy.context.view_layer.update()
    assert bpy.ops.mobility.plan_to_target(target="Goal") == {"FINISHED"}
    action = walk.animation_data.action
    assert action.name == "ACCAD_Walk [plan]"
    steps, sequence = action["mobility_plan"], action["mobility_sequence"]
    used = [s["controller"] for s in steps]
    print("\nplan:", used)
    assert 1 <= len(steps) <= 8
    assert any(a != b for a, b in pairwise(used)), "no join between two controllers"
    # consecutive steps follow each other: the support each ends on starts the next, and the
    # library did not refuse their join
    library = submodule(addon, "blender.library")
    for a, b in pairwise(used):
        assert ends[a][1] == ends[b][0]
        assert b not in library.refused_after(lib, lib.entries[a])
    # every step fully valid by its own controller's quality model (what its maps paint)
    quality, stream = submodule(addon, "core.quality"), submodule(addon, "core.stream")
    for s, cycle in zip(steps, sequence):
        entry = next(e for e in lib.entries if e.name == s["controller"])
        c = analysis.build_controller(
            entry.armature, entry.kind, (entry.frame_start, entry.frame_end)
        ).controller
        assert cycle["action"] == entry.action.name
        turn = s["turn"] + stream.heading_closure(c)
        classes = (
            submodule(addon, "core.sampling")
            .QualityModel(c)
            .evaluate(s["stretch"], turn, s["orientation"])
            .classes
        )
        assert classes == quality.VALID
    # lands on the target (Blender's pose of the last frame)
    first, last = (round(f) for f in action.frame_range)
    end = pose_placement(bpy, addon, walk, last, start)
    missed = landing_miss(end, goal)
    assert missed[0] < 0.01 and missed[1] < 1 * DEG
    # planted balls hold across every join, the ones between two controllers included
    slide, twist, joins, *_ = sequence_measures(bpy, walk, action, np.arange(first, last + 1))
    print("worst slide %.1f mm, twist %.2f deg; joins at %s" % (1000 * slide, twist / DEG, joins))
    assert len(joins) == len(steps) - 1
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)


def test_the_library_refuses_a_join_that_slides_a_planted_foot_as_the_bake_shows(
    addon, bpy, walk_library
):
    """Turn left and walk back both start and end on a left touch-down, but the turn's foot
    lands ahead of the hips and the walk back's behind them: the library refuses the walk back
    after the turn (by the clips: their join baked once), not the side step after it, and a bake
    of each join onto the walk shows why on Blender's pose."""
    walk = walk_library
    scene = bpy.context.scene
    lib = scene.mobility_library
    library, steps = submodule(addon, "blender.library"), submodule(addon, "blender.steps")
    turn, back, side = (
        "ACCAD_TurnLeft90 cycle", "ACCAD_StandToWalkBack cycle", "ACCAD_SidestepRight cycle"
    )  # fmt: skip
    found = library.library_steps(scene, walk)
    sets = {s.name: s for s in found.sets}
    assert (sets[turn].last, sets[back].first, sets[side].first) == ("l", "l", "l")
    assert back in sets[turn].refused and side not in sets[turn].refused
    assert turn not in sets[turn].refused  # a cycle always follows itself
    refused = library.refused_after(lib, lib.entries[turn])
    assert set(refused) == sets[turn].refused
    print("\nrefused after the turn:", {k: round(1000 * v, 1) for k, v in refused.items()})
    assert refused[back] > 0.05  # decimetres, not millimetres
    names = [s.name for s in found.sets]
    for after, slides in ((back, True), (side, False)):
        result = steps.generate_steps(
            walk, [(0.0, 0.0, 0.0)] * 2, kind="steps", at_once=True, built=found.built[0],
            followers=found.built, sequence=[1 + names.index(turn), 1 + names.index(after)],
        )  # fmt: skip
        first, last = (round(f) for f in result.action.frame_range)
        slide, *_ = sequence_measures(bpy, walk, result.action, np.arange(first, last + 1))
        print("%s after the turn: a planted ball slides %.1f mm" % (after, 1000 * slide))
        assert (slide > 0.01) == slides
        # the join's measure is what the bake does
        measured = library.measured_joins(lib.entries[turn])[after]
        assert slide == pytest.approx(measured, abs=1e-3)
    # measured once: planning again finds the joins on the entries, saved with the .blend
    before = [library.measured_joins(e) for e in lib.entries]
    library.library_steps(scene, walk)
    assert [library.measured_joins(e) for e in lib.entries] == before
    assert sum(map(len, before)) == sum(
        a.last_support == b.first_support for a in lib.entries for b in lib.entries
    )


def test_the_library_saves_with_the_blend_and_round_trips_through_library_json(
    addon, sample, bpy, tmp_path
):
    walk = sample("accad_walk.blend")
    add(bpy, walk)
    add(bpy, append_armature(bpy, "accad_sidestep_left.blend"), "STEP")
    add(bpy, walk)  # again: updated, not duplicated
    before = entries(bpy)
    assert [e[3] for e in before] == ["CYCLE", "STEP"]
    assert before[1][6:8] == ("REST", "REST")  # a step from rest starts and ends at rest
    assert all(len(e[-1]) >= 3 * 40 for e in before)  # dark-blue parameter sets stored
    saved = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(saved))
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    assert entries(bpy) == before

    path = tmp_path / "out" / "library.json"
    assert bpy.ops.mobility.library_export(filepath=str(path)) == {"FINISHED"}
    core_library = submodule(addon, "core.library")
    written = core_library.load_library(path)
    bpy.context.scene.mobility_library.entries.clear()
    assert bpy.ops.mobility.library_import(filepath=str(path)) == {"FINISHED"}
    assert entries(bpy) == before
    again = tmp_path / "again" / "library.json"
    bpy.ops.mobility.library_export(filepath=str(again))
    reread = core_library.load_library(again)
    assert reread.entries == written.entries
    for a, b in zip(written.entries, reread.entries):
        pa, pb = written.parameters(a, "steps"), reread.parameters(b, "steps")
        for key in core_library.PARAMETERS:
            np.testing.assert_array_equal(pa[key], pb[key])

    # a format-1 file (a batch run's) still loads; its ends come from the kinds
    data = json.loads(path.read_text())
    data["format"] = 1
    for e in data["controllers"]:
        del e["object"], e["ends"]
    old = tmp_path / "out" / "format1.json"
    old.write_text(json.dumps(data))
    assert [e.ends for e in core_library.load_library(old).entries] == [None, None]
    assert bpy.ops.mobility.library_import(filepath=str(old)) == {"FINISHED"}
    supports = [
        (e.first_support, e.last_support) for e in bpy.context.scene.mobility_library.entries
    ]
    assert supports == [("", ""), ("REST", "REST")]


def test_a_skeleton_the_library_cannot_chain_is_refused_with_the_reason(addon, sample, bpy):
    walk = sample("accad_walk.blend")
    add(bpy, walk)
    before = entries(bpy)
    cmu = append_armature(bpy, "cmu_walk.blend")
    bpy.context.view_layer.objects.active = cmu
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    with pytest.raises(RuntimeError, match=r"cannot be chained with the library.*skeleton lacks"):
        bpy.ops.mobility.library_add()
    assert entries(bpy) == before
    plan = submodule(addon, "blender.plan")
    clip = submodule(addon, "core.clip")
    with pytest.raises(clip.MobilityError, match="cannot be chained with the library"):
        plan.plan_to_placement(cmu, (0.0, 3.0, 0.0))
    assert cmu.animation_data.action.name == "CMU_Walk"


def test_the_same_clips_cycle_from_the_other_foot_is_another_controller(addon, sample, bpy):
    walk = sample("accad_walk.blend")
    add(bpy, walk)  # the right-contact cycle Analyse picks
    action = walk.animation_data.action
    action.frame_start, action.frame_end = 170, 207  # the user's: left contact to left contact
    add(bpy, walk)
    add(bpy, walk)  # again: updated, not duplicated
    found = [
        (e.name, e.frame_start, e.frame_end) for e in bpy.context.scene.mobility_library.entries
    ]
    assert found == [("ACCAD_Walk cycle", 189, 226), ("ACCAD_Walk cycle, l to l", 170, 207)]


def test_a_start_step_cycles_a_side_step_and_a_stop_step_bake_into_one_action(addon, sample, bpy):
    """From rest on the left foot's start step, a walk cycle, a side-step cycle, and the walk's
    stop step to rest: four controllers of three clips, one continuous action, the planted balls
    holding and the hips moving no faster than in any of the captures."""
    side = sample("accad_sidestep_right.blend")
    stand = append_armature(bpy, "accad_stand_to_walk.blend")
    stop = append_armature(bpy, "accad_walk_to_stand.blend")
    analysis = submodule(addon, "blender.analysis")
    built = analysis.build_controller(side, "START", (49, 111))  # rest -> left touch-down
    sequence = [
        analysis.build_controller(stand, "CYCLE", (98, 141)),  # left to left
        analysis.build_controller(side, "CYCLE", (152, 192)),  # left to left, sideways
        analysis.build_controller(stop, "STOP", (85, 166)),  # left touch-down -> rest
    ]
    library = submodule(addon, "core.library")
    ends = [
        library.support_ends(b.controller.analysis.cycle.kind, b.controller.analysis.contacts,
                             b.controller.analysis.cycle.start, b.controller.analysis.cycle.end)
        for b in (built, *sequence)
    ]  # fmt: skip
    assert ends == [("REST", "l"), ("l", "l"), ("l", "l"), ("l", "REST")]
    steps = submodule(addon, "blender.steps")
    result = steps.generate_steps(
        side, [(0.0, 0.0, 0.0)] * 5, kind="steps", at_once=True, built=built,
        followers=sequence, sequence=[0, 1, 1, 2, 3],
    )  # fmt: skip
    action = result.action
    assert action.name == "ACCAD_SidestepRight [steps]"
    frames = [b.controller.frame_count for b in (built, *sequence)]
    assert result.frames == frames[0] + 2 * (frames[1] - 1) + frames[2] - 1 + frames[3] - 1
    first, last = (round(f) for f in action.frame_range)
    assert last - first + 1 == result.frames
    slide, _, joins, chain, _ = sequence_measures(bpy, side, action, np.arange(first, last + 1))
    print("\nworst slide %.1f mm, joins at %s" % (1000 * slide, joins))
    assert len(joins) == 4
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)
    hips = [b.name for b in side.data.bones].index(built.controller.analysis.bone_map["hips"])
    speed = np.linalg.norm(np.diff(chain[:, hips, :2, 3], axis=0), axis=-1)
    own = max(
        np.linalg.norm(np.diff(b.controller.world[:, hips, :2, 3], axis=0), axis=-1).max()
        for b in (built, *sequence)
    )
    assert speed.max() < 1.5 * own, "the hips jump %.1f cm in a frame" % (100 * speed.max())


# the start and stop steps of the other ACCAD samples
STEPS = ("accad_stand_to_walk.blend", "accad_walk_back_to_stand.blend", "accad_walk_to_stand.blend")


@pytest.mark.parametrize(
    "goal", [ISSUE_PLAN, (1.0, 4.0, -90 * DEG), (0.0, 3.0, 0.0)]
)  # fmt: skip
def test_plans_over_every_sample_controller_keep_the_hips_travel_smooth(addon, sample, bpy, goal):
    """Over the walk and every controller of the other ACCAD samples (cycles, side steps, walk
    back, turns, start and stop steps): on Blender's pose the hips' travel turns at most 20 deg
    from one frame to the next while faster than 0.3 m/s (a walk forward followed by a side step
    turned it 77 deg in one frame), the planted balls hold within 1 cm, the plan lands within
    1 cm and 1 deg, and a plan ending at rest ends on a stop step, standing."""
    walk = sample("accad_walk.blend")
    others = [append_armature(bpy, n) for n in LIBRARY + STEPS]
    for obj in (walk, *others):
        add(bpy, obj)  # Analyse lists the controllers the clip holds (added again: updated)
        for kind in [c.kind for c in obj.mobility.analysis.controllers]:
            add(bpy, obj, kind)
    bpy.context.view_layer.objects.active = walk
    walk.mobility.controller = "AUTO"
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    lib = bpy.context.scene.mobility_library
    kinds = {e.kind for e in lib.entries}
    assert {"CYCLE", "START", "STOP"} <= kinds, kinds
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    start = controller.first_ground  # the plan starts where the character stands on frame 1
    target = place_target(bpy, start, goal)
    shown = submodule(addon, "blender.preview").TargetPreviewer(walk, target, "PLAN")(target)
    result = submodule(addon, "blender.plan").plan_to_placement(walk, goal)
    action = result.action
    used = [s["controller"] for s in action["mobility_plan"]]
    # Preview Target shows the plan baked, joins checked alike (a refused plan is not shown)
    assert len(shown.schedule) == len(action["mobility_plan"]), (shown.message, used)
    for params, step in zip(shown.schedule, result.plan.steps):
        assert np.allclose(params, step.params)
    first, last = (round(f) for f in action.frame_range)
    slide, _, joins, chain, heel = sequence_measures(bpy, walk, action, np.arange(first, last + 1))
    hips = [b.name for b in walk.data.bones].index(controller.analysis.bone_map["hips"])
    velocity = np.diff(chain[:, hips, :2, 3], axis=0) * controller.clip.fps
    speed = np.hypot(*velocity.T)
    heading = np.arctan2(velocity[:, 1], velocity[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    moving = (speed[1:] > 0.3) & (speed[:-1] > 0.3)
    worst = (turn[moving].max() / DEG, 1000 * slide, heel[0] / DEG, heel[1] / DEG, heel[2] + first)
    print("\nplan %s: %s; hips turn at most %.1f deg a frame, slide %.1f mm, heel lifted %.0f "
          "deg on a contact frame where its capture lifts it %.0f at most (frame %d)"
          % (goal, used, *worst))  # fmt: skip

    assert turn[moving].max() <= 20 * DEG, "the hips' travel turns %.0f deg in a frame" % (
        turn[moving].max() / DEG
    )
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)
    end = pose_placement(bpy, addon, walk, last, start)
    missed = landing_miss(end, goal)
    assert missed[0] < 0.01 and missed[1] < 1 * DEG
    # no stop and restart mid-route; at rest on a stop step, or said to end mid-stride
    kind = {e.name: e.kind for e in lib.entries}
    assert all(kind[c] != "STOP" for c in used[:-1]), used
    assert action["mobility_plan_at_rest"] == (kind[used[-1]] == "STOP")
    if action["mobility_plan_at_rest"]:
        assert speed[-3:].max() < 0.1, "the plan ends at rest at %.2f m/s" % speed[-3:].max()
        assert "ending at rest" in result.describe()
    else:
        assert "ending mid-stride" in result.describe()
    # the report's join measures: within what is allowed, and the pose's around the joins
    reported = np.array([j["turn_deg"] for j in action["mobility_plan_joins"]])
    assert len(reported) == len(joins) == len(used) - 1
    for j in action["mobility_plan_joins"]:
        assert j["turn_deg"] <= j["allowed_turn_deg"] + 1e-6
        assert j["speed_change_mps"] <= j["allowed_speed_change_mps"] + 1e-6
    near = np.zeros_like(moving)
    for j in joins:  # the turns between frames j - 5 .. j + 5
        near[max(j - 6, 0) : j + 4] = True
    assert turn[moving & near].max() / DEG <= reported.max() + 0.5
    assert reported.max() <= turn[moving].max() / DEG + 0.5
    # the heel of a planted foot, after a join too, lifted no more than its capture's highest on
    # contact frames but for the quality's documented margin (the issue's plan once joined a
    # side step into the stop step and lifted it to 49 deg, the capture 21; the straight plan a
    # stretched, turned side step into the stop step: 79 deg, the capture 48)
    assert heel[0] <= heel[1] + HEEL_MARGIN, (
        "the heel lifts %.0f deg on frame %d (the capture: %.0f)"
        % (heel[0] / DEG, heel[2] + first, heel[1] / DEG)
    )
