"""Deformations baked into a new action, checked on Blender's own evaluated pose."""

import numpy as np
import pytest
import rigs
from helpers import (
    assert_unchanged,
    contact_intervals,
    evaluated_world,
    pose_of,
    source_snapshot,
    submodule,
    support_drift,
)

CLIPS = {  # forward walk cycle, backward walk cycle, a side step from rest to rest
    "accad_walk.blend": "ACCAD_Walk",
    "accad_stand_to_walk_back.blend": "ACCAD_StandToWalkBack",
    "accad_sidestep_right.blend": "ACCAD_SidestepRight",
}
DEG = np.pi / 180


def deform(bpy, **params):
    assert bpy.ops.mobility.deform_clip(**params) == {"FINISHED"}
    return bpy.context.active_object.animation_data.action


@pytest.mark.parametrize("blend", sorted(CLIPS))
def test_zero_parameters_reproduce_the_source(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    result = deform(bpy)
    assert result.name == CLIPS[blend] + " [deformed]" and result is not source
    frames = np.arange(result.frame_range[0], result.frame_range[1] + 1)
    out = pose_of(bpy, obj, result, frames)
    src = pose_of(bpy, obj, source, frames)
    assert np.abs(out[..., :3, 3] - src[..., :3, 3]).max() < 1e-3  # every bone, every frame
    tails = np.array([0.0, 1.0, 0.0])  # a bone's orientation too: its Y axis, 1 m long
    assert np.abs((out[..., :3, :3] - src[..., :3, :3]) @ tails).max() < 1e-3
    assert_unchanged(before, source)


@pytest.mark.parametrize("blend", sorted(CLIPS))
def test_planted_feet_stay_planted(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    before = source_snapshot(source)
    path = obj.mobility.analysis.path_length  # of the whole take; use the cycle's below
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    length = controller.path_length
    assert 0 < length < path
    names = [b.name for b in obj.data.bones]
    cases = [
        (0.3 * length, 0, 0),
        (-0.3 * length, 0, 0),
        (0, 45 * DEG, 0),
        (0, -45 * DEG, 0),
        (0, 0, 45 * DEG),
        (0, 0, -45 * DEG),
        (0.3 * length, 45 * DEG, -45 * DEG),
        (-0.3 * length, -45 * DEG, 45 * DEG),
    ]
    fixed, loose = [], []
    for stretch, turn, orientation in cases:
        reach = None
        for fix, drifts in ((True, fixed), (False, loose)):
            result = deform(bpy, stretch=stretch, turn=turn, orientation=orientation, fix_feet=fix)
            first, last = (round(f) for f in result.frame_range)
            frames = np.arange(first, last + 1)
            out = pose_of(bpy, obj, result, frames)
            src = pose_of(bpy, obj, source, frames)
            # frames where the fixed IK reaches; the loose feet are measured on the same ones
            reach = reach or {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
            intervals = contact_intervals(result, first)
            drifts.append(support_drift(src, out, names, intervals, reach))
    print(
        "\n%s support drift, fix_feet on: %s cm; off: %s cm"
        % (blend, np.round(100 * np.array(fixed), 2), np.round(100 * np.array(loose), 2))
    )
    assert max(fixed) < 0.01
    assert max(loose) > 0.03  # the same deformations without fix_feet slide by centimetres
    assert_unchanged(before, source)
    assert len([a for a in bpy.data.actions if a.name.endswith("[deformed]")]) == 1


@pytest.mark.parametrize("carrier", ["ROOT_BONE", "OBJECT"])
def test_every_carrier_deforms_alike(addon, sample, bpy, carrier):
    params = {"stretch": 0.2, "turn": 30 * DEG, "orientation": -20 * DEG}
    poses, cycle = [], None
    for moved in (False, True):
        obj = sample("accad_walk.blend")
        action = obj.animation_data.action
        if moved:
            rigs.move_travel_to(bpy, obj, carrier)
            action.use_frame_range = True  # the same cycle as the hips-carried run, by hand
            action.frame_start, action.frame_end = cycle
        bpy.ops.mobility.analyze_clip()
        cycle = (action.frame_start, action.frame_end)
        assert obj.mobility.analysis.carrier == (carrier if moved else "HIPS")
        result = deform(bpy, **params)
        frames = np.arange(result.frame_range[0], result.frame_range[1] + 1)
        poses.append(evaluated_world(bpy, obj, frames, list(rigs.ACCAD_ROLES.values())))
    assert np.abs(poses[0][..., :3, 3] - poses[1][..., :3, 3]).max() < 1e-3


def test_step_to_target_lands_on_it(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    traj_start = np.array(obj.mobility.analysis.cycle_start)
    assert traj_start > 0
    target = bpy.data.objects.new("Goal", None)
    bpy.context.scene.collection.objects.link(target)
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    g0 = controller.trajectory.matrices()[0]
    hips_index = controller.clip.skeleton.index("Hips")
    for forward, right, facing in ((1.6, 0.3, -20), (1.0, -0.4, 35), (1.4, 0.0, 0)):
        local = np.array([right, forward, 0.0, 1.0])
        target.location = (g0 @ local)[:3]
        target.rotation_euler = (0, 0, controller.trajectory.theta[0] + facing * DEG)
        bpy.context.view_layer.update()
        assert bpy.ops.mobility.step_to_target(target="Goal") == {"FINISHED"}
        result = obj.animation_data.action
        last = result.frame_range[1]
        hips = evaluated_world(bpy, obj, [last], ["Hips"])[0, 0]
        # the end ground frame: the evaluated hips without their own bob, sway and wobble
        residual = controller.ground_inverse[-1] @ controller.world[-1, hips_index]
        ground = hips @ np.linalg.inv(residual)
        end_yaw = np.arctan2(ground[1, 0], ground[0, 0])
        assert np.linalg.norm(ground[:2, 3] - np.array(target.location)[:2]) < 0.01
        err = np.angle(np.exp(1j * (end_yaw - target.rotation_euler.z)))
        assert abs(err) < 1 * DEG


def test_out_of_reach_target_names_the_nearest(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    target = bpy.data.objects.new("Far", None)
    bpy.context.scene.collection.objects.link(target)
    target.location = (-20.0, 30.0, 0.0)
    bpy.context.view_layer.update()
    with pytest.raises(RuntimeError, match="out of this clip's reach; the nearest reachable"):
        bpy.ops.mobility.step_to_target(target="Far")
    assert obj.animation_data.action is source
    assert not [a for a in bpy.data.actions if a.name.endswith("[deformed]")]
    assert bpy.ops.mobility.step_to_target(target="Far", go_nearest=True) == {"FINISHED"}
    with pytest.raises(RuntimeError, match="No target object named 'Nope'"):
        bpy.ops.mobility.step_to_target(target="Nope")


def test_undo_returns_to_the_source(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    source_name = obj.animation_data.action.name
    bpy.ops.ed.undo_push(message="before deform")
    bpy.ops.mobility.deform_clip("EXEC_DEFAULT", True, turn=0.3)
    assert bpy.data.objects["ACCAD_Walk"].animation_data.action.name.endswith("[deformed]")
    bpy.ops.ed.undo()
    obj = bpy.data.objects["ACCAD_Walk"]
    assert obj.animation_data.action.name == source_name
    assert not [a for a in bpy.data.actions if a.name.endswith("[deformed]")]


def test_rerun_from_the_result_replaces_it(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    before = source_snapshot(source)
    deform(bpy, turn=0.3)
    deform(bpy, turn=-0.3, stretch=0.2)  # run again while the result is assigned
    results = [a for a in bpy.data.actions if a.name.endswith("[deformed]")]
    assert len(results) == 1 and results[0]["mobility_source_action"] == source
    assert results[0]["mobility_parameters"]["turn"] == pytest.approx(-0.3)
    assert_unchanged(before, source)


@pytest.mark.parametrize(
    "params, message",
    [
        ({"stretch": float("nan")}, "stretch must be a finite number"),
        ({"stretch": -50.0}, "stretch -50 m is outside this clip.s range"),
    ],
)
def test_bad_parameters_change_nothing(addon, sample, bpy, params, message):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.mobility.deform_clip(**params)
    assert obj.animation_data.action is source
    assert not [a for a in bpy.data.actions if a.name.endswith("[deformed]")]


def test_leg_ik_agrees_with_blenders_ik_constraint(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    legs = submodule(addon, "core.legs")
    params = (0.15, 25 * DEG, -15 * DEG)
    delta, _ = controller.deltas(*params)
    fixed = controller.pose(*params)
    deform(bpy, stretch=params[0], turn=params[1], orientation=params[2], fix_feet=False)
    first = round(obj.animation_data.action.frame_range[0])

    checked = 0
    for chain in controller.chains:
        side = chain.side
        leg = legs.enforce_leg(
            controller.world,
            delta,
            chain,
            controller.anchors[side],
            controller.phases.weights[side],
            controller.timing[side],
        )
        thigh, shin, foot = (controller.clip.skeleton.names[b] for b in chain.bones[:3])
        goal = bpy.data.objects.new("Goal_" + side, None)
        bpy.context.scene.collection.objects.link(goal)
        ik = obj.pose.bones[shin].constraints.new("IK")
        ik.target, ik.chain_count = goal, 2
        frames = [
            i
            for i in range(controller.frame_count)
            if controller.phases.weights[side][i] == 1.0 and leg.shortfall[i] < 1e-6
        ]
        for i in frames:
            goal.location = leg.target[i]
            bpy.context.scene.frame_set(first + i)
            mw = np.array(obj.matrix_world)
            ankle = (mw @ np.append(np.array(obj.pose.bones[foot].head), 1.0))[:3]
            knee = (mw @ np.append(np.array(obj.pose.bones[shin].head), 1.0))[:3]
            hip = (mw @ np.append(np.array(obj.pose.bones[thigh].head), 1.0))[:3]
            ours_knee = fixed.world[i, chain.shin, :3, 3]
            assert np.linalg.norm(ankle - leg.target[i]) < 1e-3  # Blender reaches our target
            assert np.linalg.norm(fixed.world[i, chain.foot, :3, 3] - leg.target[i]) < 1e-6
            axis = (leg.target[i] - hip) / np.linalg.norm(leg.target[i] - hip)

            def side_of(k, axis=axis, hip=hip):
                v = k - hip
                return v - np.dot(v, axis) * axis

            assert np.dot(side_of(knee), side_of(ours_knee)) > 0  # the knee bends the same way
            checked += 1
        obj.pose.bones[shin].constraints.remove(ik)
    assert checked >= 8


def test_a_second_deform_reuses_the_controller_until_the_clip_changes(addon, sample, bpy):
    """The controller is kept by a digest of what the clip is read from: a second Deform on
    the same clip only deforms and bakes; an edited key, marker or setting is read again."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    build = submodule(addon, "blender.analysis").build_controller
    source = obj.animation_data.action
    first = build(obj).controller
    deform(bpy, turn=0.3)  # the result assigned and played: the clip read is the same
    bpy.context.scene.frame_set(200)
    assert build(obj).controller is first

    start, end = source.frame_range  # the cycle's frames, after analysis
    marker = next(m for m in source.pose_markers if start < m.frame < end - 1)
    marker.frame += 1
    moved = build(obj).controller
    assert moved is not first and moved.contacts.intervals != first.contacts.intervals
    marker.frame -= 1
    assert build(obj).controller is first  # kept beside the other one

    obj.mobility.contact_height = 0.2
    assert build(obj).controller is not first
    obj.mobility.contact_height = 0.0
    assert build(obj).controller is first
    assert_unchanged(source_snapshot(source), source)


def test_a_deform_reports_the_counts_of_its_parameters_whatever_was_judged_before(
    addon, sample, bpy
):
    """The result's quality counts are kept by their parameters: baked again with another
    option (Keep Speed) the same counts, with other parameters their own; each as the quality
    model judges those parameters afresh (a map's cell), the measures (metres, ratios) to
    rounding: a Deform measures the legs its own IK solved."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    mod = submodule(addon, "blender.deform")
    sampling, quality = submodule(addon, "core.sampling"), submodule(addon, "core.quality")
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    model = sampling.QualityModel(controller, quality.QualitySettings())

    def afresh(stretch, turn, judge=model):
        return {k: v.item() for k, v in judge.evaluate(stretch, turn, 0.0).as_arrays().items()}

    def same(baked, judged):  # the counts exactly, the measures to rounding
        counts = [k for k in judged if k.endswith("_frames") or k == "classes"]
        assert len(counts) > 5 and {k: baked[k] for k in counts} == {k: judged[k] for k in counts}
        assert baked == pytest.approx(judged, rel=1e-12, abs=1e-12, nan_ok=True)
        return True

    far = mod.DeformSettings(stretch=0.4, turn=50 * DEG)
    first = mod.deform_object(obj, far).quality
    first["balance_frames"] = -1  # a caller's copy: changing it changes nothing kept
    again = mod.deform_object(obj, mod.DeformSettings(stretch=0.4, turn=50 * DEG, keep_speed=True))
    near = mod.deform_object(obj, mod.DeformSettings(stretch=-0.2, turn=-10 * DEG))
    assert same(again.quality, afresh(0.4, 50 * DEG))
    assert same(near.quality, afresh(-0.2, -10 * DEG)) and near.quality != again.quality
    assert again.quality["continuity_frames"] > near.quality["continuity_frames"]
    # Lock Plants moves the planted feet, which the maps do not: judged as a map's cell
    locked = mod.deform_object(
        obj, mod.DeformSettings(stretch=0.1, turn=20 * DEG, lock_plants=True)
    )
    assert locked.quality == afresh(0.1, 20 * DEG)
    # leaning into the turn, the legs solved in each banked body frame, as a leaning map's
    leaned = mod.deform_object(obj, mod.DeformSettings(stretch=0.3, turn=40 * DEG, lean=1.0))
    leaning = sampling.QualityModel(controller, quality.QualitySettings(lean=1.0))
    assert same(leaned.quality, afresh(0.3, 40 * DEG, leaning))
    assert leaned.quality != afresh(0.3, 40 * DEG)


def test_an_edited_source_key_is_seen_by_the_next_deform(addon, sample, bpy):
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    first, last = (round(f) for f in source.frame_range)
    frame = (first + last) // 2
    hips = [b.name for b in obj.data.bones].index("Hips")
    deform(bpy)  # zero parameters: the source's pose, through the controller
    hips_before = evaluated_world(bpy, obj, [frame])[0, hips, :3, 3]

    curve = (
        source.layers[0]
        .strips[0]
        .channelbag(source.slots[0])
        .fcurves.find('pose.bones["Hips"].location', index=1)
    )
    key = next(k for k in curve.keyframe_points if round(k.co.x) == frame)
    key.co.y += 0.05  # the user drags one key of the source in the Graph Editor
    curve.update()
    result = deform(bpy)
    baked = pose_of(bpy, obj, result, [frame])[0, hips, :3, 3]
    edited = pose_of(bpy, obj, source, [frame])[0, hips, :3, 3]
    assert np.linalg.norm(edited - hips_before) > 0.03  # the edit moves the hips
    assert np.linalg.norm(baked - edited) < 1e-3  # and the new result has it


def test_keep_speed_retimes_the_copied_channels(addon, sample, bpy):
    """With Keep Speed every channel the deformation does not rewrite is copied with its key
    frames scaled by (L + s) / L about the cycle's start, values, interpolation and all."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start, stretch = controller.clip.frames[0], 0.3
    scale = (controller.path_length + stretch) / controller.path_length
    result = deform(bpy, stretch=stretch, keep_speed=True)
    compat = submodule(addon, "blender.compat")
    copied = {(fc.data_path, fc.array_index): fc for fc in compat.fcurves(result, result.slots[0])}
    arms = [
        fc
        for fc in compat.fcurves(source, source.slots[0])
        if "Arm" in fc.data_path and (fc.data_path, fc.array_index) in copied
    ]
    assert arms
    for src in arms:
        dst = copied[(src.data_path, src.array_index)]
        assert len(dst.keyframe_points) == len(src.keyframe_points)
        for a, b in zip(src.keyframe_points, dst.keyframe_points):
            assert b.co.x == pytest.approx(start + (a.co.x - start) * scale, abs=1e-3)
            assert b.co.y == a.co.y and b.interpolation == a.interpolation
    assert_unchanged(source_snapshot(source), source)
