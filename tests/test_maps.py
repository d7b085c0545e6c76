"""Coverage-quality maps in the scene, on disk, and checked against Blender: the undeformed
cell is dark blue on every sample, and dark-blue cells really are valid when baked."""

import json

import numpy as np
import pytest
from helpers import (
    SAMPLE_BLENDS,
    contact_intervals,
    evaluated_placement,
    evaluated_world,
    face_values,
    ground_frame,
    pose_of,
    submodule,
    support_drift,
)

DARK_BLUE = (0.02, 0.11, 0.50)


def face_colours(mesh):
    attr = mesh.color_attributes["quality"]
    out = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color_srgb", out)
    return out.reshape(-1, 4)[::4]  # one corner per quad


def face_at(map_obj, xy):
    """The face of the map object whose quad contains the start-frame point `xy`."""
    mesh = map_obj.data
    co = np.array([v.co[:2] for v in mesh.vertices])
    for poly in mesh.polygons:
        corners = co[list(poly.vertices)]
        if np.all(corners.min(axis=0) <= xy) and np.all(xy <= corners.max(axis=0)):
            return poly.index
    raise AssertionError("no face of %s holds %s" % (map_obj.name, xy))


def undeformed_face(bpy, obj, map_obj):
    """The face of the cell the source's cycle ends in, from Blender's evaluated pose."""
    a = obj.mobility.analysis
    end = evaluated_placement(bpy, obj, a.cycle_start, a.cycle_end, obj.mobility.bone_map)
    return face_at(map_obj, end[:2])


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_undeformed_cell_is_dark_blue(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.coverage_map(kind="PLANAR") == {"FINISHED"}
    map_obj = bpy.data.collections["Mobility Maps"].objects[
        "%s Map Planar" % obj.mobility.analysis.clip_name
    ]
    face = undeformed_face(bpy, obj, map_obj)
    mesh = map_obj.data
    assert face_values(mesh, "covered")[face] and face_values(mesh, "class")[face] == 0
    np.testing.assert_allclose(face_colours(mesh)[face, :3], DARK_BLUE, atol=1e-3)
    for name in ("ik_frames", "continuity_frames", "collision_frames"):
        assert face_values(mesh, name)[face] == 0


def test_map_object_layout_and_replacement(addon, sample, bpy, tmp_path):
    obj = sample("accad_walk.blend")
    source = obj.animation_data.action
    bpy.ops.mobility.analyze_clip()
    markers = sorted((m.name, m.frame) for m in source.pose_markers)
    bpy.ops.mobility.coverage_map(kind="PLANAR", directory=str(tmp_path))
    bpy.ops.mobility.coverage_map(kind="PLANAR")  # again: replaces, does not pile up
    maps = bpy.data.collections["Mobility Maps"]
    grids = [
        o
        for o in maps.objects
        if o.name.startswith("ACCAD_Walk Map Planar") and o.type == "MESH" and not o.parent
    ]
    assert len(grids) == 1
    map_obj = grids[0]
    mesh = map_obj.data
    for name, kind in (
        ("covered", "BOOLEAN"),
        ("ik_frames", "INT"),
        ("continuity_frames", "INT"),
        ("collision_frames", "INT"),
        ("stretch", "FLOAT"),
        ("turn", "FLOAT"),
        ("orientation", "FLOAT"),
    ):
        assert mesh.attributes[name].data_type == kind and mesh.attributes[name].domain == "FACE"
    assert mesh.color_attributes.active_color.name == "quality"
    assert mesh.materials[0].name == "Mobility Map"
    assert any(c.type == "FONT" for c in map_obj.children)  # the legend's labels
    # on the floor at the cycle's start: the ground frame of Blender's evaluated pose, z = 0
    a, bm = obj.mobility.analysis, obj.mobility.bone_map
    roles = [bm.hips, bm.thigh_l, bm.thigh_r]
    position, forward, right = ground_frame(
        evaluated_world(bpy, obj, [a.cycle_start], roles)[0], 0, 1, 2
    )
    placed = np.array(map_obj.matrix_world)
    np.testing.assert_allclose(placed[:2, 3], position, atol=1e-5)
    np.testing.assert_allclose(placed[:2, 0], right, atol=1e-5)
    np.testing.assert_allclose(placed[:2, 1], forward, atol=1e-5)
    assert abs(map_obj.matrix_world.translation.z) < 1e-9
    # the stored parameters of a covered cell, baked, reach that cell in Blender's pose
    covered = np.flatnonzero(face_values(mesh, "covered"))
    f = int(covered[len(covered) // 3])
    params = {k: float(face_values(mesh, k)[f]) for k in ("stretch", "turn", "orientation")}
    assert params["stretch"] != 0.0 and params["turn"] != 0.0  # a real deformation
    bpy.ops.mobility.deform_clip(**params)
    first, last = obj.animation_data.action.frame_range
    end = evaluated_placement(bpy, obj, first, last, bm)
    assert face_at(map_obj, end[:2]) == f
    obj.animation_data.action = source
    obj.animation_data.action_slot = source.slots[0]
    # files: arrays, metadata, picture
    meta = json.loads((tmp_path / "ACCAD_Walk_planar.json").read_text())
    assert meta["kind"] == "planar" and meta["clip"] == "ACCAD_Walk"
    assert (tmp_path / "ACCAD_Walk_planar.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(tmp_path / "ACCAD_Walk_planar.npz") as data:
        assert data["classes"].shape == (meta["grid"]["rows"], meta["grid"]["cols"])
    # the source action is untouched by maps (analysis wrote the markers before)
    assert sorted((m.name, m.frame) for m in source.pose_markers) == markers
    assert obj.animation_data.action is source


def test_orientation_and_volume_maps(addon, sample, bpy):
    sample("accad_sidestep_right.blend")
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.coverage_map(kind="ORIENTATION") == {"FINISHED"}
    assert bpy.ops.mobility.coverage_map(kind="VOLUME") == {"FINISHED"}
    maps = bpy.data.collections["Mobility Maps"].objects
    orientation = maps["ACCAD_SidestepRight Map Orientation"].data
    share = face_values(orientation, "valid_share")
    # judged as baked (issue 24) no cell of the side step keeps all of -75..75 deg valid, but
    # each says which it keeps: the lowest and highest valid orientation
    assert 0.5 < share.max() <= 1.0 and share.min() >= 0.0
    low, high = face_values(orientation, "valid_min"), face_values(orientation, "valid_max")
    some = share > 0
    assert some.any() and (low[some] <= high[some]).all()
    assert (np.abs(low[some]) <= np.radians(75) + 1e-6).all() and (high[~some] == 0).all()
    volume = maps["ACCAD_SidestepRight Map Volume"].data
    # one layer per orientation, stacked in order, symmetric about psi = 0
    heights = np.round([p.center.z for p in volume.polygons], 4)
    psi, covered = face_values(volume, "orientation"), face_values(volume, "covered")
    layers = [np.unique(psi[(heights == h) & covered]) for h in np.unique(heights)]
    assert all(len(layer) == 1 for layer in layers) and len(layers) > 2
    layers = np.concatenate(layers)
    assert np.all(np.diff(layers) > 0)
    np.testing.assert_allclose(layers, -layers[::-1], atol=1e-6)


def test_dark_blue_cells_are_valid_when_baked(addon, sample, bpy):
    """Random dark-blue cells of the walk and the right side step, deformed, baked and read
    back from Blender's evaluated pose: no IK shortfall, no leg collision, feet planted."""
    quality = submodule(addon, "core.quality")
    rng = np.random.default_rng(7)
    for blend, count in (("accad_walk.blend", 3), ("accad_sidestep_right.blend", 2)):
        obj = sample(blend)
        bpy.ops.mobility.analyze_clip()
        bpy.ops.mobility.coverage_map(kind="PLANAR")
        clip = obj.mobility.analysis.clip_name
        mesh = bpy.data.objects["%s Map Planar" % clip].data
        source = obj.animation_data.action
        names = [b.name for b in obj.data.bones]
        settings = quality.QualitySettings()
        dark = np.flatnonzero(face_values(mesh, "class") == 0)
        for f in rng.choice(dark, count, replace=False):
            params = {k: float(face_values(mesh, k)[f]) for k in ("stretch", "turn", "orientation")}
            bpy.ops.mobility.deform_clip(**params)
            result = obj.animation_data.action
            first, last = (round(v) for v in result.frame_range)
            frames = np.arange(first, last + 1)
            shortfall = {s: np.array(result["mobility_shortfall_" + s]) for s in "lr"}
            assert max(v.max() for v in shortfall.values()) < 1e-3, params
            out = pose_of(bpy, obj, result, frames)
            src = pose_of(bpy, obj, source, frames)
            drift = support_drift(src, out, names, contact_intervals(result, first), shortfall)
            assert drift < 1e-3, (params, drift)
            legs = {}
            for side, prefix in (("l", "Left"), ("r", "Right")):
                joints = [names.index(prefix + n) for n in ("UpLeg", "Leg", "Foot", "ToeBase")]
                legs[side] = out[:, joints, :3, 3]
            thigh = np.linalg.norm(legs["l"][0, 1] - legs["l"][0, 0])
            radii = (
                settings.thigh_radius * thigh,
                settings.shin_radius * thigh,
                settings.foot_radius * thigh,
            )
            for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (1, 0), (1, 2), (2, 1)):
                gap = quality.segment_distance(
                    legs["l"][:, a], legs["l"][:, a + 1], legs["r"][:, b], legs["r"][:, b + 1]
                )
                assert gap.min() > radii[a] + radii[b], (params, a, b)
            obj.animation_data.action = source  # the next cell starts from the source again
            obj.animation_data.action_slot = source.slots[0]


def test_blender_s_headless_egl_noise_is_kept_out_of_the_output(addon, capfd):
    """Lines Blender's C code writes to the process's stderr: its EGL complaints are dropped,
    anything else passes through."""
    import os

    import render_map

    with render_map.quiet_blender():
        os.write(2, b"EGL Error (0x3009): EGL_BAD_MATCH: Arguments are inconsistent\n")
        os.write(2, b"a real problem\n")
        os.write(1, b"00:09.198  render           | Saved: 'x.png'\nwrote x.png\n")
    out, err = capfd.readouterr()
    assert "EGL" not in err and "a real problem" in err
    assert "Saved:" not in out and "wrote x.png" in out
