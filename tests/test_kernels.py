"""The optional compiled kernels (core.kernels, numba) give the numpy route's results: each
kernel against its numpy function on random arrays, and the maps of sample clips class by class
and count by count. Skipped where numba is not installed (the default zip and environments);
``python3 scripts/dev.py test`` runs it in the ``kernels`` environment (.venv-numba), or alone:
``.venv-numba/bin/python -m pytest tests/test_kernels.py``."""

import numpy as np
import pytest
from helpers import core, submodule

pytest.importorskip("numba")

DEG = np.pi / 180
# the sample clips the maps are compared on: a walk, a side step, a start and a stop (rests,
# where balance is judged), and the turn
CLIPS = [
    "accad_walk.blend",
    "accad_sidestep_right.blend",
    "accad_stand_to_walk.blend",
    "accad_walk_to_stand.blend",
    "accad_turn_left_90.blend",
]


def both_routes(kernels, fn):
    """(numpy route's result, compiled kernels' result) of fn()."""
    assert kernels.wait(900), kernels.status()  # compiling takes 80 s of a core here
    kernels.enable(False)
    try:
        plain = fn()
    finally:
        kernels.enable(True)
    assert kernels.ready()
    return plain, fn()


def assert_same_quality(quality, plain, fused):
    """Every count and class of two SampleQuality equal, the other results to rounding."""
    for name in quality.FIELDS:
        x, y = getattr(plain, name), getattr(fused, name)
        if name.endswith("_frames") or name == "classes":
            np.testing.assert_array_equal(y, x, err_msg=name)
        else:
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9, err_msg=name)


def test_each_kernel_gives_its_numpy_function(tmp_path):
    kernels, cf = core("kernels"), core("_cf")
    legs, quality, ik = core("legs"), core("quality"), core("ik")
    kernels.start(str(tmp_path), background=True)
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(3, 3, 5, 7)), rng.normal(size=(3, 3, 1, 7))  # a constant over samples
    u, v = rng.normal(size=(3, 5, 7)), rng.normal(size=(3,))
    c, s = np.cos(rng.normal(size=(5, 7))), np.sin(rng.normal(size=(5, 7)))
    angle = np.maximum(rng.normal(size=(5, 7)), 0.0)
    rise, fall = rng.uniform(0.05, 0.3, 6), rng.uniform(0.05, 0.3, 6)
    d1, d2, r = rng.normal(size=(3, 5, 7)), rng.normal(size=(3, 1, 7)), rng.normal(size=(3, 5, 7))
    d2[:, 0, 3] = 0.0  # a point against a segment
    parent = rng.normal(size=(3, 3, 1, 7))

    def run():
        return [
            cf.mm(a, b),
            cf.mtm(b, a),
            cf.mv(a, u),
            cf.cross(u, v),
            cf.rodrigues(cf.normalize(u), c, s),
            legs._envelope(angle, *legs._summed_rates(rise, fall, angle.shape[-1])),
            quality.segment_distance(r, r + d1, np.zeros(3)[:, None, None], d2),
            ik.aligning_rotation_cf(u, v[:, None, None], d1, cf.normalize(cf.cross(d1, u))),
            np.stack(core("sampling").joint_changes(parent, a, b, a)),
            cf.partial_rotation_cf(cf.rodrigues(cf.normalize(u), c, s), angle),
            # a reach past full extension too (the soft zone), with lengths per frame
            *ik.solve_two_bone_cf(
                v[:, None, None],
                np.full((1, 7), 0.45),
                np.full((1, 7), 0.4),
                angle[:1] + 0.5,
                cf.normalize(d2),
                0.8 * d1,
            ),
        ]

    plain, compiled = both_routes(kernels, run)
    for x, y in zip(plain, compiled):
        assert x.shape == y.shape
        np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("blend", CLIPS)
