"""Coverage-quality maps: grids, rasterising, bins and files (core only, no bpy), then the
planar, orientation and volume maps of the sample clips."""

import json
import struct

import numpy as np
import pytest
from helpers import (
    MIRROR,
    SAMPLE_BLENDS,
    core,
    evaluated_placement,
    mirrored_bone_map,
    mirrored_clip,
    read_png,
    read_sample,
    submodule,
)

DEG = np.pi / 180


def fake_quality(classes, bad=None):
    quality = core("quality")
    classes = np.asarray(classes, dtype=np.int8)
    n = len(classes)
    zeros = np.zeros(n)
    fields = dict.fromkeys(quality.FIELDS, zeros)
    fields["classes"] = classes
    fields["error_frames"] = np.asarray(bad if bad is not None else zeros)
    return quality.SampleQuality(**fields)


# --- core only ------------------------------------------------------------------------------


def test_grid_puts_the_start_on_a_cell_centre_and_locates_points():
    grids = core("grid")
    grid = grids.MapGrid.around(np.array([[0.31, 1.2], [-0.4, 0.55]]), 0.05)
    x_min, x_max, y_min, y_max = grid.extent
    assert x_min < -0.4 and x_max > 0.31 and y_min < 0 and y_max > 1.2
    row, col, inside = grid.locate(np.array([0.0, 0.0]))
    assert inside
    np.testing.assert_allclose(grid.centres()[row, col], [0.0, 0.0], atol=1e-12)
    row, col, inside = grid.locate(np.array([[0.31, 1.2], [5.0, 0.0], [0.0, -5.0]]))
    assert inside.tolist() == [True, False, False]
    centre = grid.centres()[row[0], col[0]]
    assert np.all(np.abs(centre - [0.31, 1.2]) <= 0.025 + 1e-12)
    square = grids.MapGrid.square(np.array([[-1.0, 0.5], [1.0, 2.0]]), 32)
    assert square.shape == (32, 32)
    assert square.locate(np.array([[-1.0, 0.5], [1.0, 2.0], [0.0, 0.0]]))[2].all()


def test_rasterise_keeps_the_best_sample_of_each_cell():
    maps = core("maps")
    grid = core("grid").MapGrid(x0=0.0, y0=0.0, cell=1.0, rows=2, cols=3)
    ends = np.array(
        [
            [0.5, 0.5, 0.0],  # cell (0, 0): class 3
            [0.9, 0.9, 0.0],  # cell (0, 0): class 0, off centre
            [0.45, 0.55, 0.0],  # cell (0, 0): class 0, nearer the centre: kept
            [2.5, 1.5, 0.0],  # cell (1, 2): class 5
            [2.2, 1.2, 0.0],  # cell (1, 2): class 1 beats the collision
            [9.0, 9.0, 0.0],  # outside
        ]
    )
    quality = fake_quality([3, 0, 0, 5, 1, 0])
    stretch = np.arange(6) * 0.1
    turn = np.arange(6) * -0.1
    cells = maps.rasterise(grid, ends, quality, (stretch, turn))
    nc = core("quality").NOT_COVERED
    assert cells["classes"].tolist() == [[0, nc, nc], [nc, nc, 1]]
    assert cells["hits"].tolist() == [[3, 0, 0], [0, 0, 2]]
    assert cells["stretch"][0, 0] == pytest.approx(0.2) and cells["turn"][1, 2] == pytest.approx(
        -0.4
    )
    np.testing.assert_allclose(cells["reached"][1, 2], ends[4])
    assert np.isnan(cells["stretch"][0, 1]) and np.isnan(cells["reached"][0, 1]).all()


def test_orientation_bins():
    maps, grids = core("maps"), core("grid")
    shares = np.array([1.0, 0.95, 0.9, 0.8, 0.6, 0.3, 0.1, 0.0, np.nan])
    assert maps.orientation_bins(shares).tolist() == [0, 1, 1, 2, 3, 4, 5, 5, -1]
    # the fewer valid orientations, the worse the bin; only a full share is dark blue
    dense = np.linspace(0.0, 1.0, 1001)
    bins = maps.orientation_bins(dense)
    assert np.all(np.diff(bins) <= 0) and (bins == 0).tolist() == (dense == 1.0).tolist()
    assert set(bins.tolist()) == set(range(len(maps.ORIENTATION_COLOURS)))  # every bin is used
    limit = core("deform").ParameterLimits().orientation  # the sweep is the controller's range
    np.testing.assert_allclose(grids.ORIENTATION_SWEEP[[0, -1]], [-limit, limit])
    np.testing.assert_allclose(np.diff(grids.ORIENTATION_SWEEP), DEG)  # DESIGN: 1 degree
    assert np.abs(grids.VOLUME_ORIENTATIONS).max() <= limit
    # one colour table: the orientation bins reuse the class colours
    classes = core("png").CLASS_COLOURS
    assert all((classes == c).all(axis=-1).any() for c in maps.ORIENTATION_COLOURS)


