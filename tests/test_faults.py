"""The fault matrix: bad input, odd files and hostile folders, tried through the operators and
the CLI as a user would. Each case asserts the outcome a user sees (the one-line message, or a
correct result), no traceback, every pre-existing action's keys unchanged, nothing half-made."""

import contextlib
import io
import json
import math
import os
import re
import time

import numpy as np
import pytest
from helpers import SAMPLES, submodule

DEG = math.pi / 180
BLENDER_REPORTS = ("Error: Loading", "Info: ", "Warning: ")  # Blender's own, on stdout


def scene_state(bpy):
    """Everything a failed run must leave as it was: every action's keys and markers, and the
    names of the actions and objects."""
    actions = {}
    for action in bpy.data.actions:
        curves = {}
        for layer in action.layers:
            for strip in layer.strips:
                for bag in strip.channelbags:
                    for fc in bag.fcurves:
                        co = np.empty(2 * len(fc.keyframe_points))
                        fc.keyframe_points.foreach_get("co", co)
                        curves[(fc.data_path, fc.array_index)] = co.tolist()
        markers = sorted((m.name, m.frame) for m in action.pose_markers)
        actions[action.name] = (curves, markers, tuple(action.frame_range))
    return actions, sorted(o.name for o in bpy.data.objects)


def refused(bpy, operator, match, **props):
    """Run an operator that must refuse with `match` in its message, changing nothing."""
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match=match) as err:
        operator(**props)
    assert "Traceback" not in str(err.value)
    assert scene_state(bpy) == before
    return str(err.value)


def open_walk(sample, analysed=True):
    obj = sample("accad_walk.blend")
    if analysed:
        import bpy

        bpy.ops.mobility.analyze_clip()
    return obj


def cli(*argv):
    """The CLI in this process: (exit code, stdout, stderr)."""
    import mobility_cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = mobility_cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def cli_refused(match, *argv):
    code, out, err = cli(*argv)
    lines = err.strip().splitlines()
    ours = [line for line in out.splitlines() if not line.startswith(BLENDER_REPORTS)]
    assert code != 0 and not ours, out  # no result line before the error
    assert len(lines) == 1 and lines[0].startswith("mobility: error: "), err
    assert not lines[0].startswith("mobility: error: Error:")
    assert match in lines[0], lines[0]
    return lines[0]


# --- data losses -------------------------------------------------------------------------------


def test_the_source_survives_save_and_reopen_and_rebuilds_the_same_result(
    addon, sample, bpy, tmp_path
):
    name = open_walk(sample).name
    assert bpy.ops.mobility.deform_clip(stretch=0.2, turn=20 * DEG) == {"FINISHED"}
    first = scene_state(bpy)[0]["ACCAD_Walk [deformed]"]
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert "ACCAD_Walk" in bpy.data.actions  # kept by the result's reference to it
    obj = bpy.data.objects[name]
    bpy.context.view_layer.objects.active = obj
    assert obj.animation_data.action.name == "ACCAD_Walk [deformed]"
    assert bpy.ops.mobility.deform_clip(stretch=0.2, turn=20 * DEG) == {"FINISHED"}
    assert obj.animation_data.action.name == "ACCAD_Walk [deformed]"  # not "[deformed] [deformed]"
    again = scene_state(bpy)[0]["ACCAD_Walk [deformed]"]
    assert again[0].keys() == first[0].keys()
    for key, co in first[0].items():
        np.testing.assert_allclose(again[0][key], co, atol=1e-6)


def test_one_action_on_two_armatures_keeps_both_results(addon, sample, bpy):
    a = open_walk(sample)
    b = a.copy()  # shares the data and the action
    bpy.context.scene.collection.objects.link(b)
    bpy.ops.mobility.deform_clip(stretch=0.2)
    result_a = a.animation_data.action
    bpy.context.view_layer.objects.active = b
    bpy.ops.mobility.analyze_clip()
    bpy.ops.mobility.deform_clip(turn=30 * DEG)
    result_b = b.animation_data.action
    assert result_a.name in bpy.data.actions and a.animation_data.action == result_a
    assert result_b != result_a and result_b["mobility_object"] == b.name
    assert result_a["mobility_parameters"]["stretch"] == pytest.approx(0.2)


def goal_at(bpy, addon, obj, forward, right, facing_deg=0.0, name="Goal"):
    """An Empty at a placement in the clip's start frame (facing its +Y)."""
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    world = controller.trajectory.matrices()[0] @ np.array([right, forward, 0.0, 1.0])
    goal = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(goal)
    goal.location = (world[0], world[1], 0.0)
    goal.rotation_euler = (0.0, 0.0, controller.trajectory.theta[0] + facing_deg * DEG)
    bpy.context.view_layer.update()
    return goal


