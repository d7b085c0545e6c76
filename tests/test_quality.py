"""Quality metrics: synthetic geometry and shortfalls (core only, no bpy), then the legs-only
route against the controller's own leg IK and the defaults on every sample clip."""

import numpy as np
import pytest
from helpers import SAMPLE_BLENDS, core, submodule

DEG = np.pi / 180


def soa(points):
    """(..., 3) points -> component-first (3, ...)."""
    return np.moveaxis(np.asarray(points, dtype=float), -1, 0)


def brute_distance(p1, q1, p2, q2, n=4001):
    """Dense points on the first segment, each projected exactly onto the second."""
    a = p1 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - p1)
    d = q2 - p2
    t = np.clip((a - p2) @ d / max(d @ d, 1e-300), 0.0, 1.0)
    return np.linalg.norm(a - (p2 + t[:, None] * d), axis=-1).min()


# --- geometry, classes, synthetic metrics ---------------------------------------------------


@pytest.mark.parametrize(
    "segments, expected",
    [
        (((0, 0, 0), (1, 0, 0), (0, 0.3, 0), (1, 0.3, 0)), 0.3),  # parallel, side by side
        (((0, 0, 0), (1, 0, 0), (0.5, -1, 0.2), (0.5, 1, 0.2)), 0.2),  # crossing above
        (((0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)), 1.0),  # collinear, end to end
        (((0, 0, 0), (1, 0, 0), (1.3, 0.4, 0), (1.3, 0.4, 0)), 0.5),  # a point past the end
        (((0, 0, 0), (0, 0, 0), (0, 0, 0.25), (0, 0, 0.25)), 0.25),  # two points
        (((0, 0, 0), (1, 0, 0), (0.2, 0.1, 0), (0.8, 0.1, 0)), 0.1),  # overlapping parallel
    ],
)
def test_segment_distance_known_cases(segments, expected):
    quality = core("quality")
    got = quality.segment_distance(*(soa(p) for p in segments))
    assert got == pytest.approx(expected, abs=1e-12)


def test_segment_distance_matches_brute_force_on_random_pairs():
    quality = core("quality")
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(200, 4, 3))
    pts[:20, 1] = pts[:20, 0]  # some degenerate segments
    pts[20:40, 3] = pts[20:40, 2] + 1e-3 * (pts[20:40, 1] - pts[20:40, 0])  # near-parallel
    got = quality.segment_distance(*(soa(pts[:, k]) for k in range(4)))
    expected = [brute_distance(*p) for p in pts]
    np.testing.assert_allclose(got, expected, atol=1e-5)  # brute force resolution
    assert np.all(got <= np.array(expected) + 1e-12)  # never above a sampled pair


def test_capsules_at_a_known_distance_collide_or_not():
    quality = core("quality")
    radii = np.array([[0.05, 0.04, 0.03], [0.05, 0.04, 0.03]])
    gaps = np.array([0.2, 0.079, 0.081, 0.071, 0.05])  # shin-shin radii sum 0.08
    n = len(gaps)

    def leg(x):
        hip = np.stack([x, np.zeros(n), np.ones(n)])
        knee = np.stack([x, np.zeros(n), 0.5 * np.ones(n)])
        ankle = np.stack([x, np.zeros(n), 0.1 * np.ones(n)])
        tip = ankle + np.array([0.0, 0.15, -0.1])[:, None]
        return {"thigh": (hip, knee), "shin": (knee, ankle), "foot": (ankle, tip)}

    left = {k: tuple(p[:, None, :] for p in v) for k, v in leg(np.zeros(n)).items()}
    right = {k: tuple(p[:, None, :] for p in v) for k, v in leg(gaps).items()}
    collide, clearance = quality.collisions(left, right, radii, (("shin", "shin"),))
    assert collide[0].tolist() == [False, True, False, True, True]
    np.testing.assert_allclose(clearance, gaps.min() - 0.08)
    collide, clearance = quality.collisions(left, right, radii, (("thigh", "thigh"),))
    assert collide[0].tolist() == [False, True, True, True, True]  # thighs: 0.10


