"""Lean into turns (#12): on Blender's evaluated pose the trunk banks into a curved path by the
angle a walker needs at that speed and radius, measured independently from the baked path; the
planted feet hold; lean 0 is the capture's motion; a straight walk does not lean; bad values
change nothing."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import (
    ROOT,
    SAMPLES,
    assert_unchanged,
    chain_measures,
    contact_intervals,
    core,
    face_values,
    pose_of,
    source_snapshot,
    submodule,
    support_drift,
)

DEG = np.pi / 180
G = 9.81


def test_lateral_acceleration_is_v_squared_over_r_on_a_swaying_circle():
    lean = core("lean")
    fps, frames, radius, speed = 30.0, 40, 1.7, 1.1  # a 40-frame cycle on a 1.7 m circle
    t = np.arange(-frames, 2 * frames + 1) / fps
    angle = speed / radius * t
    sway = 0.03 * np.sin(2 * np.pi * t * fps / frames * 2)  # two steps per cycle
    xy = (radius + sway)[:, None] * np.stack([np.sin(angle), 1 - np.cos(angle)], -1)
    here = xy[frames : 2 * frames + 1]
    accel, direction = lean.lateral_acceleration(
        xy[: frames + 1], here, xy[2 * frames :], frames / fps
    )
    # one cycle apart the sway is in the same phase: the circle through the three points has
    # the swayed radius, and v omega = omega^2 r on it (left curve: positive)
    omega = speed / radius
    np.testing.assert_allclose(accel, omega**2 * (radius + sway[frames : 2 * frames + 1]))
    tangent = np.stack([np.cos(angle), np.sin(angle)], -1)[frames : 2 * frames + 1]
    np.testing.assert_allclose(np.cross(direction, tangent), 0.0, atol=1e-9)
    # the figure: 4 deg at 1.1 m/s on a 1.7 m radius
    assert np.degrees(np.arctan(accel.mean() / G)) == pytest.approx(4.15, abs=0.01)


@pytest.mark.parametrize("value", [float("nan"), -0.1, 2.5])
def test_bad_lean_is_refused_by_the_core(value):
    with pytest.raises(core("clip").MobilityError, match="lean"):
        core("lean").check_lean(value)


def _steps(bpy, **kw):
    assert bpy.ops.mobility.generate_steps(**kw) == {"FINISHED"}
    action = bpy.context.active_object.animation_data.action
    first, last = (round(f) for f in action.frame_range)
    return action, np.arange(first, last + 1)


def _trunk_roll(world, names, centre):
    """Per frame, the trunk's (hips to head) tilt toward the centre of the circle about the
    travel direction (the circle's tangent at the hips), degrees; + = into the turn."""
    hips, head = world[:, names.index("Hips"), :3, 3], world[:, names.index("Head"), :3, 3]
    trunk = head - hips
    inward = centre - hips[:, :2]
    inward /= np.linalg.norm(inward, axis=-1, keepdims=True)
    return np.degrees(np.arctan2(np.sum(trunk[:, :2] * inward, -1), trunk[:, 2]))


def _circle(points):
    """Least-squares circle through floor points (F, 2): centre, radius."""
    a = np.column_stack([points, np.ones(len(points))])
    d, e, f = np.linalg.lstsq(a, -(points**2).sum(axis=1), rcond=None)[0]
    centre = -np.array([d, e]) / 2
    return centre, np.sqrt(centre @ centre - f)


def test_eight_turning_cycles_lean_into_the_turn_with_the_feet_planted(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    names = [b.name for b in obj.data.bones]
    runs = {}
    for lean in (0.0, 1.0):
        action, frames = _steps(bpy, count=8, turn=45 * DEG, lean=lean)
        runs[lean] = chain_measures(bpy, addon, obj, action, frames)
    slide, twist, pop, chain, controller = runs[1.0]
    # the expected angle from the baked path alone: its hips at the joins lie on a circle;
    # the speed along it and the turn rate give v omega
    hips = chain[:, names.index("Hips"), :2, 3]
    n = controller.frame_count
    expected, per_cycle, speed, radius = _expected_lean(hips, n, controller.clip.fps)
    centre, _ = _circle(hips)
    lean = _trunk_roll(chain, names, centre) - _trunk_roll(runs[0.0][3], names, centre)
    print(
        "\nlean: %.2f m/s on %.2f m, expected %.2f deg, trunk %.2f..%.2f deg; slide %.2f mm "
        "(lean 0: %.2f mm), twist %.2f deg (lean 0: %.2f deg), pop margin %.2f deg"
        % (
            speed,
            radius,
            expected,
            lean.min(),
            lean.max(),
            1000 * slide,
            1000 * runs[0.0][0],
            np.degrees(twist),
            np.degrees(runs[0.0][1]),
            np.degrees(pop),
        )
    )
    assert per_cycle == pytest.approx(45 * DEG, abs=0.5 * DEG)
    assert 3.5 < expected < 5.0  # about 1.1 m/s on a 1.7 m circle
    assert np.abs(lean - expected).max() < 1.0  # every frame, degrees
    # the feet hold as well as without the lean (helpers.foot_slide), within a millimetre;
    # the twist (the yaw of the foot-to-toe line) is the planted feet pivoting on the ball as
    # the body turns 45 deg a cycle over them (issue 24): the lean adds none of it
    assert slide < 1e-3 and twist < runs[0.0][1] + 2 * DEG and pop < 1 * DEG
    hips_shift = np.linalg.norm(hips - runs[0.0][3][:, names.index("Hips"), :2, 3], axis=-1)
    assert hips_shift.max() > 0.03  # the body did move: about 0.9 m sin(4 deg)


def _expected_lean(hips, n, fps):
    """lean * atan(v omega / g) of a baked circle, from its hips at the cycle joins (the same
    phase of every cycle): (expected degrees, turn per cycle rad, speed m/s, radius m)."""
    chords = np.diff(hips[:: n - 1], axis=0)
    heading = np.unwrap(np.arctan2(chords[:, 1], chords[:, 0]))
    per_cycle = np.diff(heading).mean()
    cycle_time = (n - 1) / fps
    radius = np.linalg.norm(chords, axis=1).mean() / (2 * np.sin(per_cycle / 2))
    speed, rate = radius * per_cycle / cycle_time, per_cycle / cycle_time
    return np.degrees(np.arctan(speed * rate / G)), per_cycle, speed, radius


def test_steering_leans_into_the_turn_it_is_steered_into(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    steer, steering = submodule(addon, "blender.steer"), submodule(addon, "core.steering")
    stream = submodule(addon, "core.stream")
    names = [b.name for b in obj.data.bones]
    n = steer.analysis.build_controller(obj).controller.frame_count
    keys = steering.parse_keys("40:LEFT,40:LEFT,40:LEFT")  # 30 deg per cycle from frame 41
    runs = {}
    for lean in (0.0, 1.0):
        result = steer.steer_headless(
            obj, keys, 10 * (n - 1) + 1, chain=stream.ChainSettings(lean=lean)
        )
        frames = np.arange(*(round(f) for f in result.action.frame_range))
        runs[lean] = chain_measures(
            bpy, addon, obj, result.action, np.append(frames, frames[-1] + 1)
        )
    slide, twist, _, chain, controller = runs[1.0]
    # before the press both walk straight alike: the lean only sees the turn once it is steered
    np.testing.assert_allclose(chain[:41], runs[0.0][3][:41], atol=1e-6)
    steady = slice(4 * (n - 1), None)  # past the parameter ease and one whole turning cycle
    hips = chain[steady, names.index("Hips"), :2, 3]
    expected, per_cycle, speed, radius = _expected_lean(hips, n, controller.clip.fps)
    centre, _ = _circle(hips)
    lean = _trunk_roll(chain[steady], names, centre) - _trunk_roll(
        runs[0.0][3][steady], names, centre
    )
    print(
        "\nsteered: %.2f m/s on %.2f m, expected %.2f deg, trunk %.2f..%.2f deg; slide %.2f mm"
        % (speed, radius, expected, lean.min(), lean.max(), 1000 * slide)
    )
    assert per_cycle == pytest.approx(30 * DEG, abs=0.5 * DEG)
    assert np.abs(lean - expected).max() < 1.0
    # the planted feet pivot on the ball (issue 24) as much with the lean as without it
    assert slide < 1e-3 and twist < runs[0.0][1] + 2 * DEG


def test_a_straight_walk_does_not_lean(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    poses = []
    for lean in (0.0, 2.0):
        action, frames = _steps(bpy, count=4, lean=lean)
        poses.append(pose_of(bpy, obj, action, frames))
    shift = np.abs(poses[1][..., :3, 3] - poses[0][..., :3, 3]).max()
    print("\nstraight walk, lean 2: every bone within %.2f mm of lean 0" % (1000 * shift))
    assert shift < 2e-3


def test_a_deformed_cycle_leans_with_the_feet_planted_and_lean_0_is_the_capture(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    names = [b.name for b in obj.data.bones]
    results = {}
    for lean in (None, 0.0, 1e-6, 1.0):
        kw = {} if lean is None else {"lean": lean}
        assert bpy.ops.mobility.deform_clip(turn=45 * DEG, **kw) == {"FINISHED"}
        result = obj.animation_data.action
        first, last = (round(f) for f in result.frame_range)
        frames = np.arange(first, last + 1)
        out = pose_of(bpy, obj, result, frames)
        src = pose_of(bpy, obj, source, frames)
        reach = {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
        drift = support_drift(src, out, names, contact_intervals(result, first), reach)
        results[lean] = (out, drift, result["mobility_parameters"]["lean"])
    # lean 0 (given or not) is the result from before the lean; a tiny lean is next to it
    np.testing.assert_array_equal(results[0.0][0], results[None][0])
    assert np.abs(results[1e-6][0] - results[0.0][0]).max() < 1e-5
    leaned, drift, stored = results[1.0]
    assert stored == 1.0
    assert np.abs(leaned - results[0.0][0]).max() > 0.03
    print("\ndeformed cycle support drift: lean 0 %.2f mm, lean 1 %.2f mm" % (
        1000 * results[0.0][1], 1000 * drift))  # fmt: skip
    assert drift < 1e-3
    assert len([a for a in bpy.data.actions if a.name.endswith("[deformed]")]) == 1
    assert_unchanged(before, source)


def test_the_maps_measure_the_leaned_deformations(addon, sample, bpy, tmp_path):
    """The planar map with a lean: the quality model's legs are the banked bake's (the same IK
    shortfalls as Controller.pose), its settings record the lean, and a dark-blue cell of it
    baked with that lean has no IK shortfall and planted feet on Blender's pose."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    quality = submodule(addon, "core.quality")
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    length = controller.path_length
    grid = np.meshgrid(np.linspace(-0.5, 0.8, 6) * length, np.radians(np.linspace(-80, 80, 9)))
    stretch, turn = (g.ravel() for g in grid)
    legs = (
        submodule(addon, "core.sampling")
        .QualityModel(controller, quality.QualitySettings(lean=1.5))
        .solve(stretch, turn, 0.0 * turn)
    )
    baked = controller.pose(stretch, turn, 0.0, lean=1.5)
    np.testing.assert_allclose(legs.shortfall, baked.shortfall, atol=1e-9)
    unleaned = controller.pose(stretch, turn, 0.0)
    assert np.abs(baked.shortfall - unleaned.shortfall).max() > 1e-3  # the lean does matter

    assert bpy.ops.mobility.coverage_map(kind="PLANAR", lean=1.0, directory=str(tmp_path)) == {
        "FINISHED"
    }
    meta = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert meta["settings"]["lean"] == 1.0
    mesh = bpy.data.objects["%s Map Planar" % obj.mobility.analysis.clip_name].data
    dark = np.flatnonzero(face_values(mesh, "class") == 0)
    assert dark.size > 0
    names = [b.name for b in obj.data.bones]
    source = obj.animation_data.action
    for f in dark[:: max(1, dark.size // 2)][:2]:
        params = {k: float(face_values(mesh, k)[f]) for k in ("stretch", "turn", "orientation")}
        assert bpy.ops.mobility.deform_clip(lean=1.0, **params) == {"FINISHED"}
        result = obj.animation_data.action
        first, last = (round(v) for v in result.frame_range)
        frames = np.arange(first, last + 1)
        shortfall = {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
        assert max(v.max() for v in shortfall.values()) < 1e-3, params
        out = pose_of(bpy, obj, result, frames)
        src = pose_of(bpy, obj, source, frames)
        drift = support_drift(src, out, names, contact_intervals(result, first), shortfall)
        assert drift < 1e-3, (params, drift)


def test_a_bad_lean_changes_nothing(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    deform = submodule(addon, "blender.deform")
    steps = submodule(addon, "blender.steps")
    stream = submodule(addon, "core.stream")
    clip_error = submodule(addon, "core.clip").MobilityError
    actions = set(bpy.data.actions)
    with pytest.raises(clip_error, match="lean must be a finite number"):
        deform.deform_object(obj, deform.DeformSettings(turn=0.5, lean=float("nan")))
    with pytest.raises(clip_error, match="lean 3 is outside 0 to 2"):
        steps.generate_steps(obj, [(0.0, 0.5, 0.0)] * 2, stream.ChainSettings(lean=3.0))
    assert set(bpy.data.actions) == actions
    assert obj.animation_data.action == source
    assert_unchanged(before, source)


@pytest.mark.blender
@pytest.mark.parametrize("value, message", [("nan", "finite"), ("2.5", "outside 0 to 2")])
def test_cli_refuses_a_bad_lean(tmp_path, value, message):
    saved = tmp_path / "out.blend"
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "steps"]
        + ["--blend", str(SAMPLES / "accad_walk.blend"), "--count", "2", "--turn", "30"]
        + ["--lean", value, "--save", str(saved)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode != 0
    assert run.stderr.strip().splitlines()[-1].startswith("mobility: error: lean")
    assert message in run.stderr
    assert not saved.exists()


@pytest.mark.blender
def test_cli_deform_with_lean(tmp_path):
    report = tmp_path / "deform.json"
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mobility_cli.py"), "deform"]
        + ["--blend", str(SAMPLES / "accad_walk.blend"), "--turn", "40", "--lean", "1.5"]
        + ["--json", str(report)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert json.loads(report.read_text())["parameters"]["lean"] == 1.5