def test_every_result_survives_a_save_whatever_is_assigned(addon, sample, bpy, tmp_path):
    """Deform, Step to Target, Steps, Plan to Target, save, reopen: the source and every result
    are there with their keys (only the last is assigned), each under its own name."""
    obj = open_walk(sample)
    armature = obj.name
    goal_at(bpy, addon, obj, 1.5, 0.2)
    assert bpy.ops.mobility.deform_clip(stretch=0.2) == {"FINISHED"}
    assert bpy.ops.mobility.step_to_target(target="Goal") == {"FINISHED"}
    assert bpy.ops.mobility.generate_steps(count=2) == {"FINISHED"}
    assert bpy.ops.mobility.plan_to_target(target="Goal") == {"FINISHED"}
    names = ["ACCAD_Walk", "ACCAD_Walk [deformed]", "ACCAD_Walk [plan]"]
    names += ["ACCAD_Walk [step to target]", "ACCAD_Walk [steps]"]
    before = scene_state(bpy)[0]
    assert sorted(before) == names  # Step to Target did not replace Deform's result
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert scene_state(bpy)[0] == before
    assert bpy.data.objects[armature].animation_data.action.name == "ACCAD_Walk [plan]"
    deformed = bpy.data.actions["ACCAD_Walk [deformed]"]
    assert deformed["mobility_parameters"]["stretch"] == pytest.approx(0.2)
    assert all(bpy.data.actions[n].use_fake_user for n in names[1:])
    assert not bpy.data.actions["ACCAD_Walk"].use_fake_user  # the user's own is left as it was


def test_a_renamed_armature_keeps_one_result(addon, sample, bpy):
    obj = open_walk(sample)
    assert bpy.ops.mobility.deform_clip(stretch=0.2) == {"FINISHED"}
    obj.name = "Walker"
    assert bpy.ops.mobility.deform_clip(turn=10 * DEG) == {"FINISHED"}
    assert sorted(a.name for a in bpy.data.actions) == ["ACCAD_Walk", "ACCAD_Walk [deformed]"]
    result = obj.animation_data.action
    assert result["mobility_object"] == "Walker"
    assert result["mobility_parameters"]["turn"] == pytest.approx(10 * DEG)
    # renamed with its source assigned again: the result is still the armature's
    obj.animation_data.action = bpy.data.actions["ACCAD_Walk"]
    obj.name = "Strider"
    assert bpy.ops.mobility.deform_clip(turn=-10 * DEG) == {"FINISHED"}
    assert sorted(a.name for a in bpy.data.actions) == ["ACCAD_Walk", "ACCAD_Walk [deformed]"]
    assert all(a.users for a in bpy.data.actions)


def test_a_deleted_armature_is_not_kept_by_its_results(addon, sample, bpy, tmp_path):
    obj = open_walk(sample)
    bpy.ops.mobility.deform_clip(stretch=0.2)
    bpy.data.objects.remove(obj)
    path = tmp_path / "deleted.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert not [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert "ACCAD_Walk [deformed]" in bpy.data.actions  # the result is kept, for reuse


def test_a_map_whose_folder_cannot_be_written_leaves_nothing(addon, sample, bpy, tmp_path):
    open_walk(sample)
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    msg = refused(
        bpy, bpy.ops.mobility.coverage_map, "cannot write the map's files", directory=str(blocker)
    )
    assert "pick a folder you can write to" in msg
    assert "Mobility Maps" not in bpy.data.collections and not bpy.data.meshes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a file"]


# --- parameters out of range ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("props", "match"),
    [
        ({"stretch": math.inf}, "stretch .* is outside this clip's range"),
        ({"stretch": 1e9}, r"stretch 1e\+09 m is outside this clip's range, -1.2.* to 1.3.* m"),
        ({"stretch": -1.3}, "stretch -1.3 m is outside"),
        ({"stretch": math.nan}, "stretch must be a finite number"),
        ({"turn": 100 * DEG}, "turn 100 deg is outside this clip's range, -90 to 90 deg"),
        ({"orientation": -80 * DEG}, "orientation -80 deg is outside .* -75 to 75 deg"),
    ],
)
def test_deform_parameters_beyond_their_range_are_refused(addon, sample, bpy, props, match):
    open_walk(sample)
    refused(bpy, bpy.ops.mobility.deform_clip, match, **props)


def test_the_ends_of_the_range_are_accepted(addon, sample, bpy):
    """A float property holds -90 degrees as a hair beyond it: the range's ends still work."""
    open_walk(sample)
    assert bpy.ops.mobility.deform_clip(turn=-90 * DEG, orientation=75 * DEG) == {"FINISHED"}


def test_steps_beyond_the_range_or_count_are_refused(addon, sample, bpy):
    open_walk(sample)
    refused(bpy, bpy.ops.mobility.generate_steps, "stretch 50 m is outside", stretch=50.0)
    obj = bpy.context.active_object
    refused(
        bpy,
        bpy.ops.mobility.generate_steps,
        "per-cycle list is empty",
        use_cycle_list=True,
    )
    assert not obj.mobility.cycles