def test_a_known_shortfall_gives_the_expected_ik_frames():
    quality = core("quality")
    tol = quality.QualitySettings().ik_tolerance
    assert tol == quality.IK_TOLERANCE  # one tolerance: maps and the bake report
    shortfall = np.zeros((2, 10, 2))
    shortfall[0, 2, 0] = 2.0 * tol  # over the default
    shortfall[0, 3, 1] = 1.1 * tol
    shortfall[0, 3, 0] = 3.0 * tol  # same frame, both legs: one frame
    shortfall[0, 5, 1] = 0.9 * tol  # under
    shortfall[1, :, 1] = 1.01 * tol  # every frame, just over
    bad, total, worst = quality.ik_errors(shortfall, tol)
    assert bad.sum(axis=-1).tolist() == [2, 10]
    np.testing.assert_allclose(total, [7.0 * tol, 10.1 * tol])
    np.testing.assert_allclose(worst, [3.0 * tol, 1.01 * tol])


def test_continuity_counts_frames_over_each_joints_limit():
    quality = core("quality")
    limits = [0.1, 0.2]
    hip = np.array([[0.05, 0.12, 0.05, 0.05], [0.0, 0.0, 0.0, 0.0]])  # (S, N-1)
    knee = np.array([[0.15, 0.15, 0.25, 0.15], [0.0, 0.0, 0.0, 0.5]])
    jump, excess = quality.continuity_errors([hip, knee], limits)
    assert jump.tolist() == [[False, False, True, True, False], [False] * 4 + [True]]
    np.testing.assert_allclose(excess, [0.05, 0.3])


def test_skate_is_the_slide_from_the_plant_on_contact_frames():
    quality = core("quality")
    n, fps = 20, 30.0
    contact = np.zeros(n, dtype=bool)
    contact[2:12] = True
    anchors = np.where(np.arange(n) < 12, 2, 15)
    target = np.zeros((2, 2, n))
    ankle = np.zeros((2, 2, n))
    ankle[0, 1] = np.where(contact, 0.003 * np.arange(n), 0.5)  # 9 cm/s: under 10 cm/s
    ankle[0, 0] = np.where(contact, 0.004 * np.arange(n), 0.5)  # 12 cm/s: over
    yaw = np.full((2, n), 0.7)  # a turn of the body frame does not change speeds
    worst, fast, held = quality.foot_skate(ankle, target, yaw, contact, anchors, fps, 0.1)
    assert held == 9
    np.testing.assert_allclose(worst, [0.044, 0.033])
    assert fast.tolist() == [9, 0]
    # at 120 fps the same slide in metres per second gives the same ratio
    worst, fast, held = quality.foot_skate(ankle / 4, target, yaw, contact, anchors, 120.0, 0.1)
    assert fast.tolist() == [9, 0]


def test_classes_follow_the_paper_and_collisions_win():
    quality = core("quality")
    errors = np.array([0, 1, 2, 3, 7, 0, 5, 0, 0, 2])
    collisions = np.array([0, 0, 0, 0, 0, 1, 1, 2, 3, 9])
    assert quality.classify(errors, collisions).tolist() == [0, 1, 2, 3, 3, 4, 4, 5, 6, 7]
    assert quality.classify(errors, collisions).dtype == np.int8
    colours = core("png").class_colours(np.array([[0, 7, quality.NOT_COVERED]]))
    assert colours.shape == (1, 3, 4)
    assert colours[0, 2, 3] == 0.0 and colours[0, 0, 3] == 1.0  # not covered: transparent
    blue, red = colours[0, 0], colours[0, 1]
    assert blue[2] > blue[0] and red[0] > red[2]  # dark blue and red
    # one label and one colour per class classify can give
    assert (
        len(quality.CLASS_LABELS) == len(core("png").CLASS_COLOURS) == quality.classify(0, 99) + 1
    )


def test_settings_validate_and_round_trip():
    quality = core("quality")
    s = quality.QualitySettings(radii=(0.06, 0.04, 0.03), collision_pairs=(("foot", "foot"),))
    assert quality.QualitySettings.from_dict(s.to_dict()) == s
    assert quality.QualitySettings.from_dict(quality.QualitySettings().to_dict()) == (
        quality.QualitySettings()
    )
    clip = core("clip")
    for bad in (
        {"ik_tolerance": -1.0},
        {"radii": (0.1, 0.1)},
        {"collision_pairs": (("thigh", "arm"),)},
        {"chunk": 0},
    ):
        with pytest.raises(clip.MobilityError):
            quality.QualitySettings(**bad)


