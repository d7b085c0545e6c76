"""Preview Target (issue 27): its core without a viewport against what Step and Plan to Target
bake (Blender's pose), the modal operator's state machine driven by stand-in events and a
stand-in context (as test_steer.py drives steering), its overlay with a stand-in gpu, and the
refusal without a window."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    evaluated_world,
    event,
    place_target,
    pose_placement,
    press,
    stand_in_context,
    stand_in_gpu,
    submodule,
)

DEG = np.pi / 180


def baked_touch_downs(bpy, obj, action):
    """(K, 3) Blender's evaluated balls of the feet at each touch-down marker of `action`."""
    m = obj.mobility.bone_map
    out = []
    for side in ("l", "r"):
        frames = sorted(
            round(k.frame) for k in action.pose_markers if k.name == side.upper() + "_contact"
        )
        ball = evaluated_world(bpy, obj, frames, [getattr(m, "toe_" + side)])[:, 0, :3, 3]
        out.append(ball)
    return np.concatenate(out)


def nearest_gaps(a, b):
    """For each point of `a`, the distance to the nearest point of `b`."""
    return np.linalg.norm(a[:, None] - b[None], axis=-1).min(axis=1)


def test_the_step_preview_shows_where_step_to_target_puts_the_feet(addon, bpy, walk):
    preview = submodule(addon, "blender.preview")
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    cycle_start = controller.trajectory.matrices()[0]
    wanted = controller.end_placement(0.2, 20 * DEG, -10 * DEG)
    target = place_target(bpy, cycle_start, wanted)
    shown = preview.TargetPreviewer(walk, target, "STEP")(target)
    assert shown.reachable and shown.message.startswith("Step to Target: reachable")
    assert "no map cell under the target" in shown.message
    np.testing.assert_allclose(shown.placement, wanted, atol=1e-3)
    assert bpy.ops.mobility.step_to_target(target="Goal") == {"FINISHED"}
    action = walk.animation_data.action
    feet = baked_touch_downs(bpy, walk, action)
    drawn = preview.TargetPreviewer(walk, target, "STEP").world(shown.footprints)
    gaps = nearest_gaps(drawn, feet)
    print("\nstep preview: %d touch-downs, %.1f mm from the bake at worst" % (
        len(drawn), 1000 * gaps.max()))  # fmt: skip
    assert len(drawn) == len(feet) and gaps.max() < 0.02
    # out of reach: the nearest reachable placement is named
    far = place_target(bpy, cycle_start, (0.0, 40.0, 0.0))
    refused = preview.TargetPreviewer(walk, far, "STEP")(far)
    assert not refused.reachable and "nearest reachable placement is" in refused.message


def test_the_plan_preview_shows_the_plan_plan_to_target_bakes(addon, bpy, walk):
    preview = submodule(addon, "blender.preview")
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    goal = (0.5, 3.5, -40 * DEG)
    target = place_target(bpy, controller.first_ground, goal)
    previewer = preview.TargetPreviewer(walk, target, "PLAN")
    shown = previewer(target)
    assert shown.reachable and shown.message.startswith("Plan to Target: ")
    assert np.hypot(*(shown.placement[:2] - goal[:2])) < 0.01
    assert bpy.ops.mobility.plan_to_target(target="Goal") == {"FINISHED"}
    action = walk.animation_data.action
    steps = action["mobility_plan"]
    assert len(shown.schedule) == len(steps)
    assert "%d step" % len(steps) in shown.message
    feet = baked_touch_downs(bpy, walk, action)
    drawn = previewer.world(shown.footprints)
    gaps = nearest_gaps(drawn, feet)
    print("\nplan preview: %d touch-downs for %d baked, %.1f mm from the bake at worst" % (
        len(drawn), len(feet), 1000 * gaps.max()))  # fmt: skip
    assert len(drawn) == len(feet) and gaps.max() < 0.02