@pytest.mark.parametrize(
    ("cell", "match"),
    [
        (math.nan, "a map cell of nan m does not fit this clip"),
        (10.0, "a map cell of 10.0 m does not fit this clip; .* at most 0.33"),
        (0.001, r"a 0.001 m cell makes about \d+ cells, more than the 250000 .* at least 0.0"),
    ],
)
def test_map_cells_that_do_not_fit_are_refused(addon, sample, bpy, cell, match):
    open_walk(sample)
    refused(bpy, bpy.ops.mobility.coverage_map, match, cell=cell)


def test_the_smallest_cell_the_message_names_is_accepted(addon, sample, bpy):
    obj = open_walk(sample)
    msg = refused(bpy, bpy.ops.mobility.coverage_map, "at least", cell=0.002)
    smallest = float(msg.rsplit("at least ", 1)[1].split(" m")[0])
    glue = submodule(addon, "blender.analysis")
    grid = submodule(addon, "core.grid")
    controller = glue.build_controller(obj).controller
    request = grid.MapRequest(cell=smallest)
    sampling = grid.Sampling.of(controller, request)
    assert sampling.grid.rows * sampling.grid.cols <= grid.MAX_CELLS


# --- files: presets and blends ----------------------------------------------------------------


def test_bone_map_presets_in_bad_places_and_bad_files(addon, sample, bpy, tmp_path):
    open_walk(sample, analysed=False)
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    refused(
        bpy,
        bpy.ops.mobility.save_bone_map,
        "Cannot save the bone map to .*pick a folder",
        filepath=str(blocker / "map.json"),
    )
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(256)))
    refused(bpy, bpy.ops.mobility.load_bone_map, "is not a text file", filepath=str(binary))
    listed = tmp_path / "list.json"
    listed.write_text(json.dumps({"roles": ["hips"]}))
    refused(
        bpy, bpy.ops.mobility.load_bone_map, "not a Mobility bone-map preset", filepath=str(listed)
    )
    refused(
        bpy, bpy.ops.mobility.load_bone_map, "No such file", filepath=str(tmp_path / "none.json")
    )


def test_cli_on_a_corrupt_blend(addon, tmp_path):
    bad = tmp_path / "corrupt.blend"
    bad.write_bytes(b"BLENDER-v500" + bytes(500))
    cli_refused("corrupt.blend", "analyze", "--blend", bad)


def test_cli_on_a_file_that_is_not_there(addon, tmp_path):
    cli_refused("no such .blend", "analyze", "--blend", tmp_path / "none.blend")


# --- the CLI's one line -------------------------------------------------------------------------