# --- on the sample clips --------------------------------------------------------------------


def controller_of(addon, sample, bpy, blend):
    obj = sample(blend)
    bpy.ops.mobility.analyze_clip()
    return submodule(addon, "blender.analysis").build_controller(obj).controller


def params(controller, count, seed=0):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.6, 0.6, count) * controller.path_length
    return s, rng.uniform(-90, 90, count) * DEG, rng.uniform(-75, 75, count) * DEG


def rotations(m):
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


@pytest.mark.parametrize("blend", ["accad_walk.blend", "accad_sidestep_right.blend"])
def test_legs_only_route_matches_the_controllers_leg_ik(addon, sample, bpy, blend):
    """The body frame's inputs to the one leg IK (plants by complex numbers, the plant's twist,
    the original leg as the carried one) and its outputs (points, joint-local rotations) give
    what enforce_leg gives on the deformed clip."""
    legs_mod = submodule(addon, "core.legs")
    controller = controller_of(addon, sample, bpy, blend)
    model = submodule(addon, "core.sampling").QualityModel(controller)
    p = params(controller, 48)
    got = model.solve(*p)
    delta, _ = controller.deltas(*p)
    to_body = np.linalg.inv(delta)
    sk = controller.clip.skeleton
    for k, chain in enumerate(controller.chains):
        ref = legs_mod.enforce_leg(
            controller.world,
            delta,
            chain,
            controller.anchors[chain.side],
            controller.phases.weights[chain.side],
            controller.timing[chain.side],
        )
        body = to_body[..., None, :, :] @ ref.world
        leg = got.legs[k]
        segments = model.segments(got, k)
        # the same IK, in another frame: rounding apart, but for the knee of a straight leg
        # (the square root of rounding errors, some 1e-8)
        np.testing.assert_allclose(soa(body[..., 0, :3, 3]), segments["thigh"][0], atol=1e-6)
        for i, name in ((1, "knee"), (2, "ankle")):
            np.testing.assert_allclose(body[..., i, :3, 3], getattr(leg, name), atol=1e-6)
        tip = body[..., 3, :3, 3] + sk.lengths[chain.toe] * body[..., 3, :3, 1]
        np.testing.assert_allclose(soa(tip), segments["foot"][1], atol=1e-9)
        target = np.einsum("...ij,...j->...i", to_body[..., :3, :3], ref.target)
        np.testing.assert_allclose(target + to_body[..., :3, 3], leg.target, atol=1e-9)
        np.testing.assert_allclose(ref.shortfall, leg.shortfall, atol=1e-9)
        parent = delta @ controller.world[:, sk.parents[chain.thigh]]
        got_local = [np.moveaxis(m, (0, 1), (-2, -1)) for m in model.local_rotations(got, k)]
        chain_rot = [rotations(parent)] + [rotations(ref.world[..., j, :, :]) for j in range(3)]
        for j in range(3):
            local = np.swapaxes(chain_rot[j], -1, -2) @ chain_rot[j + 1]
            np.testing.assert_allclose(local, got_local[j], atol=1e-6)
    # the IK frames are those of the full pose's shortfalls, and the samples do fail
    q = model.evaluate(*p)
    shortfall = controller.pose(*p).shortfall
    expected = (shortfall > model.settings.ik_tolerance).any(axis=-1).sum(axis=-1)
    np.testing.assert_array_equal(q.ik_frames, expected)
    assert q.ik_frames.max() > 0 and q.collision_frames.max() > 0


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_the_undeformed_clip_is_fully_valid_with_the_defaults(addon, sample, bpy, blend):
    quality = submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, blend)
    model = submodule(addon, "core.sampling").QualityModel(controller)
    q = model.evaluate(0.0, 0.0, 0.0)
    assert int(q.classes) == quality.VALID
    assert q.ik_frames == 0 and q.continuity_frames == 0 and q.collision_frames == 0
    assert q.ik_error_sum < 1e-9 and q.skate_max < 1e-9 and q.continuity_excess == 0
    assert q.clearance > 0  # the original's capsules keep clear of each other
    # the continuity limits start from the original's own largest joint change, measured here
    # on the (Blender-checked) world matrices: the hip, knee and ankle rotations relative to
    # their parents, angle from each frame to the next
    rot = rotations(controller.world)
    parents = controller.clip.skeleton.parents
    for k, chain in enumerate(controller.chains):
        for j, bone in enumerate((chain.thigh, chain.shin, chain.foot)):
            local = np.swapaxes(rot[:, parents[bone]], -1, -2) @ rot[:, bone]
            step = np.swapaxes(local[:-1], -1, -2) @ local[1:]
            cos = (np.trace(step, axis1=-2, axis2=-1) - 1) / 2
            largest = np.arccos(np.clip(cos, -1, 1)).max()
            assert model.original_max_change[k, j] == pytest.approx(largest, abs=1e-6)
    assert np.all(model.change_limit > model.original_max_change)


