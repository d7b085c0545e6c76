"""Chained cycles baked into one action, checked on Blender's evaluated pose: straight walks,
circles, a mid-stream change; feet planted across joins and no pose pops."""

import numpy as np
import pytest
from helpers import chain_measures, planted_heading_beyond

DEG = np.pi / 180


def generate(bpy, **kw):
    assert bpy.ops.mobility.generate_steps(**kw) == {"FINISHED"}
    action = bpy.context.active_object.animation_data.action
    first, last = (round(f) for f in action.frame_range)
    return action, np.arange(first, last + 1)


def test_eight_straight_cycles(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    action, frames = generate(bpy, count=8)
    assert action.name == "ACCAD_Walk [steps]" and action["mobility_source_action"] == source
    slide, twist, pop, chain, controller = chain_measures(bpy, addon, obj, action, frames)
    n = controller.frame_count
    assert len(frames) == 8 * (n - 1) + 1
    print(
        "\nstraight: slide %.2f mm, twist %.2f deg, pop margin %.2f deg"
        % (1000 * slide, np.degrees(twist), np.degrees(pop))
    )
    assert slide < 0.01 and twist < 2 * DEG
    assert pop < 1 * DEG
    hips = chain[:, [b.name for b in obj.data.bones].index("Hips"), :2, 3]
    direction = hips[-1] - hips[0]
    across = np.cross(np.append(direction / np.linalg.norm(direction), 0), [0, 0, 1])[:2]
    assert np.abs((hips - hips[0]) @ across).max() < 0.1  # straight: sway only
    assert np.linalg.norm(direction) == pytest.approx(8 * controller.path_length, rel=0.02)


def test_constant_turn_traces_a_circle(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    action, frames = generate(bpy, count=8, turn=45 * DEG)
    slide, twist, pop, chain, controller = chain_measures(bpy, addon, obj, action, frames)
    ground = chain[:, [b.name for b in obj.data.bones].index("Hips"), :2, 3]
    # least-squares circle: x^2 + y^2 + D x + E y + F = 0
    a = np.column_stack([ground, np.ones(len(ground))])
    d, e, f = np.linalg.lstsq(a, -(ground**2).sum(axis=1), rcond=None)[0]
    centre = -np.array([d, e]) / 2
    radius = np.sqrt(centre @ centre - f)
    error = np.abs(np.linalg.norm(ground - centre, axis=1) - radius).max() / radius
    print(
        "\ncircle: radius %.3f m (path/turn %.3f), error %.1f %%, slide %.2f mm, twist %.2f deg"
        % (
            radius,
            controller.path_length / (45 * DEG),
            100 * error,
            1000 * slide,
            np.degrees(twist),
        )
    )
    assert error < 0.03
    assert radius == pytest.approx(controller.path_length / (45 * DEG), rel=0.05)
    # the planted feet pivot on the ball as the body turns over them (issue 24): the ball holds,
    # nothing snaps at a join, and the foot keeps pointing as the capture's does
    assert slide < 0.01 and pop < 1 * DEG
    assert planted_heading_beyond(bpy, addon, obj, action, frames) < 5 * DEG


def test_turn_from_cycle_three_on(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    for k in range(8):
        cycle = obj.mobility.cycles.add()
        cycle.turn = 30 * DEG if k >= 2 else 0.0
    action, frames = generate(bpy, use_cycle_list=True)
    assert action["mobility_schedule"][2][1] == pytest.approx(30 * DEG)
    slide, twist, pop, _, _ = chain_measures(bpy, addon, obj, action, frames)
    print(
        "\nchange at cycle 3: slide %.2f mm, twist %.2f deg, pop margin %.2f deg"
        % (1000 * slide, np.degrees(twist), np.degrees(pop))
    )
    assert slide < 0.01 and pop < 1 * DEG  # the feet pivot as the body turns (issue 24)
    assert planted_heading_beyond(bpy, addon, obj, action, frames) < 5 * DEG


def test_single_step_chains(addon, sample, bpy):
    obj = sample("accad_sidestep_left.blend")
    bpy.ops.mobility.analyze_clip()
    assert obj.mobility.analysis.kind == "STEP"
    action, frames = generate(bpy, count=3)
    slide, _, pop, chain, controller = chain_measures(bpy, addon, obj, action, frames)
    # the heading drift turned out turns the body over the final rest's plants: they pivot
    assert slide < 0.01 and pop < 1 * DEG
    assert planted_heading_beyond(bpy, addon, obj, action, frames) < 5 * DEG
    # three side steps to the left: about three times the single step's travel
    hips = [b.name for b in obj.data.bones].index("Hips")
    travel = np.linalg.norm(chain[-1, hips, :2, 3] - chain[0, hips, :2, 3])
    single = np.linalg.norm(controller.trajectory.xy[-1] - controller.trajectory.xy[0])
    assert travel == pytest.approx(3 * single, rel=0.05)


def test_bad_schedules_change_nothing(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    with pytest.raises(RuntimeError, match="per-cycle list is empty"):
        bpy.ops.mobility.generate_steps(use_cycle_list=True)
    with pytest.raises(RuntimeError, match=r"stretch -40 m is outside this clip.s range"):
        bpy.ops.mobility.generate_steps(count=2, stretch=-40.0)
    assert obj.animation_data.action is source
    assert not [a for a in bpy.data.actions if a.name.endswith("[steps]")]
