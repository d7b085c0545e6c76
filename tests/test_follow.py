"""Follow Curve on Blender's evaluated pose: a curve within the walk's dark-blue bound is walked
on it; a sharper hairpin is reported where the walk departs; bad input changes nothing."""

import json

import numpy as np
import pytest
from helpers import (
    HAIRPIN_MIDDLE,
    assert_unchanged,
    chain_measures,
    evaluated_world,
    hairpin,
    hairpin_gap,
    run_cli,
    sequential_follow,
    source_snapshot,
    submodule,
)

K = 0.5523  # Bezier handle length of a quarter circle, per unit radius
RADIUS = 3.0


def start_frame(addon, obj):
    return submodule(addon, "blender.analysis").build_controller(obj).controller


def curve_object(bpy, name, start, points, handles=None):
    """A curve object with one spline through start-frame points (x right, y forward): a poly
    spline, or a Bezier one with (left, right) handles per point."""
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"

    def world(xy):
        return tuple((start @ np.array([xy[0], xy[1], 0.0, 1.0]))[:3])

    if handles is None:
        spline = data.splines.new("POLY")
        spline.points.add(len(points) - 1)
        for p, xy in zip(spline.points, points):
            p.co = (*world(xy), 1.0)
    else:
        spline = data.splines.new("BEZIER")
        spline.bezier_points.add(len(points) - 1)
        spline.resolution_u = 24
        for p, xy, (left, right) in zip(spline.bezier_points, points, handles):
            p.handle_left_type = p.handle_right_type = "FREE"
            p.co, p.handle_left, p.handle_right = world(xy), world(left), world(right)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def s_curve(bpy, start, name="S"):
    """Two quarter circles of 3 m radius as a Bezier: left about (-3, 0), then right about
    (-3, 6), from the character heading +y to (-6, 6)."""
    k = K * RADIUS
    points = [(0.0, 0.0), (-3.0, 3.0), (-6.0, 6.0)]
    handles = [
        ((0.0, -k), (0.0, k)),
        ((-3.0 + k, 3.0), (-3.0 - k, 3.0)),
        ((-6.0, 6.0 - k), (-6.0, 6.0 + k)),
    ]
    return curve_object(bpy, name, start, points, handles)


def s_curve_gap(xy):
    """Distance of floor points (F, 2) from the S-curve's two circles, from their geometry."""
    out = np.full(len(xy), np.inf)
    for centre, lo, hi in (((-3.0, 0.0), 0.0, 90.0), ((-3.0, 6.0), -180.0, -90.0)):
        d = xy - centre
        angle = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        inside = (angle >= lo) & (angle <= hi)
        ends = [
            np.array(centre) + RADIUS * np.array([np.cos(a), np.sin(a)])
            for a in np.radians((lo, hi))
        ]
        gap = np.where(
            inside,
            np.abs(np.hypot(d[:, 0], d[:, 1]) - RADIUS),
            np.minimum(*(np.hypot(*(xy - e).T) for e in ends)),
        )
        out = np.minimum(out, gap)
    return out


def hips_path(bpy, obj, start, frames):
    """The hips' world position on Blender's pose, on the floor, in the clip's start frame."""
    hips = evaluated_world(bpy, obj, frames, [obj.mobility.bone_map.hips])[:, 0, :, 3]
    return (np.linalg.inv(start) @ hips.T).T[:, :2]


def dark_blue(addon, controller, schedule):
    """Whether every cycle's parameters are fully valid by the quality model (the chained
    cycle's turn carries the capture's heading closure)."""
    stream = submodule(addon, "core.stream")
    closure = stream.CyclePlan.of(controller, stream.ChainSettings()).closure
    params = np.array(schedule)
    classes = (
        submodule(addon, "core.sampling")
        .QualityModel(controller)
        .evaluate(params[:, 0], params[:, 1] + closure, params[:, 2])
        .classes
    )
    return classes == submodule(addon, "core.quality").VALID