@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_the_undeformed_clip_is_within_its_own_pose_ranges(addon, sample, bpy, blend):
    """Without margins, the capture's own poses are within its own ranges ("beyond the
    capture's own range by more than the margin"): its extremes, which are the limits, are
    not beyond them by rounding."""
    quality = submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, blend)
    settings = quality.QualitySettings(
        heel_margin=0.0, yaw_margin=0.0, crouch_margin=0.0, heading_margin=0.0
    )
    model = submodule(addon, "core.sampling").QualityModel(controller, settings)
    q = model.evaluate(0.0, 0.0, 0.0)
    assert (q.heel_frames, q.yaw_frames, q.crouch_frames, q.heading_frames) == (0, 0, 0, 0)


def test_metrics_on_deformations_of_the_walk(addon, sample, bpy):
    quality = submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, "accad_walk.blend")
    length = controller.path_length
    model = submodule(addon, "core.sampling").QualityModel(controller)
    cases = {
        # -0.3 x the path folds the stance knee 38 deg beyond the capture's: a crouch (2 frames)
        "shorter": (-0.25 * length, 0.0, 0.0),
        "left turn": (0.0, 30 * DEG, 0.0),
        "much longer": (0.4 * length, 0.0, 0.0),
        "sharp turn": (0.0, 80 * DEG, 0.0),
        "turned toward the last support foot": (0.0, 0.0, -60 * DEG),
    }
    q = model.evaluate(*(np.array(v) for v in zip(*cases.values())))
    shorter, left, longer, sharp, crossed = q[0], q[1], q[2], q[3], q[4]
    assert left.classes == quality.VALID
    # judged as baked (issue 24): the compressed walk reaches every plant without collisions;
    # its folded stance knee may leave it a frame outside the capture's range
    assert shorter.ik_frames == 0 and shorter.collision_frames == 0 and shorter.error_frames <= 1
    # stretching past the nearly straight stance leg (even with the heel rolled up over the
    # ball): IK errors, the foot sliding off its plant by up to the shortfall, faster than
    # 10 cm/s for part of the support time
    assert longer.classes == quality.ERRORS_3 and longer.ik_frames >= 3
    assert longer.ik_error_max > 2 * model.settings.ik_tolerance
    assert 0 < longer.skate_max <= longer.ik_error_max + 1e-9
    assert 0 < longer.skate_ratio < 1
    # turning hard or twisting the body over the support foot crosses the legs
    assert sharp.collision_frames > 0 and sharp.classes >= quality.COLLISIONS_1
    assert crossed.collision_frames > 0 and crossed.clearance < 0