def test_png_round_trip_and_structure():
    png = core("png")
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(7, 11, 4), dtype=np.uint8)
    data = png.png_bytes(image)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    assert struct.unpack(">II", data[16:24]) == (11, 7)
    np.testing.assert_array_equal(read_png(data), image)
    with pytest.raises(core("clip").MobilityError):
        png.png_bytes(image[..., :3])


def planar_from_cells(quality, classes):
    rows, cols = len(classes), len(classes[0])
    grid = core("grid").MapGrid(x0=-0.5, y0=-0.25, cell=0.25, rows=rows, cols=cols)
    classes = np.asarray(classes, dtype=np.int8)
    nan = np.full(classes.shape, np.nan)
    return core("maps").PlanarMap(
        grid=grid,
        orientation=0.0,
        stretch_range=(-0.5, 0.5),
        turn_range=(-1.0, 1.0),
        samples=(4, 4),
        settings=quality.QualitySettings(),
        classes=classes,
        stretch=nan,
        turn=nan,
        reached=np.full(classes.shape + (3,), np.nan),
        hits=np.zeros(classes.shape, dtype=int),
    )


def test_picture_shows_cells_forward_up_the_start_and_a_legend():
    quality = core("quality")
    nc = quality.NOT_COVERED
    cmap = planar_from_cells(quality, [[0, 7, nc, nc], [nc, nc, nc, 4]])
    image = core("png").map_image(cmap, scale=10)
    assert image.dtype == np.uint8 and image.shape[1] > 40 and image.shape[0] >= 20
    rgb = image[..., :3].astype(int)
    dark_blue = np.round(255 * core("png").CLASS_COLOURS[0, :3]).astype(int)
    green = np.round(255 * core("png").CLASS_COLOURS[4, :3]).astype(int)
    assert (rgb[15, 5] == dark_blue).all()  # row 0 (back) is drawn at the bottom
    assert (rgb[5, 35] == green).all()  # row 1 (forward), column 3 at the top right
    assert (rgb[5, 5] == 255).all()  # not covered: background
    # the start (0, 0), the corner of four cells at pixel (10, 20): a black arrow there
    assert (rgb[9:12, 18:23] == 0).all()
    # the legend: one swatch per class to the right of the map
    legend = rgb[:, 40:].reshape(-1, 3)
    for colour in np.round(255 * core("png").CLASS_COLOURS[:, :3]).astype(int):
        assert (legend == colour).all(axis=-1).any()


def test_picture_reads_alone_labels_marks_and_a_metre_scale():
    """Every legend swatch has its label written beside it, the start pose and the undeformed
    end are named, and a bar under the cells is as long as the length written beside it."""
    quality, png = core("quality"), core("png")
    nc = quality.NOT_COVERED
    cmap = planar_from_cells(quality, [[0, 7, nc, nc], [nc, nc, nc, 4]])  # 0.25 m cells
    image = png.map_image(cmap, scale=10, end=(0.25, 0.0))
    ink = (image[..., :3] == 0).all(axis=-1)
    rows, cols = 20, 40  # the cells' pixels (2 x 4 cells of 10 px)
    labels = [label for label, _ in cmap.legend()] + [png.EMPTY_LABEL]
    labels += [png.START_LABEL, png.END_LABEL]
    found = []
    for label in labels:  # each label drawn once, right of the cells
        mask = png.text_mask(label)
        hits = [
            (top, left)
            for top in range(image.shape[0] - mask.shape[0] + 1)
            for left in range(cols, image.shape[1] - mask.shape[1] + 1, 1)
            if ink[top, left : left + mask.shape[1]][mask[0]].all()
            and (ink[top : top + mask.shape[0], left : left + mask.shape[1]] == mask).all()
        ]
        assert len(hits) == 1, label
        found.append(hits[0])
    assert [t for t, _ in found] == sorted(t for t, _ in found)  # in legend order, top down
    # the scale: 40 px a metre (10 px per 0.25 m cell); the longest 1-2-5 length within half
    # the cells' width is 50 cm, 20 px
    bar_rows = [r for r in range(rows, image.shape[0]) if ink[r, :cols].sum() >= 20]
    assert bar_rows, "no scale bar under the cells"
    run = np.flatnonzero(ink[bar_rows[0], :cols])
    assert run[-1] - run[0] + 1 == 20
    mask = png.text_mask("50 cm")
    assert any(
        (ink[t : t + mask.shape[0], c : c + mask.shape[1]] == mask).all()
        for t in range(rows, image.shape[0] - mask.shape[0] + 1)
        for c in range(run[-1], image.shape[1] - mask.shape[1] + 1)
    )
    assert png.nice_length(0.7) == 0.5 and png.nice_length(3.0) == 2.0
    assert png.metre_label(2.0) == "2 m" and png.metre_label(0.05) == "5 cm"


