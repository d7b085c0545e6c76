"""Live steering (issue 13): the headless session, the modal operator's state machine driven by
stand-in events, a stand-in timer and clock (bpy builds no operator instance outside a call, see
test_coverage_operator.py), the bake, and the CLI's key script."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    ROOT,
    SAMPLES,
    contact_intervals,
    evaluated_world,
    event,
    press,
    stand_in_context,
    stand_in_gpu,
    submodule,
)

DEG = np.pi / 180
BALLS = {"l": "LeftToeBase", "r": "RightToeBase"}


def session_of(addon, obj, **settings):
    steering = submodule(addon, "core.steering")
    steer = submodule(addon, "blender.steer")
    return steer.new_session(obj, steering.SteerSettings(**settings))


def fit_circle(xy):
    """Least-squares circle x^2 + y^2 + D x + E y + F = 0: (centre, radius)."""
    a = np.column_stack([xy, np.ones(len(xy))])
    d, e, f = np.linalg.lstsq(a, -(xy**2).sum(axis=1), rcond=None)[0]
    centre = -np.array([d, e]) / 2
    return centre, float(np.sqrt(centre @ centre - f))


def test_three_left_presses_walk_a_circle_of_path_length_over_turn(addon, walk):
    session = session_of(addon, walk)
    n = session.controller.frame_count
    session.run([(0, "LEFT")] * 3, 14 * (n - 1) + 1)  # 14 cycles of 30 deg: past a full circle
    np.testing.assert_allclose(session.parameters, [0.0, 30 * DEG, 0.0])
    hips = np.array([f.ground[:2, 3] for f in session.frames])[2 * (n - 1) :]  # eased in
    centre, radius = fit_circle(hips)
    expected = session.controller.path_length / (30 * DEG)
    spread = np.linalg.norm(hips - centre, axis=-1)
    print(
        "\nradius %.3f m, path length / turn %.3f m (%.2f %%); hips within %.3f..%.3f m"
        % (radius, expected, 100 * (radius / expected - 1), spread.min(), spread.max())
    )
    assert radius == pytest.approx(expected, rel=0.03)
    assert spread.max() - spread.min() < 0.1 * radius  # a circle, not a spiral


def ball_slides(world, source, names, intervals, shortfall):
    """Per contact, how far the ball of the foot slides on the floor beyond the capture's own
    roll: the sum over the contact's frames of each step's excess over the source ball's step
    at the same cycle frame (frames the IK reaches). Take frame t is cycle frame t mod (n - 1).
    """
    n = len(source)
    cycle = np.arange(len(world)) % (n - 1)
    out = []
    for side, found in intervals.items():
        ball = names.index(BALLS[side])
        own = np.linalg.norm(np.diff(source[:, ball, :2, 3], axis=0), axis=-1)
        step = np.linalg.norm(np.diff(world[:, ball, :2, 3], axis=0), axis=-1)
        for a, b in found:
            frames = [i for i in range(a, b) if max(shortfall[side][i : i + 2]) < 1e-3]
            if frames:
                out.append(float(np.maximum(step[frames] - own[cycle[frames]], 0).sum()))
    return out


def test_baked_steered_walk_keeps_planted_feet_within_a_centimetre(addon, bpy, walk):
    steer = submodule(addon, "blender.steer")
    steering = submodule(addon, "core.steering")
    controller = steer.analysis.build_controller(walk).controller
    names = [b.name for b in walk.data.bones]
    source = evaluated_world(bpy, walk, controller.clip.frames, names)
    keys = steering.parse_keys("0:LEFT,0:LEFT,90:UP,150:RIGHT")
    result = steer.steer_headless(walk, keys, 300)
    action = walk.animation_data.action
    assert action == result.action and action.name == "ACCAD_Walk [steered]"
    first, last = (round(f) for f in action.frame_range)
    assert last - first + 1 == 300
    baked = evaluated_world(bpy, walk, np.arange(first, last + 1), names)
    found = contact_intervals(action, first)
    shortfall = {s: action["mobility_shortfall_" + s] for s in "lr"}
    slides = ball_slides(baked, source, names, found, shortfall)
    print(
        "\n%d plants; ball slide beyond the capture's own up to %.2f mm"
        % (len(slides), 1000 * max(slides))
    )
    assert len(slides) >= 14  # 300 frames of a 37-frame cycle: two plants per cycle
    assert max(slides) < 0.01


def test_a_press_at_frame_f_changes_nothing_before_frame_f_plus_1(addon, walk):
    steady = session_of(addon, walk).run([], 80)
    for key in ("LEFT", "UP", "A"):
        pressed = session_of(addon, walk).run([(40, key)], 80)
        for a, b in zip(steady.frames[:41], pressed.frames[:41]):
            np.testing.assert_array_equal(a.world, b.world)
        moved = [np.abs(a.world - b.world).max() for a, b in zip(steady.frames, pressed.frames)]
        assert moved[41] > 1e-5, key  # from the very next frame on


def test_a_live_key_acts_after_the_frames_planned_and_is_recorded_there(addon, walk):
    """A key pressed live with a lookahead of L acts after frame F + L (F the frame shown),
    and is recorded there: the key script of the recorded presses gives the same frames,
    with or without a lookahead."""

    def session(lookahead):
        return session_of(addon, walk, lookahead=lookahead)

    live = session(12)
    live.advance(40)
    assert live.press("LEFT") and live.press("UP")
    live.advance(40)
    assert live.presses == [(51, "LEFT"), (51, "UP")]
    steady = session(0).run([], 80)
    for lookahead in (12, 0):
        script = session(lookahead).run(live.presses, 80)
        for a, b in zip(live.frames, script.frames):  # bit for bit
            np.testing.assert_array_equal(a.world, b.world)
    moved = [np.abs(a.world - b.world).max() for a, b in zip(steady.frames, live.frames)]
    assert max(moved[:52]) == 0.0 and moved[52] > 1e-5


def test_keys_stay_inside_the_controller_limits(addon, walk):
    session = session_of(addon, walk)
    session.advance()
    accepted = [session.press("LEFT") for _ in range(12)]
    assert accepted == [True] * 9 + [False] * 3  # 90 deg, the limit, in 10 deg steps
    assert session.parameters[1] == pytest.approx(90 * DEG)
    assert "beyond the controller's 90" in session.message
    assert "refused" in session.status()
    assert session.press("RIGHT") and session.message == ""
    for _ in range(20):
        session.press("DOWN")
    lo = -0.9 * session.controller.path_length  # ParameterLimits.stretch_min of the path
    assert lo <= session.parameters[0] < lo + 0.1
    assert "outside the controller's" in session.message


def test_stay_valid_keeps_the_cycle_end_in_the_maps_dark_blue(addon, bpy, walk):
    assert bpy.ops.mobility.coverage_map(kind="PLANAR") == {"FINISHED"}
    session = session_of(addon, walk)
    assert session.region is not None and session.region.valid.any()
    session.advance()
    pressed = 0
    while session.press("LEFT"):
        pressed += 1
    assert "dark blue" in session.message
    closure = session.stream.plan.closure  # a chained cycle is turned back by its own drift
    ends = [
        session.controller.end_placement(p[0], p[1] + closure, 0.0)[:2]
        for p in (session.parameters, session.parameters + [0, 10 * DEG, 0])
    ]
    assert session.region.contains(ends[0]) and not session.region.contains(ends[1])
    free = session_of(addon, walk, stay_valid=False)
    free.advance()
    more = 0
    while free.press("LEFT"):
        more += 1
    print("\nStay Valid stops the turn at %d presses; the limits at %d" % (pressed, more))
    assert pressed < more == 9


def test_overlay_predicts_where_the_foot_in_the_air_lands(addon, walk):
    session = session_of(addon, walk)
    session.run([(0, "LEFT")], 60)
    plan = session.stream.plan
    # run on until a foot in the air aims at its next plant, and note the prediction
    while not any(plan.feet[ch.side].aim_next[session.frames[-1].frame] for ch in plan.chains):
        session.advance()
    predicted = session.overlay().footholds
    planted = len(session.footprints)
    while len(session.footprints) == planted:
        session.advance()
    miss = np.linalg.norm(predicted - session.footprints[-1], axis=-1).min()
    geometry = session.overlay()
    print("\npredicted foothold %.2f mm from the plant" % (1000 * miss))
    assert miss < 0.005
    assert len(geometry.hips) == len(session.frames)
    assert geometry.reach.shape[1:] == (2, 3) and len(geometry.reach) > 10


def test_overlay_draws_footprints_footholds_hips_and_reach(addon, bpy, walk, monkeypatch):
    drawn = []
    gpu, extras, batch = stand_in_gpu(drawn)
    for name, module in (("gpu", gpu), ("gpu_extras", extras), ("gpu_extras.batch", batch)):
        monkeypatch.setitem(sys.modules, name, module)
    path = Path(submodule(addon, "blender.steer").__file__).with_name("overlay.py")
    spec = importlib.util.spec_from_file_location("overlay_under_test", path)
    overlay = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(overlay)
    session = session_of(addon, walk).run([(0, "LEFT")], 50)
    geometry = session.overlay()
    assert len(geometry.footholds) == 1  # one foot in the air at frame 49
    drawing = overlay.SteerOverlay(session.overlay)
    drawing.add()
    assert drawing.handle is not None
    drawing._draw()
    drawing.remove()
    drawing.remove()  # twice is harmless: every exit path removes it
    assert drawing.handle is None
    by_colour = {tuple(u["color"]): (kind, count) for kind, count, u in drawn}
    assert by_colour[overlay.REACH] == ("LINES", 2 * len(geometry.reach))
    assert by_colour[overlay.HIPS] == ("LINE_STRIP", 50)
    assert by_colour[overlay.FOOTPRINT] == ("LINES", 4 * len(geometry.footprints))
    assert by_colour[overlay.FOOTHOLD] == ("LINES", 4)
    assert by_colour[overlay.END] == ("LINES", 4)
    assert all(u["viewportSize"] == (800, 600) and u["lineWidth"] > 0 for _, _, u in drawn)


# --- the modal operator's state machine ---------------------------------------------------


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class Driver:
    """Feeds a job events as Blender's event loop would, with the clock moving."""

    def __init__(self, addon, bpy, obj):
        steer = submodule(addon, "blender.steer")
        self.context, self.clock, self.reports = stand_in_context(bpy), Clock(), []
        self.job = steer.SteerJob(
            obj,
            bpy.context.scene,
            submodule(addon, "core.steering").SteerSettings(),
            clock=self.clock,
        )
        self.job.start(self.context)

    def send(self, e):
        return self.job.step(
            self.context, e, lambda level, text: self.reports.append((level, text))
        )

    def tick(self, seconds=1 / 30):
        self.clock.now += seconds
        return self.send(event("TIMER"))


