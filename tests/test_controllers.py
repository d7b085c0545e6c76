"""Controller kinds: the cycle, start step, stop step and rest-to-rest step a clip holds, picked
in the panel or on the command line; the single-step maps they make (the paper's Figures 3 and
4) and the picture a user sees of a map."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT, SAMPLES, submodule

CLI = ROOT / "scripts" / "mobility_cli.py"

# (kind, first frame, last frame) of each controller analysis lists, in the panel's order.
HOLDS = {
    "accad_walk.blend": [("CYCLE", 189, 226)],
    "accad_walk_to_stand.blend": [("CYCLE", 45, 85), ("STOP", 85, 166)],
    "accad_stand_to_walk.blend": [("CYCLE", 98, 141), ("START", 1, 76)],
    "accad_walk_back_to_stand.blend": [("CYCLE", 60, 102), ("START", 1, 60), ("STOP", 166, 246)],
    "accad_sidestep_left.blend": [("CYCLE", 195, 237), ("START", 77, 153), ("STEP", 1, 109)],
}


def listed(obj):
    return [(c.kind, c.frame_start, c.frame_end) for c in obj.mobility.analysis.controllers]


def contact_starts(obj):
    a = obj.mobility.analysis
    return [int(r.split("-")[0]) for side in (a.contacts_l, a.contacts_r) for r in side.split(", ")]


@pytest.mark.parametrize("blend", sorted(HOLDS))
def test_analysis_lists_the_controllers_each_sample_holds(addon, sample, bpy, blend):
    obj = sample(blend)
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    a = obj.mobility.analysis
    assert listed(obj) == HOLDS[blend]
    # Nothing picked: the choice of before (a step from rest to rest, else the cycle).
    assert obj.mobility.controller == "AUTO"
    assert a.kind == ("STEP" if blend == "accad_sidestep_left.blend" else "CYCLE")
    starts = contact_starts(obj)
    for kind, first, last in listed(obj):
        if kind == "START":  # from standing to where the walk's first steady cycle begins
            assert first == a.frame_start or blend == "accad_sidestep_left.blend"
            assert last in starts
            assert any(k == "CYCLE" for k, *_ in listed(obj))
        if kind == "STOP":  # from the walk's last steady cycle end to standing at the end
            assert last == a.frame_end
            assert min(abs(first - s) for s in starts) <= 3  # a cycle end, near a contact
    assert "Holds: " in a.report


@pytest.mark.parametrize("kind", ["CYCLE", "START", "STOP"])
def test_picking_a_kind_builds_it_and_survives_analyse(addon, sample, bpy, kind):
    obj = sample("accad_walk_back_to_stand.blend")
    obj.mobility.controller = kind
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    a, action = obj.mobility.analysis, obj.animation_data.action
    first, last = next((f, e) for k, f, e in listed(obj) if k == kind)
    assert a.kind == kind and (a.cycle_start, a.cycle_end) == (first, last)
    assert action.use_frame_range and tuple(action.frame_range) == (first, last)
    assert a.cycle_reason.startswith(kind.capitalize() + " frames %d-%d" % (first, last))
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}  # kept across Analyse
    assert obj.mobility.controller == kind and a.kind == kind
    built = submodule(addon, "blender.analysis").build_controller(obj).controller
    assert built.analysis.cycle.kind == kind
    assert (built.analysis.frame(built.analysis.cycle.start), tuple(action.frame_range)[1]) == (
        first,
        last,
    )
    obj.mobility.controller = "AUTO"  # back to the default choice
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"} and a.kind == "CYCLE"


def test_a_kind_the_clip_does_not_hold_says_what_it_holds(addon, sample, bpy):
    obj = sample("accad_walk_to_stand.blend")
    obj.mobility.controller = "STEP"
    with pytest.raises(RuntimeError, match=r"holds no step \(it holds cycle frames 45-85, stop"):
        bpy.ops.mobility.analyze_clip()


def run_cli(*args):
    proc = subprocess.run(
        [sys.executable, str(CLI), *args], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.blender
@pytest.mark.parametrize("kind", ["cycle", "stop"])
def test_cli_controller_option(tmp_path, kind):
    out = tmp_path / "a.json"
    blend = str(SAMPLES / "accad_walk_to_stand.blend")
    run_cli("analyze", "--blend", blend, "--controller", kind, "--json", str(out))
    data = json.loads(out.read_text())
    assert [c["kind"] for c in data["controllers"]] == ["CYCLE", "STOP"]
    chosen = next(c for c in data["controllers"] if c["kind"] == kind.upper())
    assert data["cycle"]["kind"] == kind.upper()
    assert (data["cycle"]["frame_start"], data["cycle"]["frame_end"]) == (
        chosen["frame_start"],
        chosen["frame_end"],
    )


def undeformed_cell(json_path):
    """(row, col) of the cell the clip's own end lands in, from a map's JSON."""
    data = json.loads(json_path.read_text())
    g, (x, y) = data["grid"], data["undeformed_end"][:2]
    return data, (int((y - g["y0"]) // g["cell"]), int((x - g["x0"]) // g["cell"]))


def test_stop_step_orientation_map_is_dark_blue_and_renders_whole(addon, bpy, tmp_path):
    """The paper's Figure 4 for a stop step: a wide range of final orientations valid around
    the undeformed end, each cell's range in the JSON; and its Workbench picture shows the map,
    the legend in dark letters and the character's start pose, nothing cut off."""
    import render_map
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    saved = tmp_path / "stop.blend"
    blend = str(SAMPLES / "accad_walk_to_stand.blend")
    run_cli(
        "coverage", "--blend", blend, "--controller", "stop", "--kind", "orientation",
        "--out", str(tmp_path), "--save", str(saved),
    )  # fmt: skip
    data, cell = undeformed_cell(tmp_path / "ACCAD_WalkToStand_orientation.json")
    assert data["frame_count"] == 166 - 85 + 1  # the stop step's frames
    arrays = np.load(tmp_path / "ACCAD_WalkToStand_orientation.npz")
    covered = arrays["sweep"][..., 0] != submodule(addon, "core.maps").NOT_COVERED
    quarter = (arrays["bins"] <= 4) & covered
    # judged as baked with balance (issue 24), turning right by 30 deg or more over the final
    # rest takes the centre of mass off the pivoted feet: no cell keeps all of -75..75 deg;
    # 62 of 535 keep a quarter or more (issue 12's checks alone: 52 all valid)
    assert quarter.sum() >= 0.05 * covered.sum(), (quarter.sum(), covered.sum())
    assert quarter[cell]
    ranges = {(r, c): (lo, hi) for r, c, lo, hi in data["valid_orientations_deg"]}
    lo, hi = ranges[cell]  # the step as captured ends in any orientation from 0 to +75 deg
    assert lo <= 0 and hi - lo >= 60

    bpy.ops.wm.open_mainfile(filepath=str(saved))
    scene, map_obj = bpy.context.scene, bpy.data.objects["ACCAD_WalkToStand Map Orientation"]
    picture = render_map.render_map(scene, map_obj, tmp_path / "stop_render.png")
    assert [o.name for o in bpy.data.objects if "Mobility Map" in o.name] == []  # cleaned up
    image = bpy.data.images.load(str(picture))
    w, h = image.size
    rgb = np.array(image.pixels[:]).reshape(h, w, 4)[..., :3]  # rows bottom-up, as the camera
    # Where the legend lands in the picture: framed as render_map frames it.
    figure = render_map.figure_mesh(render_map.armature_of(scene, map_obj))
    scene.collection.objects.link(figure)
    shown = {map_obj, *map_obj.children, figure}
    scale = render_map.scale_bar(scene, map_obj, shown)
    shown.update(scale)
    cam, (scene.render.resolution_x, scene.render.resolution_y) = render_map.frame_camera(
        scene, map_obj, shown
    )
    assert (scene.render.resolution_x, scene.render.resolution_y) == (w, h)
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def box(obj):
        corners = [
            world_to_camera_view(scene, cam, obj.matrix_world @ Vector(c))
            for c in obj.evaluated_get(depsgraph).bound_box
        ]
        return [min(c[i] for c in corners) for i in (0, 1)], [
            max(c[i] for c in corners) for i in (0, 1)
        ]

    legend = [o for o in map_obj.children if "Legend" in o.name]
    assert len(legend) == 7  # the swatches and six labels
    for obj in legend:  # each fully inside the picture
        lo, hi = box(obj)
        assert min(lo) > 0 and max(hi) < 1, obj.name
    for obj in (o for o in legend if o.type == "FONT"):  # dark letters on the light background
        (x0, y0), (x1, y1) = box(obj)
        patch = rgb[int(y0 * h) : int(y1 * h) + 1, int(x0 * w) : int(x1 * w) + 1]
        grey = patch.mean(axis=-1)
        assert np.median(grey) > 0.8 and grey.min() < 0.2, obj.data.body
    # The character's start pose: grey figure pixels at the start of the map.
    (x0, y0), (x1, y1) = box(figure)
    patch = rgb[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]
    figure_grey = (np.ptp(patch, axis=-1) < 0.08) & (patch.mean(axis=-1) < 0.7)
    assert figure_grey.sum() > 200
    # The metre scale under the map: dark ink where its bar and its label are
    bar, label = scale
    assert label.data.vertices and bar.dimensions.x > 0.09  # a round length: 0.1 m or more
    for obj in scale:
        (x0, y0), (x1, y1) = box(obj)
        patch = rgb[int(y0 * h) : int(y1 * h) + 1, int(x0 * w) : int(x1 * w) + 1]
        assert patch.mean(axis=-1).min() < 0.2, obj.name


def test_start_step_planar_map(addon, sample, bpy, tmp_path):
    """A start step's map (stand to walk): the clip's own end lands in a dark-blue cell."""
    obj = sample("accad_stand_to_walk.blend")
    obj.mobility.controller = "START"
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    assert obj.mobility.analysis.kind == "START"
    coverage = submodule(addon, "blender.coverage")
    _, cmap, paths = coverage.coverage_map(obj, bpy.context.scene, "PLANAR", tmp_path)
    data, cell = undeformed_cell(paths["json"])
    assert data["frame_count"] == 76
    valid = submodule(addon, "core.maps").VALID
    assert cmap.class_counts()[valid] > 0.1 * cmap.covered.sum()  # 12 % (issue 24: crouch)
    assert cmap.classes[cell] == valid