def test_cli_save_and_json_into_unwritable_places(addon, tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    walk = SAMPLES / "accad_walk.blend"
    cli_refused("", "deform", "--blend", walk, "--stretch", "0.1", "--json", blocker / "x.json")
    cli_refused("", "deform", "--blend", walk, "--stretch", "0.1", "--save", blocker / "x.blend")


def test_cli_negative_numbers_after_a_space(addon):
    walk = SAMPLES / "accad_walk.blend"
    cli_refused("stretch -1e+09 m is outside", "deform", "--blend", walk, "--stretch", "-1e9")
    code, out, _ = cli("deform", "--blend", walk, "--stretch", "-0.2", "--turn", "-10")
    assert code == 0 and "end placement" in out


@pytest.mark.parametrize(
    ("match", "args"),
    [
        ("--cycles is empty", ["steps", "--cycles", ""]),
        ("three numbers per cycle", ["steps", "--cycles", "0.1,2"]),
        ("--contact-height must be", ["analyze", "--contact-height", "-1"]),
        ("no action named 'Run'", ["analyze", "--action", "Run"]),
        ("a map cell of inf m", ["coverage", "--cell", "inf"]),
        ("a map cell of nan m", ["coverage", "--cell", "nan"]),
        ("give between 1 and 200 cycles (got 0)", ["steps", "--count", "0"]),
    ],
)
def test_cli_messages(addon, match, args):
    cli_refused(match, *args, "--blend", SAMPLES / "accad_walk.blend")


def test_cli_names_a_non_armature_object(addon, bpy, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
    bpy.ops.mesh.primitive_cube_add()
    path = tmp_path / "cube.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    cli_refused("'Cube' is a mesh, not an armature", "analyze", "--blend", path, "--object", "Cube")


def test_an_operator_error_reaches_the_cli_without_its_error_prefix(addon, bpy, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    obj.location.z = 2.0  # floating: no foot ever touches the floor
    path = tmp_path / "floating.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    cli_refused("stay 2.", "analyze", "--blend", path)


# --- clips that cannot make a controller ---------------------------------------------------------


def test_nothing_to_work_on(addon, bpy):
    bpy.ops.mesh.primitive_cube_add()
    refused(bpy, bpy.ops.mobility.analyze_clip, "Select an armature object")
    armature = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    refused(bpy, bpy.ops.mobility.analyze_clip, "no action assigned and no clip picked")


def test_an_action_without_keys(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    obj.animation_data.action = bpy.data.actions.new("Empty")
    refused(bpy, bpy.ops.mobility.analyze_clip, "no keys for")


def test_a_clip_too_short(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    action = obj.animation_data.action
    for fc in action.layers[0].strips[0].channelbags[0].fcurves:
        while len(fc.keyframe_points) > 3:
            fc.keyframe_points.remove(fc.keyframe_points[-1], fast=True)
    msg = refused(bpy, bpy.ops.mobility.analyze_clip, "has 3 frames; a step needs at least 4")
    assert "3 frames" in msg


def test_a_standing_clip(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    action = obj.animation_data.action
    for fc in action.layers[0].strips[0].channelbags[0].fcurves:
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        co[1::2] = co[1]  # every frame the first pose
        fc.keyframe_points.foreach_set("co", co)
        fc.update()
    refused(bpy, bpy.ops.mobility.analyze_clip, "no steady gait cycle .*and no step from rest")


def test_a_floating_rig(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    obj.location.z = 1.5
    bpy.context.view_layer.update()
    refused(bpy, bpy.ops.mobility.analyze_clip, r"stay 1\.5\d* m above the floor")


def test_a_one_legged_rig_names_the_missing_leg(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    bpy.ops.object.mode_set(mode="EDIT")
    for name in ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"):
        obj.data.edit_bones.remove(obj.data.edit_bones[name])
    bpy.ops.object.mode_set(mode="OBJECT")
    msg = refused(bpy, bpy.ops.mobility.analyze_clip, "missing roles: thigh_r, shin_r, foot_r")
    assert "hips" not in msg.split("missing roles:")[1]


def test_only_an_nla_strip_holds_the_clip(addon, sample, bpy):
    """As glTF imports leave it: the animation on an NLA track, no action assigned."""
    obj = open_walk(sample, analysed=False)
    action = obj.animation_data.action
    track = obj.animation_data.nla_tracks.new()
    track.strips.new(action.name, 1, action)
    obj.animation_data.action = None
    refused(bpy, bpy.ops.mobility.analyze_clip, "no action assigned and no clip picked")
    obj.mobility.action = action  # picked in the panel: works
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}


def test_deforming_a_result_deforms_its_source(addon, sample, bpy):
    obj = open_walk(sample)
    bpy.ops.mobility.deform_clip(stretch=0.3)
    bpy.ops.mobility.deform_clip(stretch=0.3)  # with the result assigned: rebuilt, not stacked
    names = sorted(a.name for a in bpy.data.actions)
    assert names == ["ACCAD_Walk", "ACCAD_Walk [deformed]"]
    assert obj.animation_data.action["mobility_parameters"]["stretch"] == pytest.approx(0.3)


@pytest.mark.parametrize("fps", [24, 30, 120])
def test_any_frame_rate(addon, sample, bpy, fps):
    """The scene's frame rate is the clip's: contacts and phases are in seconds."""
    obj = open_walk(sample, analysed=False)
    bpy.context.scene.render.fps = fps
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    a = obj.mobility.analysis
    assert a.fps == fps and a.kind == "CYCLE"


def test_a_missing_target(addon, sample, bpy):
    open_walk(sample)
    refused(bpy, bpy.ops.mobility.step_to_target, "No target object named 'Nope'", target="Nope")


# --- library data ----------------------------------------------------------------------------


def linked_walk(bpy, tmp_path):
    """The walk's armature linked into an empty file from a saved library file."""
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
    library = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library), copy=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    with bpy.data.libraries.load(str(library), link=True) as (src, dst):
        dst.objects = list(src.objects)
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    return obj


def test_linked_data_is_named(addon, bpy, tmp_path):
    obj = linked_walk(bpy, tmp_path)
    refused(
        bpy,
        bpy.ops.mobility.analyze_clip,
        "the armature object '%s' is linked from '.*library.blend'" % obj.name,
    )


def test_an_editable_override_is_accepted_and_a_linked_action_named(addon, bpy, tmp_path):
    obj = linked_walk(bpy, tmp_path)
    override = obj.override_create(remap_local_usages=True)
    override.data = obj.data.override_create(remap_local_usages=True)
    bpy.context.view_layer.objects.active = override
    # The armature is editable now; the action (which gets the markers) is still linked.
    msg = refused(bpy, bpy.ops.mobility.analyze_clip, "the action 'ACCAD_Walk' is linked from")
    assert "armature" not in msg.split("linked")[0]
    override.animation_data.action = override.animation_data.action.copy()  # made local
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}


def test_a_mirrored_armature_is_named_as_mirrored(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    obj.scale = (-1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    refused(bpy, bpy.ops.mobility.analyze_clip, r"mirrored.*negative scale.*Apply > Scale")


def test_unrelated_bone_names_are_refused(addon, sample, bpy):
    obj = open_walk(sample, analysed=False)
    for k, bone in enumerate(obj.data.bones):
        bone.name = "Bone.%03d" % k
    refused(bpy, bpy.ops.mobility.analyze_clip, "Cannot map the legs .*Bone Map")


def test_operators_run_twice_leave_one_result_each(addon, sample, bpy):
    obj = open_walk(sample)
    markers = scene_state(bpy)[0]["ACCAD_Walk"][1:]
    bpy.ops.mobility.analyze_clip()
    assert scene_state(bpy)[0]["ACCAD_Walk"][1:] == markers  # the same markers and range
    for _ in range(2):
        bpy.ops.mobility.generate_steps(count=2)
        bpy.ops.mobility.coverage_map(kind="PLANAR")
        obj.animation_data.action = bpy.data.actions["ACCAD_Walk"]
    assert sorted(a.name for a in bpy.data.actions) == ["ACCAD_Walk", "ACCAD_Walk [steps]"]
    maps = [o for o in bpy.data.objects if o.get("mobility_map")]
    assert len({o["mobility_map"] for o in maps}) == 1 and len(bpy.data.meshes) == len(
        [o for o in maps if o.type == "MESH"]
    )


# --- library files ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_library(addon, tmp_path_factory):
    """A library.json of the walk's cycle exported by the add-on, and its parsed JSON."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
    bpy.context.view_layer.objects.active = bpy.data.objects["ACCAD_Walk"]
    bpy.ops.mobility.analyze_clip()
    bpy.ops.mobility.library_add()
    path = tmp_path_factory.mktemp("library") / "lib" / "library.json"
    assert bpy.ops.mobility.library_export(filepath=str(path)) == {"FINISHED"}
    return path, json.loads(path.read_text())


def library_rows(bpy):
    return [(e.name, e.step_count, e.frame_start, e.frame_end, len(e["dark_blue"]))
            for e in bpy.context.scene.mobility_library.entries]  # fmt: skip


def with_library(bpy, good_library):
    """The walk open with the good library imported."""
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
    bpy.context.view_layer.objects.active = bpy.data.objects["ACCAD_Walk"]
    assert bpy.ops.mobility.library_import(filepath=str(good_library[0])) == {"FINISHED"}
    return library_rows(bpy)


DROP = "<drop>"  # a field left out


def second_entry(good_library, **changes):
    """The good library with a second entry, the first's with `changes` (DROP: left out)."""
    data = json.loads(json.dumps(good_library[1]))
    entry = dict(data["controllers"][0])
    for key, value in changes.items():
        if value == DROP:
            del entry[key]
        else:
            entry[key] = value
    data["controllers"].append(entry)
    return data


def write_npz(path, rows=5, **columns):
    arrays = {"stretch_m": np.zeros(rows), "turn_rad": np.zeros(rows)}
    arrays["orientation_rad"] = np.zeros(rows)
    arrays.update(columns)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)
    return path


def npz_entry(good_library, name, **columns):
    """A second entry whose steps are a new .npz beside library.json."""
    write_npz(good_library[0].parent / "bad" / name, **columns)
    return second_entry(good_library, valid_parameters={"steps": "bad/" + name})


def refused_import(bpy, good_library, data, match, name="bad.json", raw=None):
    """Importing `data` (or the bytes `raw`) is refused with one line naming the file and
    `match`, the library left as it was."""
    before = with_library(bpy, good_library)
    path = good_library[0].parent / name
    if raw is not None:
        path.write_bytes(raw)
    else:
        path.write_text(json.dumps(data))
    msg = refused(bpy, bpy.ops.mobility.library_import, match, filepath=str(path))
    assert "\n" not in msg.strip() and name in msg
    assert library_rows(bpy) == before
    return msg


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"frames": ["a", 1, 34]}, r"\('ACCAD_Walk'\), 'frames': wants \[first"),
        ({"frames": [1e12, -5]}, "'frames': wants"),
        ({"frames": [34, 1]}, "the first before the last"),
        ({"kind": "FLY"}, "'kind': wants one of CYCLE, START, STOP, STEP"),
        ({"ends": ["r", "r", "r"]}, "'ends': wants null or the support"),
        ({"fps": "fast"}, "'fps': wants frames per second"),
        ({"fps": 0}, "'fps': wants"),
        ({"leg_length_m": 0}, "'leg_length_m': wants"),
        ({"skeleton": None}, "'skeleton': wants"),
        ({"skeleton": {"bones": ["Hips"], "rest_lengths_m": [math.nan]}}, "'rest_lengths_m'"),
        ({"frames": DROP, "framez": [1, 34]}, "'framez' is not a field of a library entry"),
        ({"clip": DROP}, "lacks 'clip'"),
        ({"clip": None}, "'clip': wants text"),
        ({"action": 5}, "'action': wants a name or null"),
        ({"valid_parameters": "x.npz"}, "'valid_parameters': wants"),
        ({"valid_parameters": {"steps": "../../../etc/passwd"}}, "not a path inside"),
        ({"valid_parameters": {"steps": "/etc/passwd"}}, "not a path inside"),
    ],
)
def test_a_bad_library_entry_changes_nothing(addon, bpy, good_library, changes, match):
    data = second_entry(good_library, **changes)
    refused_import(bpy, good_library, data, "bad.json: controller 2.*" + match)


def test_a_library_file_with_nan_numbers_is_named(addon, bpy, good_library):
    data = second_entry(good_library, fps=math.nan)  # json writes NaN, Python reads it
    refused_import(bpy, good_library, data, r"controller 2 .*'fps': wants .*\(got nan\)")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ([], "it holds a JSON list, not an object"),
        (None, "it holds a JSON null"),
        ({"format": 2, "controllers": 5}, "'controllers' must be a non-empty list"),
        ({"format": 2, "addon_version": "0.1.0"}, "'controllers' must be a non-empty list"),
        ({"format": True, "controllers": []}, "not a library file this version can read"),
        ({"format": 2, "controllers": [5]}, "controller 1 is a JSON number, not an object"),
    ],
)
def test_a_library_file_of_the_wrong_shape(addon, bpy, good_library, data, match):
    refused_import(bpy, good_library, data, match)