def scene_data(bpy):
    """Everything steering could touch: objects' and bones' transforms, actions and their keys,
    assignments, markers, custom properties, the frame."""
    out = {"frame": bpy.context.scene.frame_current}
    for obj in bpy.data.objects:
        out[obj.name] = (
            tuple(map(tuple, obj.matrix_world)),
            tuple(obj.location),
            tuple(obj.rotation_euler),
            tuple(obj.rotation_quaternion),
            tuple(obj.scale),
            sorted(obj.keys()),
            obj.animation_data.action.name if obj.animation_data else None,
        )
        for pb in obj.pose.bones if obj.pose else ():
            out[(obj.name, pb.name)] = tuple(
                tuple(getattr(pb, p))
                for p in ("location", "rotation_quaternion", "rotation_euler", "scale")
            )
    for action in bpy.data.actions:
        curves = fcurve_keys(action)
        out["action " + action.name] = (
            curves,
            sorted((m.name, m.frame) for m in action.pose_markers),
            sorted(action.keys()),
        )
    return out


def fcurve_keys(action):
    keys = []
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    co = np.empty(2 * len(fc.keyframe_points))
                    fc.keyframe_points.foreach_get("co", co)
                    keys.append((fc.data_path, fc.array_index, tuple(co)))
    return sorted(keys)