def test_a_3m_s_curve_is_walked_within_5cm_on_average(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    controller = start_frame(addon, obj)
    start = controller.first_ground  # drawn from the character's feet on frame 1
    s_curve(bpy, start)
    for _ in range(2):  # running it again replaces the result
        assert bpy.ops.mobility.follow_curve(curve="S") == {"FINISHED"}
    assert [a.name for a in bpy.data.actions if "[follow]" in a.name] == ["ACCAD_Walk [follow]"]
    action = obj.animation_data.action
    assert action.name == "ACCAD_Walk [follow]"
    assert_unchanged(before, source)
    schedule = [list(p) for p in action["mobility_schedule"]]
    assert 6 <= len(schedule) <= 9  # 9.4 m of curve at about 1.3 m a cycle
    assert dark_blue(addon, controller, schedule).all()
    first, last = (round(f) for f in action.frame_range)
    frames = np.arange(first, last + 1)
    assert first == 1
    path = hips_path(bpy, obj, start, frames)
    whole = s_curve_gap(path)
    print("\nS from the feet: %.1f cm on average, %.1f cm at worst" % (
        100 * whole.mean(), 100 * whole.max()))  # fmt: skip
    assert whole.mean() < 0.06, "%.1f cm off the curve on average" % (100 * whole.mean())
    gap = s_curve_gap(path[controller.frame_count - 1 :])  # after the first cycle's approach
    assert gap.mean() < 0.05, "%.1f cm off the curve on average" % (100 * gap.mean())
    assert gap.max() < 0.15, "%.1f cm off the curve at worst" % (100 * gap.max())
    assert np.hypot(*(path[-1] - (-6.0, 6.0))) < 0.15  # it walks to the curve's end
    slide, *_ = chain_measures(bpy, addon, obj, action, frames)
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)
    follow = obj.mobility.follow
    assert len(follow.departures) == 0 and follow.last_curve == "S"
    assert 1.0 < follow.sharpest_radius < RADIUS  # the bound allows this curve


def test_a_hairpin_departure_is_reported_where_it_happens(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = start_frame(addon, obj)
    start = controller.trajectory.matrices()[0]
    curve_object(bpy, "Hairpin", start, hairpin())
    assert bpy.ops.mobility.follow_curve(curve="Hairpin") == {"FINISHED"}
    action = obj.animation_data.action
    assert dark_blue(addon, controller, [list(p) for p in action["mobility_schedule"]]).all()
    follow = obj.mobility.follow
    assert follow.sharpest_radius > 0.5  # the hairpin is sharper than the bound
    assert len(follow.departures) >= 1
    worst = max(follow.departures, key=lambda d: d.distance)
    assert abs(worst.at - HAIRPIN_MIDDLE) < controller.path_length  # within a stride
    # its size is the hips' own on Blender's pose, away from the curve's geometry
    first, last = (round(f) for f in action.frame_range)
    path = hips_path(bpy, obj, start, np.arange(first, last + 1))
    measured = max(hairpin_gap(xy) for xy in path)
    assert worst.distance == pytest.approx(measured, abs=0.02)
    stored = action["mobility_follow"]["departures"]
    assert max(d["distance_m"] for d in stored) == pytest.approx(worst.distance)
    slide, *_ = chain_measures(bpy, addon, obj, action, np.arange(first, last + 1))
    assert slide < 0.01, "a planted ball slides %.1f mm" % (1000 * slide)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (None, "No curve to follow"),
        ("missing", "No curve object named 'Missing'"),
        ("empty", "'Marker' is not a curve \\(it is a empty object\\)"),
        ("one point", "fewer than two distinct points"),
    ],
)
def test_bad_curves_are_refused_and_change_nothing(addon, sample, bpy, make, message):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    start = start_frame(addon, obj).trajectory.matrices()[0]
    name = {None: "", "missing": "Missing", "empty": "Marker"}.get(make, "Bad")
    if make == "empty":
        bpy.context.scene.collection.objects.link(bpy.data.objects.new("Marker", None))
    elif make == "one point":
        curve_object(bpy, name, start, [(0.0, 0.0)])
    actions = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.mobility.follow_curve(curve=name)
    assert len(bpy.data.actions) == actions and obj.animation_data.action == source
    assert_unchanged(before, source)
    assert obj.mobility.follow.sharpest_radius == 0.0


def test_cli_follow_writes_json_and_saves(addon, sample, bpy, tmp_path):
    obj = sample("accad_walk.blend")
    start = start_frame(addon, obj).trajectory.matrices()[0]
    s_curve(bpy, start, "Path")
    blend = tmp_path / "with_curve.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out, saved = tmp_path / "follow.json", tmp_path / "followed.blend"
    proc = run_cli(
        "follow", "--blend", str(blend), "--curve", "Path", "--json", str(out), "--save", str(saved)
    )
    assert proc.returncode == 0, proc.stderr
    assert "radius in dark blue" in proc.stdout
    data = json.loads(out.read_text())
    assert data["action"] == "ACCAD_Walk [follow]" and data["curve"] == "Path"
    assert 6 <= len(data["cycles"]) <= 9 and data["departures"] == []
    assert data["max_gap_m"] < 0.15 and data["planning_s"] > 0
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    assert "ACCAD_Walk [follow]" in bpy.data.actions
    proc = run_cli("follow", "--blend", str(blend), "--curve", "Nope")
    assert proc.returncode != 0
    assert "mobility: error: no curve object named 'Nope'" in proc.stderr


