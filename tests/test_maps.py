"""Coverage-quality maps in the scene, on disk, and checked against Blender: the undeformed
cell is dark blue on every sample, and dark-blue cells really are valid when baked."""

import json

import numpy as np
import pytest
from helpers import SAMPLE_BLENDS, contact_intervals, pose_of, submodule, support_drift

DARK_BLUE = (0.02, 0.11, 0.50)


def face_values(mesh, name):
    attr = mesh.attributes[name]
    kind = {"BOOLEAN": bool, "INT": np.int32, "FLOAT": np.float32}[attr.data_type]
    out = np.empty(len(attr.data), dtype=kind)
    attr.data.foreach_get("value", out)
    return out


def face_colours(mesh):
    attr = mesh.color_attributes["quality"]
    out = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color_srgb", out)
    return out.reshape(-1, 4)[::4]  # one corner per quad


def undeformed_face(addon, obj, map_obj):
    """The face of the cell the undeformed cycle ends in, from the map object's own geometry."""
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    end = controller.end_placement(0.0, 0.0, 0.0)[:2]
    centres = np.array([p.center[:2] for p in map_obj.data.polygons])
    return int(np.argmin(np.linalg.norm(centres - end, axis=1))), controller


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_undeformed_cell_is_dark_blue(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    assert bpy.ops.mobility.coverage_map(kind="PLANAR") == {"FINISHED"}
    map_obj = bpy.data.collections["Mobility Maps"].objects[
        "%s Map Planar" % obj.mobility.analysis.clip_name
    ]
    face, _ = undeformed_face(addon, obj, map_obj)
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
    # on the floor at the cycle's start: its ground frame, z = 0
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    start = controller.trajectory.matrices()[0]
    np.testing.assert_allclose(np.array(map_obj.matrix_world)[:2], start[:2], atol=1e-5)
    assert abs(map_obj.matrix_world.translation.z) < 1e-9
    # the stored parameters of a covered cell reach that cell
    covered = np.flatnonzero(face_values(mesh, "covered"))
    f = covered[len(covered) // 2]
    end = controller.end_placement(
        face_values(mesh, "stretch")[f],
        face_values(mesh, "turn")[f],
        face_values(mesh, "orientation")[f],
    )
    poly = mesh.polygons[int(f)]
    corners = np.array([mesh.vertices[v].co[:2] for v in poly.vertices])
    assert corners[:, 0].min() <= end[0] <= corners[:, 0].max()
    assert corners[:, 1].min() <= end[1] <= corners[:, 1].max()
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
    assert share.max() == pytest.approx(1.0) and share.min() >= 0.0
    volume = maps["ACCAD_SidestepRight Map Volume"].data
    heights = np.unique(np.round([p.center.z for p in volume.polygons], 4))
    assert len(heights) == 9  # psi from -60 to +60 degrees in 15 degree layers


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