def test_a_library_file_that_is_not_json(addon, bpy, good_library):
    refused_import(bpy, good_library, None, "not valid JSON", raw=b'{"format": 2, "contr')
    blend = (SAMPLES / "accad_walk.blend").read_bytes()[:4096]
    refused_import(bpy, good_library, None, "not UTF-8 text", "x.blend", raw=blend)


def test_library_parameters_are_read_only_inside_its_folder(addon, bpy, good_library, tmp_path):
    folder = good_library[0].parent
    outside = write_npz(tmp_path / "outside.npz")  # a good file, but outside
    link = folder / "linked.npz"
    link.unlink(missing_ok=True)
    link.symlink_to(outside)
    data = second_entry(good_library, valid_parameters={"steps": "linked.npz"})
    refused_import(bpy, good_library, data, "'linked.npz' goes through a symbolic link")
    zero = folder / "zero"
    zero.unlink(missing_ok=True)
    zero.symlink_to("/dev/zero")
    data = second_entry(good_library, valid_parameters={"steps": "zero"})
    refused_import(bpy, good_library, data, "symbolic link")
    data = second_entry(good_library, valid_parameters={"steps": str(outside)})
    refused_import(bpy, good_library, data, "not a path inside the library's folder")
    data = second_entry(good_library, valid_parameters={"steps": "none.npz"})
    refused_import(bpy, good_library, data, "none.npz is missing")
    (folder / "text.npz").write_text("not a zip")
    data = second_entry(good_library, valid_parameters={"steps": "text.npz"})
    refused_import(bpy, good_library, data, "text.npz is not a parameter file")