def test_save_and_load_a_planar_map(tmp_path):
    mapfiles, quality = core("mapfiles"), core("quality")
    cmap = planar_from_cells(quality, [[0, 1, -1], [5, 7, 2]])
    cmap.metrics["ik_frames"] = np.arange(6.0).reshape(2, 3)
    paths = mapfiles.save_map(tmp_path / "maps" / "walk.npz", cmap, "ACCAD_Walk", "1.2.3")
    assert sorted(p.name for p in paths.values()) == ["walk.json", "walk.npz", "walk.png"]
    meta = json.loads(paths["json"].read_text())
    assert meta["clip"] == "ACCAD_Walk" and meta["addon_version"] == "1.2.3"
    assert meta["kind"] == "planar" and meta["classes"]["counts"][:3] == [1, 1, 1]
    assert meta["settings"]["ik_tolerance"] == quality.QualitySettings().ik_tolerance
    back, meta2 = mapfiles.load_map(tmp_path / "maps" / "walk")
    assert meta2 == meta and back.grid == cmap.grid and back.settings == cmap.settings
    np.testing.assert_array_equal(back.classes, cmap.classes)
    np.testing.assert_array_equal(back.metrics["ik_frames"], cmap.metrics["ik_frames"])
    image = read_png(paths["png"].read_bytes())
    np.testing.assert_array_equal(image, core("png").map_image(cmap))


# --- on the sample clips --------------------------------------------------------------------


def controller_of(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    return submodule(addon, "blender.analysis").build_controller(obj).controller


def dark_blue_y(cmap, valid):
    centres = cmap.grid.centres()
    return centres[..., 1][cmap.classes == valid], centres[..., 0][cmap.classes == valid]


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_the_undeformed_cell_is_dark_blue(addon, sample, bpy, blend):
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, blend)
    # the undeformed end, from Blender's own evaluated pose of the source's cycle
    obj, a = bpy.context.active_object, bpy.context.active_object.mobility.analysis
    end = evaluated_placement(bpy, obj, a.cycle_start, a.cycle_end, obj.mobility.bone_map)
    np.testing.assert_allclose(controller.end_placement(0.0, 0.0, 0.0), end, atol=1e-4)
    cmap = maps.planar_map(controller)
    row, col, inside = cmap.grid.locate(end[:2])
    assert inside and cmap.classes[row, col] == quality.VALID
    # the map is its own inverse table: a cell's parameters reach that cell, in that class
    rows, cols = np.nonzero(cmap.covered)
    pick = np.linspace(0, len(rows) - 1, 25).astype(int)
    s, phi = cmap.stretch[rows[pick], cols[pick]], cmap.turn[rows[pick], cols[pick]]
    reached = controller.end_placement(s, phi, 0.0)
    r, c, ok = cmap.grid.locate(reached[:, :2])
    assert ok.all() and (r == rows[pick]).all() and (c == cols[pick]).all()
    q = core("sampling").QualityModel(controller).evaluate(s, phi, 0.0)
    np.testing.assert_array_equal(q.classes, cmap.classes[rows[pick], cols[pick]])
    found = cmap.lookup(reached[:, 0], reached[:, 1])
    np.testing.assert_allclose(found["stretch"], s)


