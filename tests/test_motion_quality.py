"""Motion an animator signs off (issue 12), read back from Blender's evaluated pose: no body
turning over a planted foot at rest, no foot snapping at release, the motion checks in the maps,
and Lock Plants pinning the planted balls."""

import json

import numpy as np
import pytest
from helpers import FOOT_BONES, contact_intervals, ground_frame, pose_of, submodule, yaw

LEG_BONES = {
    "l": ("LeftUpLeg", "LeftLeg", "LeftFoot"),
    "r": ("RightUpLeg", "RightLeg", "RightFoot"),
}


def _rotations(world):
    r = world[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def joint_speeds(world, names, fps):
    """(F-1, 6) per frame the angular speed (rad/s) of hip, knee and ankle of both legs: the
    change of each bone's rotation in its parent (the hips for the thigh)."""
    hips = names.index("Hips")
    out = []
    for side in "lr":
        parent = hips
        for bone in LEG_BONES[side]:
            b = names.index(bone)
            local = np.swapaxes(_rotations(world[:, parent]), -1, -2) @ _rotations(world[:, b])
            change = np.swapaxes(local[:-1], -1, -2) @ local[1:]
            cos = (np.trace(change, axis1=-2, axis2=-1) - 1) / 2
            out.append(np.arccos(np.clip(cos, -1, 1)) * fps)
            parent = b
    return np.stack(out, -1)


def pelvis_over_foot(world, names, side):
    """(F,) the pelvis facing's yaw minus the foot's heading (ankle to ball), rad."""
    _, toe = (names.index(n) for n in FOOT_BONES[side])
    foot = names.index(FOOT_BONES[side][0])
    thighs = names.index("LeftUpLeg"), names.index("RightUpLeg")
    facing = np.array([ground_frame(w, names.index("Hips"), *thighs)[1] for w in world])
    heading = world[:, toe, :2, 3] - world[:, foot, :2, 3]
    return np.unwrap(yaw(facing) - yaw(heading))


def knee_from_foot(world, names, side):
    """(F,) the knee's direction (its offset from the hip-ankle line) minus the foot's heading,
    on the floor, rad."""
    hip, knee, ankle = (names.index(n) for n in LEG_BONES[side])
    toe = names.index(FOOT_BONES[side][1])
    h, k, a = (world[:, b, :3, 3] for b in (hip, knee, ankle))
    axis = (a - h) / np.linalg.norm(a - h, axis=-1, keepdims=True)
    bend = (k - h) - np.sum((k - h) * axis, -1, keepdims=True) * axis
    return np.unwrap(yaw(bend) - yaw(world[:, toe, :2, 3] - world[:, ankle, :2, 3]))


def bake(bpy, obj, **params):
    source = obj.animation_data.action
    assert bpy.ops.mobility.deform_clip(**params) == {"FINISHED"}
    result = obj.animation_data.action
    first, last = (round(v) for v in result.frame_range)
    frames = np.arange(first, last + 1)
    out = pose_of(bpy, obj, result, frames)
    src = pose_of(bpy, obj, source, frames)
    obj.animation_data.action = source
    obj.animation_data.action_slot = source.slots[0]
    return result, frames, out, src


def test_sidestep_does_not_turn_over_the_planted_foot_at_rest(addon, sample, bpy):
    """Defect 1 at the issue's cell (stretch -0.53 m, turn -90 deg): over the final rest the
    pelvis turns over the planted right foot about as the capture does (the capture: 6 deg; the
    paper's uniform share: 63 deg), the knee stays with its foot and the last frame does not
    pop."""
    obj = sample("accad_sidestep_right.blend")
    bpy.ops.mobility.analyze_clip()
    names = [b.name for b in obj.data.bones]
    # -89.99: the operator's float property rounds -90 deg just past the range's end
    result, frames, out, src = bake(bpy, obj, stretch=-0.53, turn=np.radians(-89.99))
    right = contact_intervals(result, frames[0])["r"]
    a, b = right[-1]  # the right foot's last plant lasts to the end
    assert b == len(frames) - 1
    left = contact_intervals(result, frames[0])["l"]
    rest = np.arange(max(a, left[-1][0]), b + 1)  # both feet down: the final rest
    assert len(rest) > 10
    turn_out = np.ptp(pelvis_over_foot(out[rest], names, "r"))
    turn_src = np.ptp(pelvis_over_foot(src[rest], names, "r"))
    assert np.degrees(turn_src) < 10
    assert np.degrees(turn_out) < np.degrees(turn_src) + 5, (turn_out, turn_src)
    # the knee against its foot in the deformed trajectory's frame: beyond the turn the
    # deformation put over the plant before the rest (the body turned over the right foot
    # during the left step, by the share of the path walked; 45-53 deg at this cell), the knee
    # stays with its foot as in the capture, and it does not wind up during the rest
    knee = knee_from_foot(out[rest], names, "r") - knee_from_foot(src[rest], names, "r")
    over = pelvis_over_foot(out[rest], names, "r") - pelvis_over_foot(src[rest], names, "r")
    wound = knee - over
    wound -= np.round(wound / (2 * np.pi)) * 2 * np.pi
    assert np.degrees(np.abs(wound)).max() < 30, np.degrees(wound)
    assert np.degrees(np.ptp(knee)) < 10, np.degrees(knee)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    speeds, captured = joint_speeds(out, names, fps), joint_speeds(src, names, fps)
    assert np.all(speeds[-3:] <= 1.5 * captured.max(axis=0)), np.degrees(speeds[-3:])


def test_walk_stretched_releases_without_a_snap(addon, sample, bpy):
    """Defect 2: the walk at stretch +0.25 m (frames 208-211 snapped at 807 deg/s): no leg joint
    turns faster than 1.5 times the capture's own fastest turn of that joint."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    names = [b.name for b in obj.data.bones]
    _, _, out, src = bake(bpy, obj, stretch=0.25)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    speeds, captured = joint_speeds(out, names, fps), joint_speeds(src, names, fps)
    ratio = speeds.max(axis=0) / captured.max(axis=0)
    assert ratio.max() <= 1.5, ratio  # the ankles were 2 times the capture's (807 deg/s)


def test_motion_checks_in_face_attributes_and_json(addon, sample, bpy, tmp_path):
    sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.coverage_map(kind="PLANAR", directory=str(tmp_path)) == {"FINISHED"}
    mesh = bpy.data.objects["ACCAD_Walk Map Planar"].data
    meta = json.loads((tmp_path / "ACCAD_Walk_planar.json").read_text())
    counts = meta["cells_with"]
    covered = np.zeros(len(mesh.polygons), dtype=bool)
    mesh.attributes["covered"].data.foreach_get("value", covered)
    for name in ("speed_frames", "knee_frames", "heel_frames", "yaw_frames", "crouch_frames"):
        attr = mesh.attributes[name]
        assert attr.domain == "FACE" and attr.data_type == "INT"
        values = np.zeros(len(attr.data), dtype=np.int32)
        attr.data.foreach_get("value", values)
        assert counts[name] == int((values[covered] > 0).sum())
    # continuity counts every motion check too
    cont = np.zeros(len(mesh.polygons), dtype=np.int32)
    mesh.attributes["continuity_frames"].data.foreach_get("value", cont)
    assert counts["continuity_frames"] == int((cont[covered] > 0).sum())
    assert counts["speed_frames"] > 0  # the extreme stretches snap


def test_turning_a_body_at_rest_is_caught(addon, sample, bpy):
    """The pelvis-over-plant check sees defect 1 where it happens: the paper's uniform share
    turns the side step over its planted foot during the final rest; the default (by the share
    of the path walked) does not, and a large orientation change alone is not counted."""
    sampling = submodule(addon, "core.sampling")
    Controller = submodule(addon, "core.controller").Controller
    built = submodule(addon, "blender.analysis").build_controller
    obj = sample("accad_sidestep_right.blend")
    bpy.ops.mobility.analyze_clip()
    analysis = built(obj).controller.analysis
    params = (-0.53, np.radians(-89.99), 0.0)
    fixed = submodule(addon, "core.quality").QualitySettings(pivot_feet=False)
    uniform = sampling.evaluate(Controller(analysis, weighting="UNIFORM"), *params, fixed)
    default = sampling.evaluate(Controller(analysis), *params, fixed)
    # of the final rest's frames; judged as baked, the default's pelvis turns a little too
    assert uniform.yaw_frames >= 10 and 5 * default.yaw_frames < uniform.yaw_frames
    assert uniform.heading_frames >= 10  # the planted foot left pointing away from the pelvis
    # with the feet pivoting on the ball (the default) the foot follows the body round
    pivoted = sampling.evaluate(Controller(analysis, weighting="UNIFORM"), *params)
    assert pivoted.heading_frames == 0 and pivoted.yaw_frames == 0
    swept = sampling.evaluate(Controller(analysis), 0.0, 0.0, np.radians([-75, -40, 40, 75]))
    assert np.all(swept.heading_frames == 0) and np.all(swept.yaw_frames == 0)


def support_frames(controller, intervals, chained=1):
    """Per side the contact intervals (markers) less their Landing frames: where Lock Plants
    pins the ball."""
    timing = controller.phases.timing
    landing = int(np.floor(timing.landing * controller.clip.fps + 0.5))
    return {
        side: [(a + (landing if a > 0 else 0), b) for a, b in found]
        for side, found in intervals.items()
    }


def ball_drift(out, names, spans, shortfall):
    """Worst horizontal distance of a planted ball from where it stood on the first frame of
    its support, over the support frames the IK reaches."""
    worst = 0.0
    for side, found in spans.items():
        toe = names.index(FOOT_BONES[side][1])
        for a, b in found:
            ok = [i for i in range(a, b + 1) if shortfall[side][i] < 1e-3]
            if len(ok) < 2:
                continue
            ball = out[ok, toe, :2, 3]
            worst = max(worst, float(np.linalg.norm(ball - ball[0], axis=-1).max()))
    return worst


@pytest.mark.parametrize(
    "blend, params",
    [
        ("accad_walk.blend", {"stretch": 0.1, "turn": np.radians(10)}),
        ("cmu_walk.blend", {"stretch": -0.1, "turn": np.radians(-15)}),
        ("accad_sidestep_right.blend", {"stretch": -0.2, "turn": np.radians(-20)}),
    ],
)
def test_lock_plants_pins_the_planted_ball(addon, sample, bpy, blend, params):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    names = [b.name for b in obj.data.bones]
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    drift = {}
    for lock in (False, True):
        result, frames, out, src = bake(bpy, obj, lock_plants=lock, **params)
        shortfall = {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
        spans = support_frames(controller, contact_intervals(result, frames[0]))
        drift[lock] = ball_drift(out, names, spans, shortfall)
        speeds, captured = joint_speeds(out, names, fps), joint_speeds(src, names, fps)
        assert np.all(speeds.max(axis=0) <= 1.5 * captured.max(axis=0)), (lock, speeds.max(0))
    assert drift[True] < 1e-3, drift
    assert drift[False] > 2e-3  # the capture's own roll and slide, kept without the lock


@pytest.mark.parametrize("blend", ["accad_walk.blend", "cmu_walk.blend"])
def test_lock_plants_on_chained_steps(addon, sample, bpy, blend):
    """Lock Plants holds the planted balls under 1 mm across chained cycles too (issue 24: the
    CMU walk's chained Steps drifted 1.10 mm)."""
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    names = [b.name for b in obj.data.bones]
    source = obj.animation_data.action
    assert bpy.ops.mobility.generate_steps(count=3, turn=np.radians(15), lock_plants=True) == {
        "FINISHED"
    }
    result = obj.animation_data.action
    first, last = (round(v) for v in result.frame_range)
    frames = np.arange(first, last + 1)
    out = pose_of(bpy, obj, result, frames)
    shortfall = {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
    spans = support_frames(controller, contact_intervals(result, first))
    drift = ball_drift(out, names, spans, shortfall)
    assert drift < 1e-3, "%.2f mm" % (1000 * drift)
    obj.animation_data.action = source


def contact_frames(result, first, n):
    """(2, n) bool per side (l, r): the frames of the result's contact intervals (markers)."""
    found = contact_intervals(result, first)
    out = np.zeros((2, n), dtype=bool)
    for k, side in enumerate("lr"):
        for a, b in found[side]:
            out[k, a : b + 1] = True
    return out


def wound_knee(out, src, names, side):
    """(F,) rad: how much further the knee points from its foot than in the capture, beyond the
    body's own turn over the foot (which the deformation means); NaN where the leg is nearly
    straight (its knee has no direction) or the foot stands on its toes (no heading)."""
    hip, knee, ankle = (names.index(n) for n in LEG_BONES[side])
    toe = names.index(FOOT_BONES[side][1])

    def unclear(world):
        h, k, a, t = (world[:, b, :3, 3] for b in (hip, knee, ankle, toe))
        axis = (a - h) / np.linalg.norm(a - h, axis=-1, keepdims=True)
        bend = (k - h) - np.sum((k - h) * axis, -1, keepdims=True) * axis
        thigh = np.linalg.norm(k - h, axis=-1)
        ball = t - a
        steep = np.abs(ball[:, 2]) > np.sin(np.radians(60)) * np.linalg.norm(ball, axis=-1)
        return (np.linalg.norm(bend[:, :2], axis=-1) < 0.05 * thigh) | steep

    knee_turn = knee_from_foot(out, names, side) - knee_from_foot(src, names, side)
    body_turn = pelvis_over_foot(out, names, side) - pelvis_over_foot(src, names, side)
    wound = knee_turn - body_turn
    wound -= np.round(wound / (2 * np.pi)) * 2 * np.pi
    return np.where(unclear(out) | unclear(src), np.nan, wound)


def knee_bend(world, names, side):
    """(F,) rad: the angle between thigh and shin."""
    hip, knee, ankle = (world[:, names.index(n), :3, 3] for n in LEG_BONES[side])
    thigh, shin = knee - hip, ankle - knee
    cos = np.sum(thigh * shin, -1) / np.linalg.norm(thigh, axis=-1) / np.linalg.norm(shin, axis=-1)
    return np.arccos(np.clip(cos, -1, 1))


def crouch_excess(out, src, names, planted):
    """Per side, rad: the stance knee's largest bend beyond the capture's at the same frame,
    over 1.5 times the capture's own largest stance bend (quality.QualitySettings
    ``crouch_factor``): > 0 is a crouch."""
    worst = []
    for row, side in enumerate("lr"):
        got, had = knee_bend(out, names, side), knee_bend(src, names, side)
        on = planted[row]
        worst.append(float((got - had)[on].max() - 1.5 * had[on].max()))
    return np.array(worst)


def test_an_extreme_compression_crouches_and_leaves_dark_blue(addon, sample, bpy):
    """Defect 3: the walk compressed by 0.73 m keeps the hips at the capture's height and folds
    the stance knee (55-58 deg where the capture bends at most 24-25 on its plants): the crouch
    check sees it on Blender's pose, and the cell is no longer dark blue."""
    quality = submodule(addon, "core.quality")
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    judged = submodule(addon, "core.sampling").evaluate(controller, -0.73, 0.0, 0.0)
    assert judged.crouch_frames > 0 and judged.classes != quality.VALID
    names = [b.name for b in obj.data.bones]
    result, frames, out, src = bake(bpy, obj, stretch=-0.73)
    planted = contact_frames(result, frames[0], len(frames))
    assert crouch_excess(out, src, names, planted).max() > 0


@pytest.mark.parametrize("blend", ["accad_walk.blend", "accad_sidestep_right.blend"])
def test_the_most_extreme_dark_blue_cells_bake_within_the_bounds(addon, sample, bpy, blend):
    """Issue 12, done when: the dark-blue cells of the planar map with the most stretch,
    compression and turn either way bake, on Blender's pose, with no leg joint faster than 1.5
    times the capture's own fastest, no planted knee more than 30 deg further from its foot
    than in the capture and no crouching stance knee."""
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    cmap = maps.planar_map(controller)
    dark = cmap.classes == quality.VALID
    stretch, turn = cmap.stretch[dark], cmap.turn[dark]
    picks = {int(np.argmin(stretch)), int(np.argmax(stretch))}
    picks |= {int(np.argmin(turn)), int(np.argmax(turn))}
    names = [b.name for b in obj.data.bones]
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    limit = np.radians(89.99)  # the operator's float property holds +-90 deg just past it
    for k in sorted(picks):
        params = {"stretch": float(stretch[k]), "turn": float(np.clip(turn[k], -limit, limit))}
        result, frames, out, src = bake(bpy, obj, **params)
        speeds, captured = joint_speeds(out, names, fps), joint_speeds(src, names, fps)
        ratio = speeds.max(axis=0) / captured.max(axis=0)
        assert ratio.max() <= 1.5, (params, ratio)
        planted = contact_frames(result, frames[0], len(frames))
        for row, side in enumerate("lr"):
            wound = np.abs(wound_knee(out, src, names, side))[planted[row]]
            assert np.nanmax(wound, initial=0.0) < np.radians(30), (params, side)
        assert crouch_excess(out, src, names, planted).max() <= np.radians(1), params
        bpy.data.actions.remove(result)


def heading_beyond(out, src, names, side, planted, captured):
    """(F,) rad on `planted` frames: how far the planted foot's heading against the pelvis
    (``pelvis_over_foot`` of Blender's pose) is outside the capture's own range over its
    `captured` contact frames; 0 inside."""
    had = pelvis_over_foot(src, names, side)[captured]
    centre = np.angle(np.exp(1j * had).mean())
    spread = np.angle(np.exp(1j * (had - centre)))
    got = np.angle(np.exp(1j * (pelvis_over_foot(out, names, side) - centre)))[planted]
    return np.maximum(np.maximum(got - spread.max(), spread.min() - got), 0.0)


def pose_support(addon, controller, world, names):
    """(centre of mass (F, 3), support corners (2, 6, F): ankle, ball and toe tip of each foot
    on the floor) of Blender's pose `world`, by Winter's table over the bone map."""
    balance = submodule(addon, "core.balance")
    sk, bone_map = controller.clip.skeleton, controller.analysis.bone_map
    order = [names.index(n) for n in sk.names]
    w = world[:, order]
    centre = balance.upper_body_centre(w, sk, bone_map)
    corners = []
    for side in "lr":
        hip, knee, ankle, toe = (
            w[:, sk.index(bone_map[r + "_" + side]), :3, 3]
            for r in ("thigh", "shin", "foot", "toe")
        )
        toe_bone = sk.index(bone_map["toe_" + side])
        tip = toe + float(sk.lengths[toe_bone]) * (
            w[:, toe_bone, :3, 1] / np.linalg.norm(w[:, toe_bone, :3, 1], axis=-1, keepdims=True)
        )
        centre = centre + balance.leg_centre(hip, knee, ankle, toe)
        corners += [ankle, toe, tip]
    return centre, np.stack([c[:, :2].T for c in corners], axis=1)


def rest_balance(addon, controller, world, names, rest):
    """(frames,) m: how far the centre of mass of Blender's pose `world` is outside the support
    polygon of both feet (``pose_support``) on the `rest` frames."""
    centre, floor = pose_support(addon, controller, world, names)
    return submodule(addon, "core.balance").support_distance(centre[rest, :2].T, floor[..., rest])


def gait_balance(addon, controller, world, names, fps, frames):
    """(frames,) m: the same for the extrapolated centre of mass (Hof 2005: the centre plus its
    world velocity, by differences of Blender's pose, over sqrt(g / 0.9 m))."""
    balance = submodule(addon, "core.balance")
    centre, floor = pose_support(addon, controller, world, names)
    velocity = np.gradient(centre[:, :2], axis=0) * fps
    leg = submodule(addon, "core.size").REFERENCE_LEG  # as the quality model takes it
    ahead = centre[:, :2] + velocity / np.sqrt(9.81 / leg)
    return balance.support_distance(ahead[frames].T, floor[..., frames])


def test_a_walk_turning_its_facing_off_its_path_leaves_its_feet_behind(addon, sample, bpy):
    """Balance in gait (issue 24), on Blender's pose: the walk turned 40 deg along its path
    keeps its extrapolated centre of mass within 2 cm of the capture's own over each double
    support; turned 50 deg in its facing alone (the path kept) its feet land where it faces
    while the body goes on along the path, further out than the gait tolerance, and the
    quality model counts those frames off balance."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    model = submodule(addon, "core.sampling").QualityModel(controller)
    names = [b.name for b in obj.data.bones]
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    excess = {}
    for case, turn, psi in (("along", 40.0, 0.0), ("facing", 0.0, 50.0)):
        result, frames, out, src = bake(
            bpy, obj, turn=np.radians(turn), orientation=np.radians(psi)
        )
        both = contact_frames(result, frames[0], len(frames)).all(axis=0)
        got = gait_balance(addon, controller, out, names, fps, both)
        own = gait_balance(addon, controller, src, names, fps, both)
        runs = np.cumsum(np.diff(np.concatenate([[0], both.astype(int)])) > 0)[both]
        excess[case] = max(got[runs == r].max() - own[runs == r].max() for r in set(runs))
        q = model.evaluate(0.0, np.radians(turn), np.radians(psi))
        excess[case + " frames"] = int(q.balance_frames)
        bpy.data.actions.remove(result)
    tolerance = model.settings.gait_balance_tolerance  # 0.15 of a 0.9 m leg, scaled
    assert excess["along"] < 0.02 and excess["along frames"] == 0, excess
    assert excess["facing"] > tolerance and excess["facing frames"] > 0, excess


@pytest.mark.parametrize(
    "blend, kind",
    [
        ("accad_walk.blend", "AUTO"),
        ("accad_sidestep_right.blend", "STEP"),
        ("accad_walk_to_stand.blend", "STOP"),
    ],
)
def test_extreme_dark_blue_volume_cells_stand_as_the_capture(addon, sample, bpy, blend, kind):
    """Issue 24, done when: at the dark-blue cells of the volume map with the most stretch,
    turn and orientation (each way, and the three together), on Blender's pose, every planted
    foot's heading against the pelvis stays within the capture's own range plus 25 deg, for
    the steps the centre of mass in the final rest is outside the support by at most the
    capture's own worst plus 2 cm, and no leg joint turns faster than 1.5 times the capture's
    fastest."""
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    obj = sample(blend)
    obj.mobility.controller = kind
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    volume = maps.volume_map(controller)
    dark = volume.classes == quality.VALID
    stretch = np.stack([layer.stretch for layer in volume.layers])[dark]
    turn = np.stack([layer.turn for layer in volume.layers])[dark]
    psi = np.broadcast_to(volume.orientations[:, None, None], dark.shape)[dark]
    scaled = [v / np.abs(v).max() for v in (stretch, turn, psi)]
    picks = {int(f(v)) for v in scaled for f in (np.argmin, np.argmax)}
    picks.add(int(np.argmax(sum(np.abs(v) for v in scaled))))
    names = [b.name for b in obj.data.bones]
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    limit = np.radians(89.99)
    for k in sorted(picks):
        params = {
            "stretch": float(stretch[k]),
            "turn": float(np.clip(turn[k], -limit, limit)),
            "orientation": float(psi[k]),
        }
        result, frames, out, src = bake(bpy, obj, **params)
        planted = contact_frames(result, frames[0], len(frames))
        for row, side in enumerate("lr"):
            beyond = heading_beyond(out, src, names, side, planted[row], planted[row])
            assert beyond.max(initial=0.0) <= np.radians(25), (params, side)
        speeds, captured = joint_speeds(out, names, fps), joint_speeds(src, names, fps)
        assert (speeds.max(axis=0) / captured.max(axis=0)).max() <= 1.5, params
        if kind != "AUTO":  # a step ends at rest: both feet down from the last contact on
            both = planted.all(axis=0)
            rest = np.arange(len(frames)) >= len(frames) - np.argmin(both[::-1])
            rest &= both
            own = rest_balance(addon, controller, src, names, rest)
            got = rest_balance(addon, controller, out, names, rest)
            assert got.max() <= own.max() + 0.02, (params, got.max(), own.max())
        bpy.data.actions.remove(result)