@pytest.mark.parametrize(
    ("columns", "match"),
    [
        ({"stretch_m": np.array([0.1, math.nan, 0, 0, 0])}, "stretch_m holds 1 values that are"),
        ({"turn_rad": np.full(5, 1e9)}, r"turn_rad 1e\+09 rad \(row 0\) is beyond"),
        ({"orientation_rad": np.zeros(3)}, "must be 1-D number arrays of one length"),
        ({"stretch_m": np.zeros(0), "turn_rad": np.zeros(0), "orientation_rad": np.zeros(0)},
         r"no dark-blue parameter sets \(0 rows\)"),
    ],
)  # fmt: skip
def test_library_parameters_with_bad_numbers(addon, bpy, good_library, columns, match):
    data = npz_entry(good_library, "bad_numbers.npz", **columns)
    refused_import(bpy, good_library, data, match)


def test_a_library_entry_with_too_many_rows_is_thinned_and_says_so(addon, bpy, good_library):
    library = submodule(addon, "core.library")
    rows = 3 * library.MAX_ROWS
    turn = np.linspace(-0.5, 0.5, rows)
    data = npz_entry(good_library, "many.npz", rows=rows, turn_rad=turn)
    with_library(bpy, good_library)
    path = good_library[0].parent / "many.json"
    path.write_text(json.dumps(data))
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        assert bpy.ops.mobility.library_import(filepath=str(path)) == {"FINISHED"}
    entry = bpy.context.scene.mobility_library.entries[1]
    assert entry.step_count == library.MAX_ROWS
    kept = np.array(entry["dark_blue"]).reshape(-1, 3)[:, 1]
    assert kept[0] == pytest.approx(-0.5) and kept[-1] == pytest.approx(0.5)  # evenly, ends too


def test_export_after_a_controllers_clip_was_deleted(addon, sample, bpy, tmp_path):
    open_walk(sample)
    bpy.ops.mobility.library_add()
    bpy.data.actions.remove(bpy.data.actions["ACCAD_Walk"])
    bpy.data.objects.remove(bpy.data.objects["ACCAD_Walk"])
    path = tmp_path / "library.json"
    msg = refused(bpy, bpy.ops.mobility.library_export, "has lost its clip", filepath=str(path))
    assert "remove it" in msg and not path.exists()