def test_modal_steering_writes_the_pose_and_bakes_the_headless_frames(addon, bpy, walk):
    steer = submodule(addon, "blender.steer")
    drive = Driver(addon, bpy, walk)
    job, context = drive.job, drive.context
    names = list(job.session.controller.clip.skeleton.names)  # the session's bone order
    timer = context.window_manager.timers[0]
    assert timer.interval == pytest.approx(1 / 30) and not timer.removed
    assert "Enter bake" in context.workspace.texts[-1]
    assert len(job.session.frames) == 1  # frame 0 at once
    assert job.overlay is None  # no drawing (nor gpu) without a window
    assert addon.__name__ + ".blender.overlay" not in sys.modules
    for _ in range(10):
        assert drive.tick() == {"RUNNING_MODAL"}
    assert len(job.session.frames) == 11
    # the pose written is the session's frame, as Blender evaluates it (no frame change)
    bpy.context.view_layer.update()
    shown = np.array(walk.matrix_world) @ [np.array(pb.matrix) for pb in walk.pose.bones]
    order = [walk.pose.bones.find(n) for n in names]
    np.testing.assert_allclose(shown[order], job.session.frames[-1].world, atol=1e-5)
    drive.tick(2.0)  # a redraw that took 2 s: clamped, no jump
    assert len(job.session.frames) == 11 + round(steer.MAX_TICK * 30)
    assert drive.send(press("LEFT_ARROW")) == {"RUNNING_MODAL"}
    assert "turn +10 deg" in context.area.headers[-1]
    drive.tick()
    for _ in range(3):  # held: the key repeats
        drive.send(press("LEFT_ARROW", repeat=True))
    assert drive.send(event("LEFT_ARROW", "RELEASE")) == {"RUNNING_MODAL"}
    assert job.session.parameters[1] == pytest.approx(40 * DEG)
    for other in (event("MOUSEMOVE"), press("MIDDLEMOUSE"), press("WHEELUPMOUSE")):
        assert drive.send(other) == {"PASS_THROUGH"}  # the view can be orbited
    for mod in ("ctrl", "shift"):  # Ctrl+A, Shift+A stay Blender's
        assert drive.send(event("A", "PRESS", **{mod: True})) == {"PASS_THROUGH"}
    drive.send(press("SPACE"))
    paused = len(job.session.frames)
    for _ in range(5):
        drive.tick()
    assert len(job.session.frames) == paused and "paused" in context.area.headers[-1]
    drive.send(press("SPACE"))
    drive.tick(0.5)  # the pause's time does not catch up: one clamped tick at most
    assert len(job.session.frames) == paused + 3
    drive.send(press("UP_ARROW"))
    drive.send(press("D"))
    for _ in range(40):
        drive.tick()
    frames = len(job.session.frames)
    assert drive.send(press("RET")) == {"FINISHED"}
    assert timer.removed and context.area.headers[-1] is None
    assert context.workspace.texts[-1] is None
    action = walk.animation_data.action
    assert action.name == "ACCAD_Walk [steered]"
    assert drive.reports[-1][1].startswith("Baked 'ACCAD_Walk [steered]': %d frames" % frames)
    first = round(action.frame_range[0])
    modal = evaluated_world(bpy, walk, np.arange(first, first + frames), names)
    # the headless twin, fed the presses the modal run recorded
    presses = job.session.presses
    assert [k for _, k in presses] == ["LEFT"] * 4 + ["UP", "D"]
    assert action["mobility_keys"] == ",".join("%d:%s" % p for p in presses)
    twin = steer.steer_headless(walk, presses, frames).action
    assert twin.name == "ACCAD_Walk [steered]"
    headless = evaluated_world(bpy, walk, np.arange(first, first + frames), names)
    np.testing.assert_allclose(modal, headless, atol=1e-6)
    np.testing.assert_allclose(np.array([f.world for f in job.session.frames]), headless, atol=1e-4)