def test_a_mirrored_clip_gives_the_mirrored_map(addon, sample):
    """The ACCAD walk reflected in a vertical plane, left and right roles swapped (core only):
    its deformation is the mirror of the original's, end_placement(s, -phi, -psi) =
    mirror(end_placement(s, phi, psi)), and its planar map is the original's mirrored, class
    for class: the class at (x, y) is the original's at (-x, y)."""
    analysis, maps = submodule(addon, "core.analysis"), submodule(addon, "core.maps")
    Controller = submodule(addon, "core.controller").Controller
    clip, world, bone_map = read_sample(addon, sample, "accad_walk.blend")
    mirror = mirrored_clip(clip)
    world_m = submodule(addon, "core.clip").forward_kinematics(mirror)
    np.testing.assert_allclose(world_m, MIRROR @ world @ MIRROR, atol=1e-12)
    original = Controller(analysis.analyze_clip(clip, bone_map))
    mirrored = Controller(analysis.analyze_clip(mirror, mirrored_bone_map(bone_map)))
    assert (mirrored.analysis.cycle.start, mirrored.analysis.cycle.end) == (
        original.analysis.cycle.start,
        original.analysis.cycle.end,
    )
    rng = np.random.default_rng(5)
    s = rng.uniform(-0.5, 0.5, 50) * original.path_length
    phi, psi = rng.uniform(-1.5, 1.5, (2, 50))
    flip = np.array([-1.0, 1.0, -1.0])  # (x, y, theta) -> (-x, y, -theta)
    np.testing.assert_allclose(
        mirrored.end_placement(s, -phi, -psi), flip * original.end_placement(s, phi, psi),
        atol=1e-9,
    )  # fmt: skip
    a, b = maps.planar_map(original), maps.planar_map(mirrored)
    assert b.grid.cell == a.grid.cell and b.grid.shape == a.grid.shape
    row, col, inside = b.grid.locate(a.grid.centres() * [-1.0, 1.0])
    assert not a.covered[~inside].any()
    seen = np.full(a.classes.shape, core("quality").NOT_COVERED, dtype=a.classes.dtype)
    seen[inside] = b.classes[row[inside], col[inside]]
    mismatched = int((seen != a.classes).sum())
    print(
        "\nmirrored walk: %d of %d covered cells, %d mismatched"
        % (b.covered.sum(), a.covered.sum(), mismatched)
    )
    assert mismatched == 0 and b.covered.sum() == a.covered.sum()
    assert len(np.unique(a.classes[a.covered])) > 3  # a real map, not a uniform one


SCALE = 1.7


def scaled_maps(addon, sample, bpy):
    """Planar maps, with the default settings, of the ACCAD walk as it is and with its armature
    object scaled by SCALE."""
    maps = submodule(addon, "core.maps")
    out = []
    for k in (1.0, SCALE):
        obj = sample("accad_walk.blend")
        obj.scale = (k, k, k)
        bpy.context.view_layer.update()
        bpy.ops.mobility.analyze_clip()
        controller = submodule(addon, "blender.analysis").build_controller(obj).controller
        out.append(maps.planar_map(controller))
    return out


def test_scaling_the_character_scales_its_map(addon, sample, bpy):
    """Every length k times as large: the same classes cell for cell, every cell and extent
    k times as large (every threshold is relative to the character's leg)."""
    a, b = scaled_maps(addon, sample, bpy)
    assert b.grid.shape == a.grid.shape and b.samples == a.samples
    # Blender keeps the object's scale in single precision: 1.7 is 1.70000005.
    assert b.grid.cell == pytest.approx(SCALE * a.grid.cell, rel=1e-6)
    np.testing.assert_allclose(b.grid.extent, SCALE * np.array(a.grid.extent), rtol=1e-6)
    np.testing.assert_allclose(b.reached[..., :2], SCALE * a.reached[..., :2], atol=1e-6)
    np.testing.assert_allclose(b.stretch, SCALE * a.stretch, atol=1e-6)
    np.testing.assert_allclose(b.turn, a.turn, atol=1e-9)
    np.testing.assert_array_equal(b.classes, a.classes)