# --- Open Door --------------------------------------------------------------------------------


def open_door(sample, bpy):
    obj = sample("door.blend")
    bpy.ops.mobility.analyze_clip()
    return obj


def door_refused(bpy, match):
    door = bpy.data.objects["Door"]
    closed = door.rotation_euler.z
    msg = refused(bpy, bpy.ops.mobility.plan_door, match, door="Door", handle="Handle", goal="Goal")
    assert door.rotation_euler.z == closed  # the probe turn undone
    assert door.animation_data is None or door.animation_data.action is None
    return msg


def test_open_door_with_the_goal_at_nan(addon, sample, bpy):
    open_door(sample, bpy)
    bpy.data.objects["Goal"].location.x = math.nan
    bpy.context.view_layer.update()
    door_refused(bpy, "goal 'Goal' is at no finite place")


def test_open_door_with_a_door_mesh_without_faces(addon, sample, bpy):
    open_door(sample, bpy)
    door = bpy.data.objects["Door"]
    points = bpy.data.meshes.new("Points")
    points.from_pydata([tuple(v.co) for v in door.data.vertices], [], [])
    door.data = points
    bpy.context.view_layer.update()
    door_refused(bpy, "door 'Door' has no faces")


def test_open_door_refuses_a_door_held_by_a_driver(addon, sample, bpy):
    open_door(sample, bpy)
    door = bpy.data.objects["Door"]
    door.driver_add("rotation_euler", 2).driver.expression = "0.0"
    bpy.context.view_layer.update()
    door_refused(bpy, "does not swing by its Z rotation: a driver on its rotation_euler holds")


def test_open_door_refuses_a_door_held_by_a_limit_rotation(addon, sample, bpy):
    open_door(sample, bpy)
    door = bpy.data.objects["Door"]
    limit = door.constraints.new("LIMIT_ROTATION")
    limit.use_limit_z, limit.min_z, limit.max_z = True, door.rotation_euler.z, door.rotation_euler.z
    bpy.context.view_layer.update()
    msg = door_refused(bpy, "its constraint 'Limit Rotation' holds it")
    assert "turns the door 0 deg" in msg


# --- the CLI's values, steering and walks: bounded up front ------------------------------------


def test_cli_values_that_start_with_a_minus_sign(addon):
    walk = SAMPLES / "accad_walk.blend"
    cli_refused("'-1:UP': frames start at 0", "steer", "--blend", walk, "--frames", "10", "--keys",
                "-1:UP")  # fmt: skip
    code, out, err = cli("plan-to", "--blend", walk, "--placement", "-3", "0", "180")
    assert code == 0 and "Baked 'ACCAD_Walk [plan]'" in out, err
    cli_refused(
        "the placement (from the cycle's start: 0.50 m back, 0.10 m left, facing 5.0 deg right) "
        "is out of this clip's reach",
        *("step-to", "--blend", walk, "--placement", "-0.5", "-0.1", "-5"),
    )
    cli_refused("no object named '-Rig'", "analyze", "--blend", walk, "--object", "-Rig")


def test_cli_library_that_is_a_blend(addon):
    walk = SAMPLES / "accad_walk.blend"
    cli_refused("accad_walk.blend is not a library.json: it is not UTF-8 text", "plan-to",
                "--blend", walk, "--placement", "2", "0", "0", "--library", walk)  # fmt: skip


@pytest.mark.parametrize(
    ("library", "match"),
    [
        ("/dev/zero", "/dev/zero: not a regular file"),
        (SAMPLES, "sample_blends: a folder, not a library.json"),
        (SAMPLES / "none.json", "none.json: no such file"),
    ],
)
def test_cli_library_that_is_no_file(addon, library, match):
    cli_refused(match, "plan-to", "--blend", SAMPLES / "accad_walk.blend", "--placement", "2",
                "0", "0", "--library", library)  # fmt: skip


def test_cli_door_seed_below_zero_names_the_flag(addon):
    cli_refused("--seed must be a whole number >= 0 (got -1)", "door", "--blend",
                SAMPLES / "door.blend", "--door", "Door", "--handle", "Handle", "--goal", "Goal",
                "--seed", "-1")  # fmt: skip


@pytest.mark.parametrize(
    ("options", "match"),
    [
        (["--turn-step", "-1000"], "a turn step of -1000 deg per press is outside this clip's"),
        (
            ["--stretch-step", "1e9"],
            r"a stride step of 1e\+09 m per press is outside .* at most 1.33\d m",
        ),
        (["--orientation-step", "nan"], "an? orientation step of nan deg"),
        (["--frames", "1000000000"], "steer at most 63636 frames with this 22-bone rig"),
    ],
)
def test_cli_steering_out_of_bounds_is_refused_up_front(addon, options, match):
    args = ["steer", "--blend", SAMPLES / "accad_walk.blend", "--frames", "40", *options]
    line = cli_refused("", *args)
    assert re.search(match, line), line


