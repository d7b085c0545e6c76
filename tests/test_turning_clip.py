"""A clip that turns (issue 25, item 1): the ACCAD turn-left take cut to its turn, a walk that
curves about 70 degrees in one gait cycle, as a 30 fps BVH imported with Blender's default
options (centimetres read as metres, its keys on their file frames in a 24 fps scene;
scripts/make_clip_variants.py, variant turning_bvh). Chained, followed, planned and steered it
keeps its feet on the floor, measured on Blender's own pose; a bake whose legs fall short of
their targets is a warning."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT, evaluated_world, run_cli, submodule

DEG = math.pi / 180
BALLS = ("LeftToeBase", "RightToeBase")  # the toe joints: the balls of the feet
# Both balls this high above the capture's floor is a foot floating, not a walk: 5 cm of the
# take, whose centimetres the default import reads as metres.
FLOAT = 5.0


@pytest.fixture(scope="module")
def turning(addon, tmp_path_factory):
    """(the variant's .blend, its manifest entry), made once."""
    out = tmp_path_factory.mktemp("turning")
    script = ROOT / "scripts" / "make_clip_variants.py"
    subprocess.run(
        [sys.executable, str(script), "--out", str(out), "--only", "turning_bvh"],
        check=True,
        timeout=300,
    )
    entry = json.loads((out / "variants.json").read_text())["variants"]
    return out / "accad_turn_left_90__turning_bvh.blend", entry["accad_turn_left_90__turning_bvh"]


def open_clip(bpy, path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    return obj


def frames_of(action):
    first, last = (round(f) for f in action.frame_range)
    return np.arange(first, last + 1)


def ball_heights(bpy, obj, action):
    """(F, 2) each ball's height on Blender's evaluated pose over the action's frames."""
    obj.animation_data.action = action
    obj.animation_data.action_slot = action.slots[0]
    return evaluated_world(bpy, obj, frames_of(action), list(BALLS))[:, :, 2, 3]


def floating(heights, floor):
    return int(np.all(heights - floor > FLOAT, axis=1).sum())


def capture_floor(bpy, obj, source):
    """The capture's floor (its lowest ball) and how many of its frames float (none)."""
    heights = ball_heights(bpy, obj, source)
    floor = float(heights.min())
    return floor, floating(heights, floor)


def test_the_turning_take_is_a_turning_controller(addon, bpy, turning):
    path, entry = turning
    assert entry["scene_fps"] == 24 and entry["source_file_frames"] == [80, 149]
    obj = open_clip(bpy, path)
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    stream = submodule(addon, "core.stream")
    theta = controller.trajectory.theta
    assert 60 * DEG < theta[-1] - theta[0] < 80 * DEG  # the cycle's own turn, left
    assert stream.is_turning(controller) and stream.heading_closure(controller) == 0.0
    source = obj.animation_data.action
    assert capture_floor(bpy, obj, source)[1] == 0


def test_steps_of_a_turning_clip_keep_the_feet_on_the_floor(addon, bpy, turning):
    obj = open_clip(bpy, turning[0])
    source = obj.animation_data.action
    floor, own = capture_floor(bpy, obj, source)
    assert bpy.ops.mobility.generate_steps(count=6, turn=20 * DEG) == {"FINISHED"}
    result = obj.animation_data.action
    assert result.name == source.name + " [steps]"
    heights = ball_heights(bpy, obj, result)
    assert len(heights) > 200
    assert floating(heights, floor) <= own == 0
    # it walks the clip's own curve and 20 degrees more a cycle, not turned out by its 70
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    theta = controller.trajectory.theta
    thighs = evaluated_world(bpy, obj, frames_of(result)[[0, -1]], ["LeftUpLeg", "RightUpLeg"])
    across = thighs[:, 1, :2, 3] - thighs[:, 0, :2, 3]
    turned = np.diff(np.arctan2(across[:, 1], across[:, 0]))[0]
    expected = 6 * (theta[-1] - theta[0] + 20 * DEG)
    assert abs(np.angle(np.exp(1j * (turned - expected)))) < 2 * DEG
    shortfall = np.array([result["mobility_shortfall_l"], result["mobility_shortfall_r"]])
    assert shortfall.max() < 1e-3 * 100  # within a millimetre of the take (cm as metres)


def test_planned_followed_and_steered_turning_walks_keep_the_feet_on_the_floor(addon, bpy, turning):
    obj = open_clip(bpy, turning[0])
    source = obj.animation_data.action
    floor, own = capture_floor(bpy, obj, source)
    plan = submodule(addon, "blender.plan")
    planned = plan.plan_to_placement(obj, (-100.0, 300.0, 60 * DEG))
    # lands within 1 mm of the take; a leg may miss its target by millimetres as a step's new
    # turn takes the body at a join (8 mm on 3 frames here: a warning), never a floating foot
    assert planned.miss[0] < 0.1 and planned.max_shortfall < 1.0
    assert floating(ball_heights(bpy, obj, planned.action), floor) <= own

    steer = submodule(addon, "blender.steer")
    steering = submodule(addon, "core.steering")
    keys = steering.parse_keys("0:LEFT,0:LEFT,60:UP,100:RIGHT,140:DOWN")
    steered = steer.steer_headless(obj, keys, 200)
    assert steered.shortfall_frames == 0
    assert floating(ball_heights(bpy, obj, steered.action), floor) <= own

    # a curve that bends left as the take does, a little wider, from the character's feet
    radius, arc = 150.0, np.linspace(0.0, 200 * DEG, 60)
    local = np.stack([radius * (np.cos(arc) - 1.0), radius * np.sin(arc)], -1)
    bend = floor_curve(addon, bpy, obj, "Bend", local)
    followed = submodule(addon, "blender.follow").follow_curve(obj, bend)
    assert followed.max_shortfall < 1.0 and followed.max_gap < 30.0  # 30 cm of the take
    assert floating(ball_heights(bpy, obj, followed.action), floor) <= own


def floor_curve(addon, bpy, obj, name, local):
    """A poly curve object through points (P, 2) of the clip's start frame (x right, y ahead)."""
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start = controller.trajectory.matrices()[0]
    curve = bpy.data.curves.new(name, "CURVE")
    spline = curve.splines.new("POLY")
    spline.points.add(len(local) - 1)
    for p, (x, y) in zip(spline.points, local):
        w = start @ np.array([x, y, 0.0, 1.0])
        p.co = (w[0], w[1], 0.0, 1.0)
    found = bpy.data.objects.new(name, curve)
    bpy.context.scene.collection.objects.link(found)
    return found


def test_follow_curve_refuses_a_curve_it_cannot_walk_saying_what_it_can(addon, bpy, turning):
    """(item 3) A walk that turns 70 degrees a cycle cannot walk a straight line in dark blue:
    Follow Curve says where it loses the line, the turn it would need and the turns it has,
    and bakes nothing, instead of wandering off."""
    obj = open_clip(bpy, turning[0])
    source = obj.animation_data.action
    line = floor_curve(addon, bpy, obj, "Line", np.stack([np.zeros(9), np.linspace(0, 800, 9)], -1))
    with pytest.raises(RuntimeError) as refused:
        bpy.ops.mobility.follow_curve(curve=line.name)
    text = str(refused.value)
    print(text)
    assert (
        "'Line' cannot be walked in dark blue" in text and "It can follow the curve up to" in text
    )
    assert "the next cycle should end" in text and "no dark-blue step does: the nearest" in text
    assert obj.animation_data.action == source and source.name + " [follow]" not in bpy.data.actions


def test_a_bake_whose_legs_fall_short_is_a_warning(addon, bpy, turning, tmp_path):
    obj = open_clip(bpy, turning[0])
    deform = submodule(addon, "blender.deform")
    reports = []
    far = deform.DeformSettings(stretch=100.0, turn=90 * DEG, orientation=-75 * DEG)
    result = deform.deform_object(obj, far, lambda kind, text: reports.append((kind, text)))
    assert result.shortfall_frames > 0
    assert reports == [({"WARNING"}, result.describe())] and "IK shortfall" in reports[0][1]
    reports.clear()
    fine = deform.deform_object(
        obj, deform.DeformSettings(), lambda kind, text: reports.append((kind, text))
    )
    assert fine.shortfall_frames == 0 and reports[0][0] == {"INFO"}

    saved = tmp_path / "out.blend"
    args = ["deform", "--blend", turning[0], "--stretch", "100", "--turn", "90"]
    proc = run_cli(*args, "--orientation=-75", "--save", saved)
    assert proc.returncode == 3, proc.stderr
    warning = [line for line in proc.stderr.splitlines() if line.startswith("mobility: warning")]
    assert len(warning) == 1 and "falls short" in warning[0]
    assert "IK shortfall up to" in proc.stdout and saved.exists()  # baked and saved all the same
    clean = run_cli("deform", "--blend", turning[0], "--stretch", "10")
    assert clean.returncode == 0 and "warning" not in clean.stderr