def test_the_forward_walk_covers_a_frontal_region(addon, sample, bpy):
    """Paper, Figure 3: the valid placements of a forward walk lie ahead, on both sides of the
    straight line, include longer and shorter steps, and the map shows both kinds of error."""
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, "accad_walk.blend")
    cmap = maps.planar_map(controller)
    y, x = dark_blue_y(cmap, quality.VALID)
    end = controller.end_placement(0.0, 0.0, 0.0)
    assert y.min() > 0  # all in front, none behind the start
    assert (x < end[0]).any() and (x > end[0]).any()
    assert (y < end[1]).any() and (y > end[1]).any()  # longer steps too, not only shorter
    counts = cmap.class_counts()
    assert (
        counts[quality.COLLISIONS_1 :].sum() > 0
        and counts[quality.ERRORS_1 : quality.COLLISIONS_1].sum() > 0
    )


def test_the_right_side_step_is_not_symmetric_front_to_back(addon, sample, bpy):
    """The paper's criteria (IK, continuity, collisions): the reach of a side step is lopsided.
    Our motion checks (issue 12) also take out compressed cells that end on tiptoe, on both
    sides, and leave it under a cell (0.9); they are measured apart."""
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    Request = submodule(addon, "core.grid").MapRequest
    controller = controller_of(addon, sample, bpy, "accad_sidestep_right.blend")
    off = {"speed_factor": 1e9, "knee_margin": 1e9, "heel_margin": 1e9, "yaw_margin": 1e9}
    off.update(heading_margin=1e9, crouch_margin=1e9, balance_tolerance=1e9)
    off.update(gait_balance_tolerance=1e9)
    cmap = maps.planar_map(controller, Request(settings=quality.QualitySettings(**off)))
    y, x = dark_blue_y(cmap, quality.VALID)
    end = controller.end_placement(0.0, 0.0, 0.0)
    assert end[0] > 0.5 and abs(end[1]) < 0.2  # a step to the right
    assert x.min() > 0 and (y > end[1]).any() and (y < end[1]).any()  # around the step
    ahead, behind = y.max() - end[1], end[1] - y.min()  # seen from the end (the black dot)
    assert abs(ahead - behind) > 2 * cmap.grid.cell


def test_orientation_map_and_volume_of_the_walk(addon, sample, bpy):
    maps, quality = submodule(addon, "core.maps"), submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, "accad_walk.blend")
    model = core("sampling").QualityModel(controller)
    psi = np.radians(np.arange(-75, 76, 5.0))
    Request = submodule(addon, "core.grid").MapRequest
    omap = maps.orientation_map(controller, Request(cells=12, orientations=psi), model=model)
    assert omap.grid.shape == (12, 12) and omap.sweep.shape == (12, 12, len(psi))
    covered = omap.covered
    assert 20 < covered.sum() < 144
    share = (omap.sweep == quality.VALID).mean(axis=-1)
    np.testing.assert_allclose(omap.valid_share[covered], share[covered])
    assert (omap.sweep[~covered] == quality.NOT_COVERED).all()
    assert np.isnan(omap.valid_share[~covered]).all()
    # the undeformed end's cell: psi = 0 is valid there, and so is a range around it
    row, col, _ = omap.grid.locate(controller.end_placement(0.0, 0.0, 0.0)[:2])
    zero = int(np.argmin(np.abs(psi)))
    assert omap.sweep[row, col, zero] == quality.VALID and omap.valid_share[row, col] > 0.1
    # each cell's lowest and highest valid orientation (issue 24), from its own sweep
    lowest, highest = omap.valid_range()
    assert lowest[row, col] < 0 < highest[row, col]
    some = np.isfinite(lowest)
    valid = omap.sweep == quality.VALID
    for r, c in zip(*np.nonzero(some)):
        np.testing.assert_allclose(
            [lowest[r, c], highest[r, c]], psi[valid[r, c]][[0, -1]], atol=1e-12
        )
    assert (~some[covered] == (omap.valid_share[covered] == 0)).all()
    # a walk cannot turn its facing by 75 degrees in one cycle, but its own end does best
    assert omap.valid_share[row, col] >= np.median(omap.valid_share[covered])

    volume = maps.volume_map(
        controller, Request(orientations=np.radians([-30.0, 0.0, 30.0]), samples=(21, 41)), model
    )
    flat = maps.planar_map(controller, Request(grid=volume.grid, samples=(21, 41)), model)
    assert volume.classes.shape == (3,) + volume.grid.shape
    np.testing.assert_array_equal(volume.layers[1].classes, flat.classes)
    # end yaw = the undeformed one + turn + orientation
    top, cov = volume.layers[2], flat.covered
    yaw = (top.reached[..., 2] - top.turn) - (flat.reached[..., 2] - flat.turn)
    np.testing.assert_allclose(yaw[cov], 30 * DEG)
    assert (top.covered == cov).all()