def s_points(points=200):
    """The S of ``s_curve`` as start-frame points (P, 2), its two circles sampled."""
    a = np.linspace(0.0, np.pi / 2, points // 2)
    left = np.stack([RADIUS * np.cos(a) - RADIUS, RADIUS * np.sin(a)], -1)
    right = np.stack([-RADIUS - RADIUS * np.sin(a[1:]), 6.0 - RADIUS * np.cos(a[1:])], -1)
    return np.concatenate([left, right])


def test_the_optimistic_walk_is_the_walk_checked_cycle_by_cycle(addon, sample):
    """On the real walk's dark-blue steps: the S (its first cycle not dark blue), a sharp
    corner that departs, and the S at a shorter lookahead give the same walk as checking
    every cycle before the next."""
    controller = start_frame(addon, sample("accad_walk.blend"))
    steps = submodule(addon, "core.stepsets").step_set(controller)
    follow = submodule(addon, "core.follow")
    corner = np.array([[0.0, 0.0], [0.0, 4.0], [-4.0, 4.0]])
    departed = 0
    for points, lookahead in ((s_points(), None), (corner, None), (s_points(), 1.0)):
        result = follow.follow_path(points, steps, lookahead=lookahead)
        schedule, placements, reached = sequential_follow(follow, points, steps, lookahead)
        np.testing.assert_allclose(np.array(result.schedule), schedule, rtol=0, atol=1e-9)
        np.testing.assert_allclose(result.placements, placements, rtol=0, atol=1e-9)
        assert result.reached == pytest.approx(reached, abs=1e-9)
        assert dark_blue(addon, controller, result.schedule).all()
        departed += len(result.departures)
    assert departed >= 1  # the corner is sharper than dark blue walks


def test_solving_without_a_guess_finds_the_inverse_solution(addon, sample):
    """Newton from the nearest dark-blue sample lands on the parameters Newton from the
    controller's own inverse finds, around the dark-blue moves and beyond their reach."""
    controller = start_frame(addon, sample("accad_walk.blend"))
    steps = submodule(addon, "core.stepsets").step_set(controller)
    closure = submodule(addon, "core.stream").heading_closure(controller)
    limits = submodule(addon, "core.deform").ParameterLimits()
    rng = np.random.default_rng(3)
    near = steps.moves + rng.normal(0.0, [0.1, 0.1, 0.1], steps.moves.shape)
    far = steps.moves * [1.0, 3.0, 1.0]  # three strides ahead: out of reach
    solved = 0
    for target in np.concatenate([near, far[::10]]):
        inverse = controller.solve_placement(target, limits)
        got = steps.solve(target)
        if not inverse.reachable:
            assert got is None
            continue
        guess = [float(inverse.stretch), float(inverse.turn) - closure, inverse.orientation]
        expected = steps.solve(target, np.array(guess, dtype=float))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8)
        solved += 1
    assert solved >= len(near) // 2


def test_a_clip_s_dark_blue_steps_are_found_once_until_the_clip_changes(addon, sample, bpy):
    """A second step set of the same clip reuses the dark-blue samples found for the first
    (the same ones as a fresh search), and an edited key makes a new search."""
    stepsets = submodule(addon, "core.stepsets")
    obj = sample("accad_walk.blend")
    first = stepsets.step_set(start_frame(addon, obj))
    stepsets._FOUND.clear()
    fresh = stepsets.step_set(start_frame(addon, obj))
    found = len(stepsets._FOUND)
    again = stepsets.step_set(start_frame(addon, obj))
    assert len(stepsets._FOUND) == found  # nothing searched again
    np.testing.assert_array_equal(again.params, fresh.params)
    np.testing.assert_array_equal(first.params, fresh.params)
    np.testing.assert_array_equal(again.moves, fresh.moves)
    # the hips keyed 5 cm off on every frame: another clip, searched anew
    data = obj.animation_data
    hips = next(
        fc
        for fc in submodule(addon, "blender.compat").fcurves(data.action, data.action_slot)
        if fc.data_path == 'pose.bones["Hips"].location'
    )
    for key in hips.keyframe_points:
        key.co.y -= 0.05
    hips.update()
    stepsets.step_set(start_frame(addon, obj))
    assert len(stepsets._FOUND) == found + 1