def test_maps_are_the_same_with_the_kernels(addon, sample, bpy, blend):
    maps, kernels = submodule(addon, "core.maps"), submodule(addon, "core.kernels")
    Request = submodule(addon, "core.grid").MapRequest
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    sampling = submodule(addon, "core.sampling")
    psi = np.radians(np.arange(-75, 76, 5.0))

    def run():
        model = sampling.QualityModel(controller)
        return (
            maps.planar_map(controller, Request(samples=(48, 48)), model),
            maps.orientation_map(controller, Request(cells=12, orientations=psi), model),
            maps.volume_map(controller, Request(orientations=[-45 * DEG, 30 * DEG]), model),
        )

    plain, compiled = both_routes(kernels, run)
    planar, orientation, volume = plain
    for a, b in zip((planar, *volume.layers), (compiled[0], *compiled[2].layers)):
        np.testing.assert_array_equal(b.classes, a.classes)
        for name, values in a.metrics.items():
            if name.endswith("_frames"):  # every count, cell by cell
                np.testing.assert_array_equal(b.metrics[name], values, err_msg=name)
            else:
                np.testing.assert_allclose(b.metrics[name], values, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(compiled[1].sweep, orientation.sweep)
    np.testing.assert_array_equal(compiled[1].bins, orientation.bins)
    # the maps say something: several classes, and the kernels did run
    assert len(np.unique(planar.classes[planar.covered])) >= 3
    assert kernels.ready()


@pytest.mark.parametrize("blend", ["accad_walk.blend", "accad_walk_to_stand.blend"])
def test_compiled_leg_solve_and_quality_give_the_numpy_route(addon, sample, bpy, blend):
    """The compiled kernels (``leg_solve``: the leg IK sample by sample; ``quality``: the path,
    both legs, their capsules, balance and every other metric in one pass per sample, and its
    classes alone, which skips the errors of colliding samples) against the numpy route on
    random deformations across the whole range, orientations too: the solved legs and their
    balance distances (m) to rounding, every count and class equal, sample by sample."""
    kernels, sampling = submodule(addon, "core.kernels"), submodule(addon, "core.sampling")
    quality = submodule(addon, "core.quality")
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    ranges = submodule(addon, "core.grid").MapRequest().ranges(controller.path_length)
    rng = np.random.default_rng(7)
    params = [rng.uniform(*r, 300) for r in ranges] + [rng.uniform(-75, 75, 300) * DEG]

    def run():
        model = sampling.QualityModel(controller)
        legs = model.solve(*params)
        measured = model.measure(*params), model.measure_classes(*params)
        return legs, model.balance(legs), measured, model

    (plain, plain_b, (plain_q, plain_c), model), compiled = both_routes(kernels, run)
    fused, fused_b, (fused_q, fused_c), _ = compiled
    assert plain.packed is None and fused.packed is not None  # the compiled route did run
    for a, b in zip(plain.legs, fused.legs):
        for name in ("knee", "ankle", "target", "shortfall", "thigh", "shin", "foot"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-12)
    # balance: judged on the double supports only (-inf elsewhere), metres to rounding
    judged = np.isfinite(plain_b)
    np.testing.assert_array_equal(judged, np.broadcast_to(model.judged, plain_b.shape))
    np.testing.assert_array_equal(np.isfinite(fused_b), judged)
    np.testing.assert_allclose(fused_b[judged], plain_b[judged], rtol=0, atol=1e-12)
    assert judged.any() and (plain_b[judged] > 0).any() and (plain_b[judged] < 0).any()
    assert_same_quality(quality, plain_q, fused_q)
    np.testing.assert_array_equal(plain_c, plain_q.classes)
    np.testing.assert_array_equal(fused_c, plain_q.classes)
    # where classes alone stop counting collisions, and stop measuring errors
    assert (kernels.COLLISION_CAP, kernels.ERROR_CAP) == (quality.COLLISION_CAP, quality.ERROR_CAP)
    early = (plain_q.error_frames >= quality.ERROR_CAP) & (plain_q.collision_frames == 0)
    assert early.any()  # classes alone stopped early on some samples
    assert len(np.unique(plain_q.classes)) >= 3  # the samples say something
    assert (plain_q.collision_frames > 0).any()  # classes alone skipped some samples' errors
    # the legs are solved ``LANES`` samples side by side, the last group padded: a sample's
    # results are the same bit for bit in any group, alone, first or last
    for part in (slice(0, 1), slice(5, 12), slice(290, 300)):
        alone = model.measure(*(p[part] for p in params))
        for name in quality.FIELDS:
            np.testing.assert_array_equal(
                getattr(alone, name), getattr(fused_q, name)[part], err_msg=name
            )


def test_the_lanes_wrap_is_the_wrap():
    """``kernels._wrap_near`` (no remainder, for the lanes' loops) gives ``_wrap``'s numbers
    bit for bit on [-2 pi, 2 pi], the ends and the wrap's own edges among them."""
    kernels = core("kernels")
    rng = np.random.default_rng(3)
    edges = np.array([-2, -1.5, -1, -0.5, 0, 0.5, 1, 1.5, 2]) * np.pi
    angles = np.concatenate(
        [rng.uniform(-2 * np.pi, 2 * np.pi, 20000), edges, np.nextafter(edges, 0), [-0.0]]
    )
    angles = angles[np.abs(angles) <= 2 * np.pi]
    near = np.array([kernels._wrap_near(float(a)) for a in angles])
    wrap = np.array([kernels._wrap(float(a)) for a in angles])
    np.testing.assert_array_equal(near.view(np.int64), wrap.view(np.int64))


def test_a_capsule_pair_is_left_out_only_where_it_cannot_matter():
    """``kernels._pair_near`` leaves a pair out by its boxes or by the segments' separation
    along the line between their midpoints, lower bounds of their distance: on random segments
    (crossing, parallel, points, at scales from centimetres to metres) with floors just below,
    at and above their exact margin, a pair left out has its margin at the floor or above, and
    one measured has the exact one (``_pair_gap`` against ``quality.segment_distance``)."""
    kernels, quality = core("kernels"), core("quality")
    rng = np.random.default_rng(3)
    lane = 5  # a lane of the flat scratch, the others left zero

    def segment(at, p, d):  # ``kernels._put_segment``'s layout: start, direction, |d|^2, box
        rows = np.concatenate([p, d, [d @ d], np.minimum(p, p + d), np.maximum(p, p + d)])
        seg[(at + np.arange(kernels.C_GAP)) * kernels.LANES + lane] = rows

    left_out = 0
    for n in range(3000):
        scale = 10.0 ** rng.uniform(-2, 1)
        p1, d1 = rng.normal(size=3) * scale, rng.normal(size=3) * scale * rng.uniform()
        d2 = [d1 * rng.uniform(-2, 2), np.zeros(3), rng.normal(size=3) * scale][n % 3]
        p2 = p1 + (rng.normal(size=3) * scale * rng.uniform(0, 2) if n % 4 else 0.5 * (d1 - d2))
        exact = float(
            quality.segment_distance(*(v[:, None] for v in (p1, p1 + d1, p2, p2 + d2)))[0]
        )
        radii = rng.uniform(0, 0.3) * scale
        seg = np.zeros(kernels.C_SEG * kernels.LANES)
        segment(0, p1, d1)  # the left thigh against the right foot
        segment(5 * kernels.C_GAP, p2, d2)
        gap = kernels._pair_gap(seg, 0, 2, np.uint64(lane))
        assert gap == pytest.approx(exact, abs=1e-12 * scale)
        for floor in (exact - radii - 1e-10 * scale, exact - radii, rng.uniform(-1, 1) * scale):
            if not kernels._pair_near(seg, 0, 2, radii, floor, np.uint64(lane)):
                left_out += 1
                assert exact - radii >= floor
    assert left_out > 1000  # (the bounds do leave pairs out)


STRICT = {  # every pose check at the capture's own range, so each kind of frame is counted
    "knee_margin": 0.0,
    "yaw_margin": 0.0,
    "heading_margin": 0.0,
    "heel_margin": 0.0,
    "crouch_margin": 0.0,
    "continuity_margin": 60 * DEG,
}


@pytest.mark.parametrize("blend", ["accad_walk.blend", "cmu_walk.blend"])
def test_every_kind_of_frame_is_counted_as_the_numpy_route_counts_it(addon, sample, bpy, blend):
    """The compiled quality pass, its lanes of samples side by side, against the numpy route
    under limits tight enough that every kind of frame error occurs (knees, twists, heading,
    heel, crouch, continuity, speed, balance, collisions, IK): on random deformations, every
    count per sample equal, the other results to rounding, and the classes alone equal; over a
    sample count that leaves the last group of lanes part full."""
    kernels, sampling = submodule(addon, "core.kernels"), submodule(addon, "core.sampling")
    quality = submodule(addon, "core.quality")
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    ranges = submodule(addon, "core.grid").MapRequest().ranges(controller.path_length)
    rng = np.random.default_rng(11)
    count = 7 * kernels.LANES + 5
    params = [rng.uniform(*r, count) for r in ranges] + [rng.uniform(-75, 75, count) * DEG]
    settings = quality.QualitySettings(**STRICT)

    def run():
        model = sampling.QualityModel(controller, settings)
        return model.measure(*params), model.measure_classes(*params)

    (plain, plain_classes), (fused, fused_classes) = both_routes(kernels, run)
    assert_same_quality(quality, plain, fused)
    np.testing.assert_array_equal(fused_classes, plain.classes)
    np.testing.assert_array_equal(plain_classes, plain.classes)
    kinds = ("ik", "knee", "heel", "yaw", "crouch", "heading", "speed", "balance", "collision")
    for kind in kinds:  # the limits do catch each kind of error on some sample
        assert getattr(plain, kind + "_frames").any(), kind