@pytest.mark.parametrize("blend", ["accad_walk.blend", "accad_sidestep_right.blend"])
def test_the_classes_alone_are_the_measured_classes(addon, sample, bpy, blend):
    """``measure_classes`` (the numpy route measures only what the classes read, and no
    errors when every sample collides) gives ``measure(...).classes`` exactly, on batches of
    the sizes a curve's checks take and a map's, dark blue, errors and collisions among them;
    and ``classes`` over chunks the same."""
    quality = submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, blend)
    model = submodule(addon, "core.sampling").QualityModel(controller)
    p = np.stack(params(controller, 600, seed=5), -1)
    p[:8] = 0.0  # the undeformed cycle: dark blue
    seen, start = [], 0
    for size in (1, 2, 3, 5, 8, 12, 32, 137, 400):
        batch = p[start : start + size].T
        start += size
        expected = model.measure(*batch).classes
        np.testing.assert_array_equal(model.measure_classes(*batch), expected)
        seen.append(expected)
    # a batch where every sample collides: decided by the collisions alone
    crossed = p[np.flatnonzero(np.concatenate(seen) >= quality.COLLISIONS_1)[:5]].T
    np.testing.assert_array_equal(model.measure_classes(*crossed), model.measure(*crossed).classes)
    found = set(np.concatenate(seen).tolist())  # dark blue, errors and collisions among them
    assert quality.VALID in found and {quality.ERRORS_1, quality.ERRORS_2} & found
    assert {quality.ERRORS_3, quality.COLLISIONS_1, quality.COLLISIONS_4} <= found
    np.testing.assert_array_equal(model.classes(*p.T), np.concatenate(seen))