def test_escape_leaves_the_scene_data_exactly_as_before(addon, bpy, walk):
    before = scene_data(bpy)
    drive = Driver(addon, bpy, walk)
    for key in ("LEFT_ARROW", "UP_ARROW", "A"):
        drive.send(press(key))
        for _ in range(15):
            drive.tick()
    assert scene_data(bpy) != before  # the pose did move
    assert drive.send(press("ESC")) == {"CANCELLED"}
    assert drive.reports[-1] == ({"INFO"}, "Steering cancelled; nothing was changed")
    assert scene_data(bpy) == before
    assert drive.context.window_manager.timers[0].removed
    assert drive.context.area.headers[-1] is None and drive.context.workspace.texts[-1] is None


def test_a_failure_mid_steering_restores_the_pose_and_removes_the_handlers(
    addon, bpy, walk, monkeypatch
):
    before = scene_data(bpy)
    drive = Driver(addon, bpy, walk)
    drive.tick()

    def broken(count=1):
        raise ValueError("the stream broke")

    monkeypatch.setattr(drive.job.session, "advance", broken)
    assert drive.tick() == {"CANCELLED"}
    assert drive.reports == [({"ERROR"}, "Steering failed: ValueError: the stream broke")]
    assert scene_data(bpy) == before and drive.context.window_manager.timers[0].removed