def test_maps_save_and_load_with_their_metadata(addon, sample, bpy, tmp_path):
    maps, mapfiles = submodule(addon, "core.maps"), submodule(addon, "core.mapfiles")
    Request = submodule(addon, "core.grid").MapRequest
    controller = controller_of(addon, sample, bpy, "accad_sidestep_right.blend")
    cmap = maps.planar_map(controller, Request(samples=(24, 48)))
    paths = mapfiles.save_map(tmp_path / "side", cmap, "ACCAD_SidestepRight", "0.1.0", controller)
    meta = json.loads(paths["json"].read_text())
    assert meta["undeformed_end"][0] > 0.5  # a step to the right
    # the map samples exactly the parameters the controller accepts
    limits = submodule(addon, "core.deform").ParameterLimits()
    assert meta["stretch_range_m"] == pytest.approx(limits.stretch_range(controller.path_length))
    assert meta["turn_range_rad"] == pytest.approx([-limits.turn, limits.turn])
    assert meta["samples"] == [24, 48] and meta["fps"] == controller.clip.fps
    back, _ = mapfiles.load_map(paths["npz"])
    np.testing.assert_array_equal(back.classes, cmap.classes)
    for name, values in cmap.metrics.items():
        np.testing.assert_array_equal(back.metrics[name], values)
    np.testing.assert_array_equal(back.stretch, cmap.stretch)
    image = read_png(paths["png"].read_bytes())
    assert image.shape[0] >= cmap.grid.rows and image.shape[1] > cmap.grid.cols
    volume = maps.volume_map(
        controller, Request(orientations=np.radians([0.0, 20.0]), samples=(12, 24))
    )
    mapfiles.save_map(tmp_path / "vol", volume, "ACCAD_SidestepRight", "0.1.0")
    back, meta = mapfiles.load_map(tmp_path / "vol.json")
    assert meta["kind"] == "volume" and back.classes.shape == volume.classes.shape
    np.testing.assert_array_equal(back.classes, volume.classes)
    omap = maps.orientation_map(
        controller, Request(cells=8, orientations=np.radians([-10.0, 0.0, 10.0]))
    )
    mapfiles.save_map(tmp_path / "orient", omap, "ACCAD_SidestepRight", "0.1.0")
    back, meta = mapfiles.load_map(tmp_path / "orient")
    assert meta["kind"] == "orientation" and len(meta["bins"]["labels"]) == 6
    np.testing.assert_array_equal(back.bins, omap.bins)


def test_the_planar_map_covers_exactly_what_the_controller_accepts(addon, sample, bpy):
    """The map is the controller's inverse table: every placement the deformation limits allow
    lands on a covered cell, and every covered cell is a placement the controller accepts."""
    maps = submodule(addon, "core.maps")
    limits = submodule(addon, "core.deform").ParameterLimits()
    controller = controller_of(addon, sample, bpy, "accad_walk.blend")
    cmap = maps.planar_map(controller)
    lo, hi = limits.stretch_range(controller.path_length)
    assert cmap.stretch_range == pytest.approx((lo, hi))
    assert cmap.turn_range == pytest.approx((-limits.turn, limits.turn))
    rng = np.random.default_rng(3)
    s = rng.uniform(lo, hi, 400)
    phi = rng.uniform(-limits.turn, limits.turn, 400)
    ends = controller.end_placement(s, phi, 0.0)
    assert cmap.lookup(ends[:, 0], ends[:, 1])["covered"].all()
    rows, cols = np.nonzero(cmap.covered)
    stretch, turn = cmap.stretch[rows, cols], cmap.turn[rows, cols]
    # cells reached from exactly on the box's faces are left out: the solver's strict bounds
    # check there is a matter of rounding
    inner = (np.abs(turn) < limits.turn - 1e-9) & (stretch > lo + 1e-9) & (stretch < hi - 1e-9)
    assert inner.mean() > 0.9
    solved = controller.solve_placement(cmap.reached[rows, cols][inner], limits)
    assert solved.reachable.all()