def test_chunks_and_threads_do_not_change_the_results(addon, sample, bpy):
    quality = submodule(addon, "core.quality")
    controller = controller_of(addon, sample, bpy, "accad_sidestep_right.blend")
    p = [x.reshape(5, 8) for x in params(controller, 40, seed=3)]
    one = submodule(addon, "core.sampling").QualityModel(
        controller, quality.QualitySettings(chunk=1000, workers=1)
    )
    many = submodule(addon, "core.sampling").QualityModel(
        controller, quality.QualitySettings(chunk=7, workers=2)
    )
    a, b = one.evaluate(*p), many.evaluate(*p)
    for name in quality.FIELDS:
        assert getattr(a, name).shape == (5, 8)
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12)
    seen = []
    many.evaluate(*p, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (40, 40) and len(seen) == 6


def test_a_single_sample_measures_every_pair_at_once_as_pair_by_pair(monkeypatch):
    """A Deform's one sample takes all corner pairs (support) and capsule pairs (collisions)
    in one numpy call each, a map's chunk one pair at a time: the same distances (support
    exactly, the capsules to rounding), degenerate edges and segments included."""
    balance, quality = core("balance"), core("quality")
    rng = np.random.default_rng(3)
    corners = rng.normal(size=(2, 6, 1, 30)) * 0.1
    corners[:, 3:, :, :10] = corners[:, :3, :, :10]  # coincident corners: zero-length edges
    corners[1, :, :, 10:20] = 0.5 * corners[0, :, :, 10:20]  # all in a line: no inside
    point = rng.normal(size=(2, 1, 30)) * 0.1

    def legs():
        hip = rng.normal(size=(3, 1, 30)) * 0.1
        knee, ankle = rng.normal(size=(2, 3, 1, 30)) * 0.1
        return {"thigh": (hip, knee), "shin": (knee, ankle), "foot": (ankle, ankle)}  # a point

    left, right = legs(), legs()
    radii = np.full((2, 3), 0.04)
    pairs = quality.QualitySettings().collision_pairs
    together = balance.support_distance(point, corners)
    capsules = quality.collisions(left, right, radii, pairs)
    apart = quality.pair_clearances(left, right, radii, pairs)
    assert np.isfinite(together).all() and (together < 0).any() and (together > 0).any()
    monkeypatch.setattr(balance, "TOGETHER", 0)
    monkeypatch.setattr(quality, "PAIRS_TOGETHER", 0)
    np.testing.assert_array_equal(balance.support_distance(point, corners), together)
    collide, clearance = quality.collisions(left, right, radii, pairs)
    np.testing.assert_array_equal(collide, capsules[0])
    np.testing.assert_allclose(clearance, capsules[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        quality.pair_clearances(left, right, radii, pairs), apart, atol=1e-15
    )
    assert capsules[0].any() and not capsules[0].all()


def test_support_distance_of_known_polygons():
    """Signed distance from the convex hull of a foot's corners: negative inside (to the nearest
    edge), positive outside (to the hull), any order of the corners, the inner ones ignored;
    points in a line have no inside."""
    balance = core("balance")
    square = np.array([[1, 0, 0, 1, 0.5, 0.5], [0, 0, 1, 1, 0.5, 0.2]], dtype=float)
    points = np.array([[0.5, 0.25, 2.0, -1.0, 0.5], [0.5, 0.5, 0.5, -1.0, 1.0]])
    got = balance.support_distance(points, square[:, :, None])
    np.testing.assert_allclose(got, [-0.5, -0.25, 1.0, np.sqrt(2), 0.0], atol=1e-12)
    line = np.array([[0, 1, 2], [0, 0, 0]], dtype=float)
    got = balance.support_distance(np.array([[0.5, 3.0], [0.5, 0.0]]), line[:, :, None])
    np.testing.assert_allclose(got, [0.5, 1.0], atol=1e-12)
    # Winter's fractions weigh a whole body
    total = balance.TRUNK[0] + balance.HEAD_NECK + 2 * balance.LEG_MASS
    total += 2 * (balance.HAND[0] + balance.FOREARM[0] + balance.UPPER_ARM[0])
    assert total == pytest.approx(1.0, abs=1e-9)


def test_gait_balance_extrapolates_the_centre_and_limits_each_phase():
    """Hof's extrapolated centre of mass: a body moving 1 m/s on a 9.81 m leg (omega0 = 1/s)
    is judged 1 m ahead. Each double support (a run of rest frames, a run of gait frames) is
    held to the capture's own worst there plus its kind's tolerance; a cycle's last double
    support and its first are one (its end repeats its start)."""
    balance, sampling = core("balance"), core("sampling")
    got = balance.extrapolated_centre(np.array([0.0, 2.0]), np.array([1.0, -0.5]), 9.81)
    np.testing.assert_allclose(got, [1.0, 1.5])
    assert balance.extrapolated_centre(0.3, 2.0, 0.8) == pytest.approx(
        0.3 + 2.0 / np.sqrt(9.81 / 0.8)
    )
    own = np.array([0.01, -0.02, -0.05, 0.0, 0.03, 0.02, 0.5, 0.04])
    judged = np.array([1, 1, 1, 0, 1, 1, 0, 1], dtype=bool)
    at_rest = np.array([1, 1, 0, 0, 0, 0, 0, 0], dtype=bool)
    limits = sampling.balance_limits(own, judged, at_rest, False, 0.1, 1.0)
    np.testing.assert_allclose(limits, [0.11, 0.11, 0.95, np.inf, 1.03, 1.03, np.inf, 1.04])
    gait = np.array([1, 0, 0, 1, 1, 0, 0, 1], dtype=bool)
    cyclic = sampling.balance_limits(own, gait, np.zeros(8, bool), True, 0.1, 1.0)
    np.testing.assert_allclose(cyclic, [1.04, np.inf, np.inf, 1.03, 1.03, np.inf, np.inf, 1.04])


def test_body_velocity_is_the_world_velocity_seen_from_the_body():
    """A point fixed in a body frame that turns at 1 rad/s about a ground point moving 2 m/s
    along x: its world velocity, turned into the body frame (finite differences, 1000 fps)."""
    sampling = core("sampling")
    fps, t = 1000.0, np.arange(5) / 1000.0
    yaw = t[None] * 1.0
    path = (2.0 * t)[None] + 0j
    point = np.full((1, 5), 1j * 0.5)  # 0.5 m to the left of the ground point
    v = sampling.body_velocity(point, np.zeros(5, complex), yaw, path, fps)
    # world: 2 m/s along x plus the turn's 0.5 m/s backwards; seen from the turned body
    expected = np.exp(-1j * yaw) * (2.0 + 1j * 1.0 * np.exp(1j * yaw) * 0.5j)
    np.testing.assert_allclose(v, expected, atol=1e-3)  # one-sided differences at the ends


def test_a_controller_let_go_goes_with_its_quality_models(addon, sample, bpy, monkeypatch):
    import gc
    import weakref
    from collections import OrderedDict

    analysis, sampling = submodule(addon, "blender.analysis"), submodule(addon, "core.sampling")
    monkeypatch.setattr(analysis, "_BUILT", OrderedDict())  # the add-on's last controllers
    controller = controller_of(addon, sample, bpy, "accad_walk.blend")
    model = sampling.QualityModel.of(controller)
    assert sampling.QualityModel.of(controller) is model  # built once per controller
    held = weakref.ref(controller)
    analysis._BUILT.clear()
    del controller, model
    gc.collect()
    assert held() is None