def test_an_armature_gone_by_undo_or_delete_ends_steering_cleanly(addon, bpy, walk):
    drive = Driver(addon, bpy, walk)
    drive.tick()
    walk.name = "renamed"  # the held name no longer finds it, as after an undo or a delete
    assert drive.tick() == {"CANCELLED"}
    assert "is gone" in drive.reports[-1][1]
    assert drive.context.window_manager.timers[0].removed


def test_steer_without_a_window_points_to_the_cli(addon, bpy, walk):
    assert bpy.app.background  # no window: Blender runs execute, even for INVOKE_DEFAULT
    for mode in ("INVOKE_DEFAULT", "EXEC_DEFAULT"):
        with pytest.raises(RuntimeError, match=r"interactive.*mobility_cli\.py steer"):
            bpy.ops.mobility.steer(mode)


@pytest.mark.blender
def test_cli_steer_bakes_the_key_script(tmp_path):
    out, report = tmp_path / "steered.blend", tmp_path / "steer.json"
    args = ["--blend", str(SAMPLES / "accad_walk.blend"), "--frames", "200"]
    keys = ["--keys", "0:LEFT,0:LEFT,90:UP,150:RIGHT", "--save", str(out), "--json", str(report)]
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "steer", *args, *keys],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(report.read_text())
    assert data["action"] == "ACCAD_Walk [steered]" and data["frames"] == 200
    assert data["keys"] == "0:LEFT,0:LEFT,90:UP,150:RIGHT" and out.exists()
    bad = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "steer", *args]
        + ["--keys", "0:SPACE"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 1 and "unknown key 'SPACE'" in bad.stderr


@pytest.mark.blender
def test_cli_steer_lists_every_refused_key_with_its_frame_and_reason(tmp_path):
    """(issue 25, item 3) Turn Step 10 degrees within the controller's 90: of eleven Lefts at
    frame 0 the last two are refused, and so is the 13th Down at frame 60, which would shorten the
    stride past -90 % of the path; each is printed on its own line and kept in the JSON."""
    report = tmp_path / "steer.json"
    keys = ",".join(["0:LEFT"] * 11 + ["60:RIGHT"] + ["60:DOWN"] * 13)
    args = ["--blend", str(SAMPLES / "accad_walk.blend"), "--frames", "100", "--keys", keys]
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "steer", *args]
        + ["--json", str(report)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode in (0, 3), proc.stderr  # 3: baked, with legs short of their targets
    refused = [line for line in proc.stdout.splitlines() if line.startswith("refused ")]
    turn = "refused LEFT at frame 0: turn +100 deg is beyond the controller's 90"
    assert refused[:2] == [turn, turn]
    assert len(refused) == 3 and refused[2].startswith("refused DOWN at frame 60: stride -1.")
    assert "3 keys refused" in proc.stdout
    data = json.loads(report.read_text())
    assert [(r["frame"], r["key"]) for r in data["refused"]] == [
        (0, "LEFT"),
        (0, "LEFT"),
        (60, "DOWN"),
    ]