def test_the_cell_under_the_target_is_the_map_s(addon):
    core = submodule(addon, "core.preview")
    grid = submodule(addon, "core.grid").MapGrid(x0=-1.0, y0=0.0, cell=0.5, rows=2, cols=4)
    classes = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    assert core.cell_under(grid, classes, (0.25, 0.75)) == 6  # row 1, column 2
    assert (
        core.cell_under(grid, classes, (5.0, 0.0)) == submodule(addon, "core.quality").NOT_COVERED
    )
    assert "dark-blue" in core.describe_cell(0) and "2 frames with leg" in core.describe_cell(5)


class Driver:
    """Feeds a preview job events as Blender's event loop would."""

    def __init__(self, addon, bpy, obj, target, mode):
        self.context, self.reports = stand_in_context(bpy), []
        self.job = submodule(addon, "blender.preview").PreviewJob(obj, target, mode)
        self.job.start(self.context)

    def send(self, e):
        return self.job.step(
            self.context, e, lambda level, text: self.reports.append((level, text))
        )


def actions_and_pose(bpy, obj):
    return (
        sorted(a.name for a in bpy.data.actions),
        obj.animation_data.action.name,
        (bpy.context.scene.frame_start, bpy.context.scene.frame_end),
        tuple(map(tuple, obj.matrix_world)),
    )


def test_the_modal_preview_follows_the_target_esc_changes_nothing_enter_bakes(addon, bpy, walk):
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    cycle_start = controller.trajectory.matrices()[0]
    target = place_target(bpy, cycle_start, controller.end_placement(0.1, 0.0, 0.0))
    before = actions_and_pose(bpy, walk)
    drive = Driver(addon, bpy, walk, target, "STEP")
    header = drive.context.area.headers
    assert header[-1].startswith("Step to Target: reachable")
    assert "move the target" in drive.context.workspace.texts[-1]
    first = drive.job.preview
    # the user moves the target (G in the viewport): the next timer tick shows the new place
    place_target(bpy, cycle_start, controller.end_placement(-0.3, 30 * DEG, 0.0))
    assert drive.send(event("TIMER")) == {"RUNNING_MODAL"}
    moved = drive.job.preview
    assert not np.allclose(moved.placement, first.placement)
    assert np.abs(moved.footprints - first.footprints).max() > 0.1
    assert drive.send(event("TIMER")) == {"RUNNING_MODAL"} and drive.job.preview is moved
    assert drive.send(press("G")) == {"PASS_THROUGH"}  # moving stays Blender's
    assert drive.send(event("Z", "PRESS", ctrl=True)) == {"PASS_THROUGH"}
    assert drive.send(press("ESC")) == {"CANCELLED"}
    assert drive.reports[-1] == ({"INFO"}, "Preview cancelled; nothing was changed")
    assert actions_and_pose(bpy, walk) == before
    assert drive.context.window_manager.timers[0].removed
    assert header[-1] is None and drive.context.workspace.texts[-1] is None
    # again, and Enter bakes what the preview showed
    drive = Driver(addon, bpy, walk, target, "STEP")
    shown = drive.job.preview
    assert drive.send(press("RET")) == {"FINISHED"}
    action = walk.animation_data.action
    assert action.name == "ACCAD_Walk [step to target]"
    assert drive.reports[-1][1].startswith("Baked 'ACCAD_Walk [step to target]'")
    end = pose_placement(bpy, addon, walk, round(action.frame_range[1]), cycle_start)
    assert np.hypot(*(end[:2] - shown.placement[:2])) < 0.01
    assert drive.context.window_manager.timers[0].removed


def test_a_target_gone_ends_the_preview_cleanly(addon, bpy, walk):
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    target = place_target(bpy, controller.first_ground, (0.0, 3.0, 0.0))
    drive = Driver(addon, bpy, walk, target, "PLAN")
    assert drive.context.area.headers[-1].startswith("Plan to Target: ")
    target.name = "renamed"  # as after an undo or a delete
    assert drive.send(event("TIMER")) == {"CANCELLED"}
    assert "'Goal' is gone" in drive.reports[-1][1]
    assert drive.context.window_manager.timers[0].removed