def test_steering_says_which_presses_it_refused(addon):
    code, out, err = cli("steer", "--blend", SAMPLES / "accad_walk.blend", "--frames", "40",
                         "--turn-step", "80", "--keys", "0:LEFT,1:LEFT")  # fmt: skip
    assert code == 0, err
    assert (
        "1 key refused (first: LEFT after frame 1, turn +160 deg is beyond the controller's 90)"
        in out
    )


def test_follow_curve_too_long_for_one_walk_is_refused_before_the_work(addon, sample, bpy):
    obj = open_walk(sample)
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start = controller.trajectory.matrices()[0]
    data = bpy.data.curves.new("Km", "CURVE")
    spline = data.splines.new("POLY")
    spline.points.add(1)
    for p, forward in zip(spline.points, (0.0, 1000.0)):
        p.co = (*(start @ np.array([0.0, forward, 0.0, 1.0]))[:3], 1.0)
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Km", data))
    started = time.perf_counter()
    msg = refused(bpy, bpy.ops.mobility.follow_curve, "'Km' is 1000 m long, too long for one walk",
                  curve="Km")  # fmt: skip
    assert "a walk has at most 200" in msg and time.perf_counter() - started < 3.0


# --- batch -------------------------------------------------------------------------------------


def test_batch_settings_out_of_bounds(addon, tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    out = tmp_path / "out"
    cli_refused("--cell must be a number of metres >= 0", "batch", folder, "--out", out, "--cell",
                "nan")  # fmt: skip
    cli_refused("--jobs must be 0 (one per core) or more worker processes (got -3)", "batch",
                folder, "--out", out, "--jobs", "-3")  # fmt: skip
    assert not out.exists()


def test_a_second_batch_on_the_same_out_is_refused_with_the_first_s_pid(addon, tmp_path):
    import batch

    folder = tmp_path / "clips"
    folder.mkdir()
    out = tmp_path / "out"
    with batch.out_lock(out):
        cli_refused("another batch (pid %d) is writing to" % os.getpid(), "batch", folder, "--out",
                    out)  # fmt: skip
        assert not (out / "manifest.json").exists()
    code, out_text, err = cli("batch", folder, "--out", out)  # the lock is gone with the first
    assert code == 0 and "0 clips in" in out_text, err


def test_a_batch_of_empty_and_truncated_bvh_files_gives_one_line_each(addon, sample, bpy, tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    (folder / "empty.bvh").write_bytes(b"")
    open_walk(sample, analysed=False)
    bpy.ops.export_anim.bvh(filepath=str(tmp_path / "walk.bvh"), frame_start=1, frame_end=60)
    walk = (tmp_path / "walk.bvh").read_bytes()
    (folder / "truncated.bvh").write_bytes(walk[: len(walk) // 3])
    out = tmp_path / "out"
    code, text, err = cli("batch", folder, "--out", out, "--jobs", "1")
    assert code == 0, err
    lines = [line for line in text.splitlines() if line.startswith("[")]
    assert len(lines) == 2 and all("Traceback" not in line for line in lines), text
    records = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/done.json")}
    assert records["empty.bvh"]["message"].startswith(
        "the BVH importer cannot read empty.bvh (the file is empty): "
    )
    message = records["truncated.bvh"]["message"]
    assert message.startswith("the BVH importer cannot read truncated.bvh: ")
    assert "\n" not in message and "File " not in message and len(message) < 200, message


def make_local_label(bpy, message):
    """The Make Local menu entry a message names, checked against Blender's own menu, and
    the operator type it is."""
    items = bpy.ops.object.make_local.get_rna_type().properties["type"].enum_items
    named = message.split("Make Local... > ")[1].split(")")[0]
    return next(i.identifier for i in items if i.name == named)


def test_the_linked_armature_s_advice_leads_to_a_clip_that_works(addon, bpy, tmp_path):
    obj = linked_walk(bpy, tmp_path)
    msg = refused(bpy, bpy.ops.mobility.analyze_clip, "armature object .* is linked from")
    obj.select_set(True)
    bpy.ops.object.make_local(type=make_local_label(bpy, msg))  # as the message says
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}


def test_the_overridden_armature_s_advice_leads_to_a_clip_that_works(addon, bpy, tmp_path):
    obj = linked_walk(bpy, tmp_path)
    override = obj.override_create(remap_local_usages=True)
    override.data = obj.data.override_create(remap_local_usages=True)
    bpy.context.view_layer.objects.active = override
    msg = refused(bpy, bpy.ops.mobility.analyze_clip, "the action 'ACCAD_Walk' is linked from")
    override.select_set(True)
    bpy.ops.object.make_local(type=make_local_label(bpy, msg))
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
