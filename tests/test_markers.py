"""Contacts as pose markers and the cycle as the action's frame range: written by analysis,
kept across save and reload, and the user's edits win until a re-detect."""

from itertools import pairwise

import numpy as np
import pytest


def markers(action):
    return sorted((m.name, m.frame) for m in action.pose_markers)


def test_analysis_writes_markers_and_cycle_range(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    action = obj.animation_data.action
    found = markers(action)
    # SOURCES.md: left plants 19-37, 57-74, ... in file frames = Blender frames 20-38, 58-75
    left = sorted(f for n, f in found if n == "L_contact")
    assert [abs(f - ref) <= 3 for f, ref in zip(left, (20, 58, 96, 134, 170, 207))] == [True] * 6
    # ... right plants end 19, 57, 95, 132, 169, 206 (Blender frames 20, 58, ...): each released
    released = [f for n, f in found if n == "R_release"]
    assert all(min(abs(f - ref) for f in released) <= 3 for ref in (20, 58, 96, 133, 170, 207))
    for side in "LR":  # a foot's markers alternate: contact, release, contact, ...
        events = sorted((f, n) for n, f in found if n[0] == side)
        kinds = [n.split("_")[1] for _, n in events]
        assert all(a != b for a, b in pairwise(kinds)), events
    a = obj.mobility.analysis
    assert a.kind == "CYCLE" and action.use_frame_range
    assert (action.frame_start, action.frame_end) == (a.cycle_start, a.cycle_end)
    # one gait cycle: a foot's plant to its next plant, as the found contacts space them
    assert min(abs((a.cycle_end - a.cycle_start) - d) for d in np.diff(left)) <= 1
    assert a.foot_mismatch < 0.05
    assert set(a.strip_l) <= set("TLSD") and "S" in a.strip_l and "T" in a.strip_r
    assert len(a.strip_l) == a.cycle_end - a.cycle_start + 1
    assert sum(a.phase_frames_l) == len(a.strip_l)


def test_markers_survive_save_and_reload_and_edits_win(addon, sample, bpy, tmp_path):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    path = tmp_path / "walk.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects["ACCAD_Walk"]
    bpy.context.view_layer.objects.active = obj
    action = obj.animation_data.action
    saved = markers(action)
    assert saved and obj.mobility.analysis.valid

    # the animator moves the first left contact two frames later
    first = min((m for m in action.pose_markers if m.name == "L_contact"), key=lambda m: m.frame)
    first.frame += 2
    edited = markers(action)
    bpy.ops.mobility.analyze_clip()
    assert markers(action) == edited
    assert obj.mobility.analysis.contacts_from_markers
    assert obj.mobility.analysis.contacts_l.startswith("%d-" % first.frame)

    bpy.ops.mobility.analyze_clip(redetect=True)
    assert markers(action) == saved
    assert not obj.mobility.analysis.contacts_from_markers


def test_user_frame_range_is_the_cycle_until_redetect(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    action = obj.animation_data.action
    auto = (action.frame_start, action.frame_end)
    action.frame_start, action.frame_end = 96, 134  # the user's choice: left 96 to left 134
    bpy.ops.mobility.analyze_clip()
    a = obj.mobility.analysis
    assert (a.cycle_start, a.cycle_end) == (96, 134)
    assert "set by hand" in a.cycle_reason
    bpy.ops.mobility.analyze_clip()  # analysing again keeps the user's range as theirs
    assert (a.cycle_start, a.cycle_end) == (96, 134) and "set by hand" in a.cycle_reason
    assert bpy.ops.mobility.deform_clip(stretch=0.1) == {"FINISHED"}
    assert tuple(obj.animation_data.action.frame_range) == (96, 134)
    obj.animation_data.action = action
    bpy.ops.mobility.analyze_clip(redetect=True)
    assert (action.frame_start, action.frame_end) == auto


def test_marked_contacts_are_used_where_detection_fails(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    marked = obj.mobility.analysis.contacts_l, obj.mobility.analysis.contacts_r
    obj.mobility.contact_speed = 0.001  # no ball is ever this still: detection must fail
    with pytest.raises(RuntimeError, match=r"the left foot.*slower than 0\.001 m/s"):
        bpy.ops.mobility.analyze_clip(redetect=True)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}  # the markers, as they are
    a = obj.mobility.analysis
    assert a.contacts_from_markers and (a.contacts_l, a.contacts_r) == marked


def test_sidestep_left_is_the_single_step(addon, sample, bpy):
    obj = sample("accad_sidestep_left.blend")
    bpy.ops.mobility.analyze_clip()
    a = obj.mobility.analysis
    assert a.kind == "STEP"
    assert (a.cycle_start, a.cycle_end) == (1, 109)  # file frames 0-108


def test_markers_naming_no_foot_contact_fail_clearly(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    action = obj.animation_data.action
    action.pose_markers.new("R_contact").frame = 40
    action.pose_markers.new("R_release").frame = 58
    with pytest.raises(RuntimeError, match="give the left foot no contact"):
        bpy.ops.mobility.analyze_clip()
    assert not obj.mobility.analysis.valid


def test_undo_restores_the_action(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.ed.undo_push(message="before analysis")
    bpy.ops.mobility.analyze_clip("EXEC_DEFAULT", True)  # True: push an undo step, as the UI
    action = bpy.data.objects["ACCAD_Walk"].animation_data.action
    assert action.pose_markers and action.use_frame_range
    bpy.ops.ed.undo()
    obj = bpy.data.objects["ACCAD_Walk"]
    action = obj.animation_data.action
    assert not action.pose_markers and not action.use_frame_range
    assert not obj.mobility.analysis.valid