def test_the_preview_overlay_draws_the_feet_and_the_cell_colour(addon, bpy, walk, monkeypatch):
    drawn = []
    gpu, extras, batch = stand_in_gpu(drawn)
    for name, module in (("gpu", gpu), ("gpu_extras", extras), ("gpu_extras.batch", batch)):
        monkeypatch.setitem(sys.modules, name, module)
    path = Path(submodule(addon, "blender.preview").__file__).with_name("overlay.py")
    spec = importlib.util.spec_from_file_location("overlay_under_test", path)
    overlay = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(overlay)
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    target = place_target(bpy, controller.trajectory.matrices()[0], (0.0, 1.4, 0.0))
    drive = Driver(addon, bpy, walk, target, "STEP")  # in the background: no overlay added
    assert drive.job.overlay is None
    footprints, where, colour = drive.job.geometry()
    assert colour is None and len(footprints) == len(drive.job.preview.footprints)
    dark_blue = tuple(submodule(addon, "core.png").CLASS_COLOURS[0])
    drawing = overlay.PreviewOverlay(lambda: (footprints, where, dark_blue))
    drawing.add()
    drawing._draw()
    drawing.remove()
    drawing.remove()
    assert drawing.handle is None
    kinds = [(kind, count, tuple(u["color"])) for kind, count, u in drawn]
    assert ("LINES", 4 * len(footprints), overlay.FOOTHOLD) in kinds
    assert ("LINE_STRIP", 5, dark_blue) in kinds and ("TRIS", 6, dark_blue) in kinds
    drive.send(press("ESC"))


def test_preview_without_a_window_points_to_step_and_plan(addon, bpy, walk):
    assert bpy.app.background
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Goal", None))
    for mode in ("INVOKE_DEFAULT", "EXEC_DEFAULT"):
        with pytest.raises(RuntimeError, match=r"interactive.*step-to / plan-to"):
            bpy.ops.mobility.preview_target(mode, target="Goal")


def test_the_preview_shows_the_planar_map_s_class_under_the_target(addon, bpy, walk):
    """With the clip's planar map in the scene: the class of the cell the target stands on (the
    map object's own attribute), in the report line and as the colour drawn under it."""
    coverage, grid = submodule(addon, "blender.coverage"), submodule(addon, "core.grid")
    quality = submodule(addon, "core.quality")
    map_obj, cmap, _ = coverage.coverage_map(
        walk, bpy.context.scene, "PLANAR", request=grid.MapRequest(samples=(16, 32))
    )
    controller = submodule(addon, "blender.analysis").build_controller(walk).controller
    cycle_start = controller.trajectory.matrices()[0]
    end = controller.end_placement(0.0, 0.0, 0.0)  # the undeformed end: dark blue (DESIGN 9)
    rows, cols = np.nonzero(cmap.covered & (cmap.classes != quality.VALID))
    g = cmap.grid  # and the centre of a covered cell of another class
    other = (g.x0 + (cols[0] + 0.5) * g.cell, g.y0 + (rows[0] + 0.5) * g.cell, 0.0)
    for placement, wanted in ((end, quality.VALID), (other, None)):
        target = place_target(bpy, cycle_start, placement)
        row, col, inside = cmap.grid.locate(np.array(placement[:2]))
        assert inside
        expected = int(cmap.classes[row, col])
        assert expected == wanted if wanted is not None else expected != quality.VALID
        drive = Driver(addon, bpy, walk, target, "STEP")
        shown = drive.job.preview
        assert shown.cell == expected
        described = submodule(addon, "core.preview").describe_cell(expected)
        assert described in drive.context.area.headers[-1]
        _, _, colour = drive.job.geometry()
        np.testing.assert_array_equal(colour, submodule(addon, "core.png").CLASS_COLOURS[expected])
        drive.send(press("ESC"))
    assert map_obj.name in bpy.data.objects
