"""The coverage operator's modal path, driven the way Blender's event loop would drive it.

bpy will not construct an operator instance outside an operator call, so the operator's
invoke/modal delegate to ``blender.coverage.MapJob`` (its state machine) and these tests feed
that job stand-in events and a stand-in window manager that records the progress indicator,
the timer and the status text, with the real scene and armature.
"""

import time
from types import SimpleNamespace

import helpers
import numpy as np
import pytest
from helpers import submodule


class WindowManager(helpers.WindowManager):
    """Records what the job asks of Blender's window manager: its timers, and the progress."""

    def __init__(self):
        super().__init__()
        self.calls = []
        self.updates = []

    def progress_begin(self, lo, hi):
        self.calls.append(("begin", lo, hi))

    def progress_update(self, value):
        self.updates.append(value)

    def progress_end(self):
        self.calls.append(("end",))


class Workspace:
    def __init__(self):
        self.texts = []

    def status_text_set(self, text):
        self.texts.append(text)


def event(kind):
    return SimpleNamespace(type=kind)


def stand_in_context(bpy):
    return SimpleNamespace(
        window_manager=WindowManager(),
        workspace=Workspace(),
        window=None,
        scene=bpy.context.scene,
        active_object=bpy.context.active_object,
    )


def run_until_done(job, context, report, timeout=60.0):
    """TIMER events every 20 ms, as the operator's timer would send them."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        result = job.step(context, event("TIMER"), report)
        if result != {"RUNNING_MODAL"}:
            return result
        time.sleep(0.02)
    raise AssertionError("the map job did not finish")


def scene_state(bpy):
    return sorted(o.name for o in bpy.data.objects), "Mobility Maps" in bpy.data.collections


def test_modal_map_shows_progress_then_places_the_same_map_as_execute(addon, bpy, walk, tmp_path):
    coverage = submodule(addon, "blender.coverage")
    context, reports = stand_in_context(bpy), []
    job = coverage.MapJob(walk, "PLANAR", folder=str(tmp_path))
    job.start(context)
    wm, timer = context.window_manager, context.window_manager.timers[0]
    assert wm.calls == [("begin", 0, 100)] and not timer.removed
    # other events pass through to Blender while the worker runs
    assert job.step(context, event("MOUSEMOVE"), reports.append) == {"PASS_THROUGH"}
    assert scene_state(bpy)[1] is False  # nothing in the scene until it is done
    result = run_until_done(job, context, lambda level, text: reports.append((level, text)))
    assert result == {"FINISHED"}
    # the indicator went up to 100 % through intermediate values, then ended, timer removed
    assert wm.updates == sorted(wm.updates) and wm.updates[-1] == 100
    assert any(0 < u < 100 for u in wm.updates), wm.updates
    assert wm.calls[-1] == ("end",) and timer.removed
    texts = context.workspace.texts
    assert "Esc to cancel" in texts[-2] and " of " in texts[-2] and texts[-1] is None
    # placed, saved and reported like the batch path
    map_obj = bpy.data.collections["Mobility Maps"].objects["ACCAD_Walk Map Planar"]
    assert job.map_obj == map_obj
    assert reports == [({"INFO"}, "ACCAD_Walk Map Planar: " + job.job.result.summary())]
    assert (tmp_path / "ACCAD_Walk_planar.png").exists()
    modal_classes = np.array([a.value for a in map_obj.data.attributes["class"].data])
    assert bpy.ops.mobility.coverage_map(kind="PLANAR") == {"FINISHED"}
    again = bpy.data.collections["Mobility Maps"].objects["ACCAD_Walk Map Planar"]
    np.testing.assert_array_equal(
        [a.value for a in again.data.attributes["class"].data], modal_classes
    )


def test_escape_cancels_and_leaves_the_scene_unchanged(addon, bpy, walk):
    coverage = submodule(addon, "blender.coverage")
    before = scene_state(bpy)
    context, reports = stand_in_context(bpy), []
    job = coverage.MapJob(walk, "ORIENTATION")  # long enough to be running at the Esc
    job.start(context)
    assert job.step(context, event("ESC"), lambda *r: reports.append(r)) == {"RUNNING_MODAL"}
    result = run_until_done(job, context, lambda *r: reports.append(r))
    assert result == {"CANCELLED"}
    assert reports == [({"WARNING"}, "Coverage map cancelled; nothing was changed")]
    assert scene_state(bpy) == before
    assert context.window_manager.calls[-1] == ("end",)
    assert context.window_manager.timers[0].removed and context.workspace.texts[-1] is None


def test_a_failure_in_the_worker_is_reported_with_its_message(addon, bpy, walk, monkeypatch):
    coverage = submodule(addon, "blender.coverage")

    def broken(controller, request, progress=None):
        progress(10, 100)
        raise ValueError("the quality model broke on sample 10")

    monkeypatch.setitem(coverage.COMPUTE, "PLANAR", broken)
    before = scene_state(bpy)
    context, reports = stand_in_context(bpy), []
    job = coverage.MapJob(walk, "PLANAR")
    job.start(context)
    result = run_until_done(job, context, lambda *r: reports.append(r))
    assert result == {"CANCELLED"}
    assert len(reports) == 1 and reports[0][0] == {"ERROR"}
    assert "ValueError" in reports[0][1] and "broke on sample 10" in reports[0][1]
    assert "cancelled" not in reports[0][1]
    assert scene_state(bpy) == before
    assert context.window_manager.timers[0].removed


def test_bad_input_in_the_worker_is_reported_as_it_is(addon, bpy, walk, monkeypatch):
    coverage = submodule(addon, "blender.coverage")
    clip_error = submodule(addon, "core.clip").MobilityError

    def refuse(controller, request, progress=None):
        raise clip_error("a stretch of -2 m would shrink the path to nothing")

    monkeypatch.setitem(coverage.COMPUTE, "VOLUME", refuse)
    context, reports = stand_in_context(bpy), []
    job = coverage.MapJob(walk, "VOLUME")
    job.start(context)
    assert run_until_done(job, context, lambda *r: reports.append(r)) == {"CANCELLED"}
    assert reports == [({"ERROR"}, "a stretch of -2 m would shrink the path to nothing")]


def test_invoke_from_python_in_background_runs_the_batch_path(addon, bpy, walk):
    """`blender -b` has no event loop: Blender runs execute, which finishes in one call."""
    assert bpy.app.background
    assert bpy.ops.mobility.coverage_map("INVOKE_DEFAULT", kind="PLANAR") == {"FINISHED"}
    assert "ACCAD_Walk Map Planar" in bpy.data.collections["Mobility Maps"].objects


def test_create_progress_ends_the_indicator_when_the_work_fails(addon, bpy):
    progress = submodule(addon, "blender.progress")
    context = stand_in_context(bpy)
    with pytest.raises(RuntimeError), progress.create_progress(context, "Work") as shown:
        shown(3, 4)
        raise RuntimeError("failed half way")
    assert context.window_manager.updates[-1] == 75
    assert context.window_manager.calls == [("begin", 0, 100), ("end",)]
    assert (
        context.workspace.texts[-2] == "Work: 3 of 4 samples"
        and context.workspace.texts[-1] is None
    )
