"""The door planner's geometry in core, imported directly (no bpy): the handle's reach found
by a formula against sampled openings, the opening the body needs against a sampled leaf, the
hand's hold of the door, path curvature; the whole search on numpy boxes for walls and door."""

import re
from dataclasses import replace

import numpy as np
import pytest
from helpers import core

door = core("door")

DEG = np.pi / 180
ARM = 0.65  # m from shoulder to palm


def doorway(sign=1.0):
    """A 0.9 m door hinged at the origin along +x (free edge at x = 0.9), the walker on -y, the
    handle 5 cm off its face at 1.1 m; it swings away (toward +y) with `sign` Z rotations."""
    along = np.array([1.0, 0.0]) * sign
    return door.Doorway(
        hinge=np.zeros(2),
        handle=np.array([0.85 * sign, -0.05, 1.1]),
        sign=sign,
        centre=np.array([0.45 * sign, 0.0]),
        through=np.array([0.0, 1.0]),
        along=along,
        width=0.9,
    )


def test_reachable_openings_match_sampled_swings():
    rng = np.random.default_rng(3)
    openings = np.linspace(-np.pi / 2, np.pi / 2, 1801)  # 0.1 degree apart
    for sign in (1.0, -1.0):
        d = doorway(sign)
        count = 60
        shoulders = np.c_[
            rng.uniform(0.2, 1.2, count) * sign, rng.uniform(-0.6, 0.6, count), np.full(count, 1.35)
        ]
        lo, hi = d.reachable_openings(shoulders, 0.45)
        handles = d.handle_at(sign * openings)  # (A, 3)
        within = np.linalg.norm(handles[None] - shoulders[:, None], axis=-1) <= 0.45
        for k in range(count):
            if not within[k].any():
                assert lo[k] > hi[k]
                continue
            found = openings[within[k]]
            assert abs(found.min() - lo[k]) < 0.2 * DEG and abs(found.max() - hi[k]) < 0.2 * DEG


def leaf_gap(d, swing, centres, radii):
    """(N, P) how far spheres (N, P, 3) of `radii` stay from the leaf of `d` turned by
    `swing` (N,), by brute force: the leaf's centre line sampled every millimetre (the leaf
    reaches `thickness` either side of it)."""
    along = np.linspace(0.0, d.width, int(d.width * 1000) + 1)
    angle = np.arctan2(d.along[1], d.along[0]) + np.asarray(swing)[:, None]  # (N, 1)
    line = d.hinge + along[None, :, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    gaps = np.linalg.norm(centres[:, :, None, :2] - line[:, None], axis=-1).min(axis=-1)
    return gaps - radii - d.thickness


def walker(d, speed=1.1, frames=150, fps=30.0, across=0.45):
    """A shoulder walking at `speed` m/s square through the doorway `across` m from the
    hinge, and a 'body': a column of spheres under it and a foot swinging 35 cm ahead of the
    hips every other 0.5 s."""
    t = np.arange(frames) / fps
    y = -1.6 + speed * t
    shoulder = np.c_[np.full(frames, across + 0.2) * d.sign, y, np.full(frames, 1.35)]
    lead = 0.35 * np.clip(np.sin(2 * np.pi * t), 0.0, None)  # the swinging foot's lead
    body = np.stack(
        [
            np.c_[np.full(frames, across * d.sign), y, np.full(frames, 1.0)],  # trunk
            np.c_[np.full(frames, across * d.sign), y, np.full(frames, 0.5)],  # hips
            np.c_[np.full(frames, (across - 0.1) * d.sign), y + lead, np.full(frames, 0.1)],
        ],
        axis=1,
    )
    return shoulder, body, np.array([0.15, 0.12, 0.05])


def test_the_opening_needed_is_the_least_that_clears_the_spheres():
    """Against the leaf sampled: at the opening found every sphere is clear by the margin,
    and a degree less some sphere is not (where one is needed at all)."""
    rng = np.random.default_rng(5)
    for sign in (1.0, -1.0):
        d = replace(doorway(sign), thickness=0.02, bottom=0.0, top=2.0)
        count = 400
        centres = np.c_[
            rng.uniform(-0.3, 1.2, count) * sign, rng.uniform(-0.5, 0.8, count), np.ones(count)
        ][:, None]
        radii = np.array([0.1])
        need = d.opening_needed(centres, radii, margin=0.01)
        assert np.all(need >= 0)
        within = need < door.WIDEST
        opening = np.where(within, need, 0.0)
        gap = leaf_gap(d, sign * opening, centres, radii)[:, 0]
        assert np.all(gap[within] >= 0.01 - 1e-3), gap[within].min()
        needed = within & (need > 1 * DEG)
        tighter = leaf_gap(d, sign * (opening - 1 * DEG), centres, radii)[:, 0]
        assert np.all(tighter[needed] < 0.01), "the opening is more than the sphere needs"
        # spheres the closed door clears need nothing
        closed = leaf_gap(d, np.zeros(count), centres, radii)[:, 0]
        assert np.all(need[(closed > 0.01) & (centres[:, 0, 1] * 1 < 0)] == 0.0)


def test_the_hand_pushes_the_door_open_ahead_of_the_body_and_the_door_swings_on_damped():
    fps = 30.0
    for sign in (1.0, -1.0):
        d = replace(doorway(sign), thickness=0.02, bottom=0.0, top=2.0)
        shoulder, body, radii = walker(d)
        hold = door.hold_door(d, shoulder, ARM, fps, body, radii, margin=0.02)
        assert hold.problem == ""
        grab, release = hold.held
        assert release - grab >= round(door.HOLD * fps)
        opening = hold.swing * d.sign
        assert np.all(np.diff(opening) >= -1e-12)  # the door never closes again
        assert np.all(opening[: grab + 1] == 0.0) and opening.max() <= door.WIDEST + 1e-9
        # the leaf stays clear of the body on every frame (the brute-force leaf; released, it
        # may fall behind its 2 cm margin at the free edge, never into the body)
        assert leaf_gap(d, hold.swing, body, radii).min() >= -1e-3
        # the hand on the door while it pushes: the handle, then the leaf's face, in reach
        held = slice(grab, release + 1)
        gap = np.linalg.norm(hold.target - shoulder, axis=-1)
        assert np.all(gap[held] <= door.REACH * ARM + 1e-9)
        assert np.all(hold.weight[held] == 1.0)
        on = slice(grab, hold.on_handle + 1)
        np.testing.assert_allclose(hold.target[on], d.handle_at(hold.swing[on]))
        # the leaf's direction at each frame (the closed leaf's, turned by the swing)
        angle = np.arctan2(d.along[1], d.along[0]) + hold.swing
        leaf = np.c_[np.cos(angle), np.sin(angle), np.zeros(len(angle))]
        across = np.cross(leaf, np.c_[hold.target[:, :2] - d.hinge, np.zeros(len(leaf))])[:, 2]
        face = slice(hold.on_handle + 1 + round(door.ONTO_FACE * fps), release + 1)
        np.testing.assert_allclose(np.abs(across[face]), d.thickness + door.PALM, atol=1e-9)
        # let go, the door only slows, and at rest it stays at rest
        speed = np.diff(opening[release:]) * fps
        assert np.all(np.diff(speed) <= 1e-9), "the released door speeds up"
        assert not np.any((speed[:-1] < 1e-9) & (speed[1:] > 1e-9)), "the door starts again"
        # and the palm moves on with the body as the arm eases back into its swing
        carried = hold.target[release:] - shoulder[release:]
        np.testing.assert_allclose(carried, np.broadcast_to(carried[0], carried.shape))
        assert opening[-1] > 60 * DEG


def test_the_palm_pushes_the_leaf_s_own_face_with_the_hinge_on_its_back_face():
    """A 4 cm leaf hinged on its back face (as the sample's: the line from the hinge to the
    free edge's middle slants 1.3 degrees from the faces, `along` as the Blender side takes it):
    once off the handle, the palm's target keeps PALM off the leaf's face toward the walker,
    the leaf's box turned by the swing, on every frame it pushes the face."""
    fps, width, thick = 30.0, 0.9, 0.04
    for sign in (1.0, -1.0):
        along = np.array([width, -thick / 2]) * [sign, 1.0]
        along /= np.linalg.norm(along)
        d = door.Doorway(
            hinge=np.zeros(2),
            handle=np.array([0.85 * sign, -thick - 0.05, 1.1]),
            sign=sign,
            centre=np.array([0.45 * sign, -thick / 2]),
            through=np.array([-along[1], along[0]]) * sign,
            along=along,
            width=width,
            thickness=thick,
            bottom=0.0,
            top=2.0,
            face=np.array([[0.0, -thick], [width * sign, -thick]]),
        )
        shoulder, body, radii = walker(d)
        hold = door.hold_door(d, shoulder, ARM, fps, body, radii, margin=0.02)
        assert hold.problem == ""
        first = hold.on_handle + int(np.ceil(door.ONTO_FACE * fps))  # on the face from here
        assert first < hold.held[1] - 5, "the palm never pushes the leaf's face"
        # off the handle, the palm moves onto the face from where it left the handle: as far
        # out along the leaf as its reach allows (once a jump to the face's farthest point
        # in reach: 8 cm toward the hinge in a frame, the elbow snapping straight)
        way = slice(hold.on_handle + 1, first)
        gap = np.linalg.norm(hold.target[way] - shoulder[way], axis=-1)
        assert abs(gap[0] - door.REACH * ARM) < 1e-9 and np.all(gap <= door.REACH * ARM + 1e-9)
        face = slice(first, hold.held[1] + 1)
        c, s = np.cos(hold.swing[face]), np.sin(hold.swing[face])
        # the target in the leaf's own frame (its box: x 0..width along it, y -thick..0)
        x, y = hold.target[face, 0], hold.target[face, 1]
        local_x, local_y = c * x + s * y, -s * x + c * y
        np.testing.assert_allclose(local_y, -thick - door.PALM, atol=1e-9)
        assert np.all((sign * local_x > 0.0) & (sign * local_x < width))
        gap = np.linalg.norm(hold.target[face] - shoulder[face], axis=-1)
        assert np.all(gap <= door.REACH * ARM + 1e-9)


@pytest.mark.parametrize(
    "arm, across, speed",
    [(ARM, 0.45, 1.1), (ARM, 0.45, 0.6), (0.55, 0.6, 0.8), (0.55, 0.45, 1.4)],
)
def test_the_push_follows_through_until_the_door_is_open_enough_or_the_reach_ends(
    arm, across, speed
):
    """The hand stays on the door (the handle, then the leaf) until the door, left where it is,
    clears the body on every frame after (the leaf 2 cm behind at its free edge at most), or
    until the end of its reach (a shorter arm), then lets the free swing go on: the door swings
    tens of degrees under the hand, never less than when it lets go as soon as the free swing
    allows (5 to 10 degrees for the shorter arm: a token touch)."""
    fps = 30.0
    for sign in (1.0, -1.0):
        d = replace(doorway(sign), thickness=0.02, bottom=0.0, top=2.0)
        shoulder, body, radii = walker(d, speed=speed, across=across)
        hold = door.hold_door(d, shoulder, arm, fps, body, radii, margin=0.02)
        early = door.hold_door(d, shoulder, arm, fps, body, radii, 0.02, latest=0)
        assert hold.problem == "" and early.problem == ""
        grab, release = hold.held
        opening = hold.swing * sign
        need = d.opening_needed(body, radii, margin=0.02)
        if opening[release] >= need[release + 1 :].max() - 0.02 / d.width - 1e-9:
            # the door as it stands at the release clears the body on every later frame
            still = np.full(len(body) - release - 1, hold.swing[release])
            assert leaf_gap(d, still, body[release + 1 :], radii).min() >= -1e-3
        else:  # not open enough yet: the hand lets go at the end of its reach
            reach = np.linalg.norm(hold.target[release] - shoulder[release])
            assert reach >= 0.95 * door.REACH * arm, "let go %.0f%% into its reach" % (
                100 * reach / (door.REACH * arm)
            )
        assert release >= early.held[1]
        # let go on the handle or on the face, not on the palm's way from one to the other
        assert not hold.on_handle < release < hold.on_handle + np.ceil(door.ONTO_FACE * fps)
        swung = opening[release] - opening[grab]
        assert swung > 30 * DEG, "the door swings %.0f deg under the hand" % (swung / DEG)


def test_a_door_gathering_speed_wants_the_hand_earlier_and_opens_ahead_of_the_body():
    """Pushed from rest no faster than GATHERING (the search's first tries), the door starts
    moving before a push at once would need it to and is open at least as far on every frame
    (the body clear by the margin); a walker whose hand reaches the handle only just in time
    for a push at once is refused with the reason."""
    fps = 30.0
    for sign in (1.0, -1.0):
        d = replace(doorway(sign), thickness=0.02, bottom=0.0, top=2.0)
        shoulder, body, radii = walker(d, speed=1.1, across=0.45)
        at_once = door.hold_door(d, shoulder, ARM, fps, body, radii, margin=0.02)
        smooth = door.hold_door(
            d, shoulder, ARM, fps, body, radii, margin=0.02, gathering=door.GATHERING
        )
        assert at_once.problem == "" and smooth.problem == ""
        release = min(at_once.held[1], smooth.held[1])
        opening, before = sign * smooth.swing, sign * at_once.swing
        assert np.all(opening[: release + 1] >= before[: release + 1] - 1e-9)
        assert np.argmax(opening > 1e-9) < np.argmax(before > 1e-9)
        # pushed, the leaf keeps PUSHED of the margin from the body; let go, its free swing
        # the margin (but at its free edge, where it may fall behind by up to that)
        grab, release = smooth.held
        held = np.maximum.accumulate(d.opening_needed(body, radii, door.PUSHED * 0.02))
        assert np.all(opening[grab : release + 1] >= held[grab : release + 1] - 1e-9)
        need = np.maximum.accumulate(d.opening_needed(body, radii, margin=0.02))
        assert np.all(opening[release:] >= need[release:] - 0.02 / d.width - 1e-9)
        shoulder, body, radii = walker(d, speed=1.4, across=0.45)
        late = door.hold_door(d, shoulder, 0.55, fps, body, radii, 0.02, gathering=door.GATHERING)
        assert late.problem == "reaching the closed door before the hand reaches its handle"
        assert not late.however_pushed  # (the pace's: a push at once will do)
        assert door.hold_door(d, shoulder, 0.55, fps, body, radii, 0.02).problem == ""


def test_a_walker_at_the_door_before_its_hand_reaches_the_handle_is_a_reason():
    d = replace(doorway(), thickness=0.02, bottom=0.0, top=2.0)
    shoulder, body, radii = walker(d)
    # the same walk with an arm too short to take the handle before the foot gets there
    hold = door.hold_door(d, shoulder, 0.4, 30.0, body, radii, margin=0.02)
    assert hold.problem == "reaching the closed door before the hand reaches its handle"
    assert hold.held == (0, -1) and not hold.swing.any()
    # however the door is pushed (the search's test then tries no other pace)
    assert hold.however_pushed
    smooth = door.hold_door(d, shoulder, 0.4, 30.0, body, radii, 0.02, gathering=door.GATHERING)
    assert smooth.problem == hold.problem and smooth.however_pushed


def test_a_handle_never_in_reach_is_a_reason():
    d = doorway()
    shoulder = np.c_[np.full(60, 3.0), np.linspace(-2, 2, 60), np.full(60, 1.35)]
    body, radii = shoulder[:, None], np.array([0.1])
    hold = door.hold_door(d, shoulder, 0.5, 30.0, body, radii)
    assert (
        "out of the hand's reach" in hold.problem and hold.held == (0, -1) and hold.however_pushed
    )
    assert not hold.weight.any() and not hold.swing.any()


def test_a_doorway_seen_from_a_placement_keeps_its_shape():
    d = replace(doorway(), thickness=0.02)
    placement = np.array([0.3, -1.2, 0.4])
    seen = d.seen_from(placement)
    c, s = np.cos(placement[2]), np.sin(placement[2])
    back = np.array([[c, s], [-s, c]])
    np.testing.assert_allclose(seen.hinge, back @ (d.hinge - placement[:2]))
    np.testing.assert_allclose(seen.handle[:2], back @ (d.handle[:2] - placement[:2]))
    assert seen.handle[2] == d.handle[2] and seen.width == d.width and seen.sign == d.sign
    # the handle at any swing is the same point, seen from there
    for swing in (0.0, 0.7):
        np.testing.assert_allclose(
            seen.handle_at(swing)[:2], back @ (d.handle_at(swing)[:2] - placement[:2])
        )


def test_the_curvature_of_a_sampled_circle_is_one_over_its_radius():
    a = np.linspace(0.0, np.pi, 400)
    circle = 1.7 * np.c_[np.cos(a), np.sin(a)]
    assert abs(door.sharpest_turn(circle) - 1 / 1.7) < 1e-3
    line = door.hermite_path(np.array([[0.0, 0.0], [0.0, 2.0]]), np.array([[0.0, 2.0]] * 2), 0.05)
    assert door.sharpest_turn(line) < 1e-9
    np.testing.assert_allclose(line[[0, -1]], [[0.0, 0.0], [0.0, 2.0]])


def test_candidate_paths_keep_the_radius_and_detour_around_a_blocked_point():
    """A doorway 3 m ahead, a goal 4.5 m beyond it and a 0.3 m post half way: every path is no
    sharper than the radius, ends on the goal, and where the straight way passes the post
    (the `blocked` callback, as the Blender side's trunk screen) the path goes around it."""
    d = door.Doorway(
        hinge=np.array([-0.45, 3.0]),
        handle=np.array([0.4, 2.95, 1.1]),
        sign=1.0,
        centre=np.array([0.0, 3.0]),
        through=np.array([0.0, 1.0]),
        along=np.array([1.0, 0.0]),
        width=0.9,
    )
    goal, post, radius = np.array([0.0, 7.5]), np.array([0.0, 5.25]), 1.6

    def blocked(path):
        gap = np.hypot(*(path - post).T)
        return path[np.argmin(gap)] if gap.min() < 0.45 else None

    rng = np.random.default_rng(7)
    straight = [door.candidate_path(rng, d, goal, 0.9, radius) for _ in range(40)]
    around = [door.candidate_path(rng, d, goal, 0.9, radius, blocked) for _ in range(40)]
    for candidate in straight + around:  # the arrival lies before the door
        assert 0 < candidate.arrival < len(candidate.path) - 1
        assert (candidate.path[candidate.arrival] - d.centre) @ d.through < -0.3
    straight, around = [c.path for c in straight], [c.path for c in around]
    for path in straight + around:
        assert door.sharpest_turn(path) <= 1 / radius + 1e-9
        np.testing.assert_allclose(path[0], [0.0, 0.0])
        np.testing.assert_allclose(path[-1], goal, atol=1e-9)

    def gaps(paths):
        return np.array([np.hypot(*(p - post).T).min() for p in paths])

    assert (gaps(straight) < 0.45).sum() > 30  # the straight way mostly passes the post
    assert np.median(gaps(around)) > np.median(gaps(straight)) + 0.2
    assert (gaps(around) >= 0.45).sum() >= 15, "few paths go around the post"


# --- the whole search on plain-numpy obstacles (no bpy in the search) -------------------------

AHEAD = 4.0  # m from the walker's start to the wall's face (start frame)
WALL = (0.12, 2.5)  # thickness, height
LEAF = (0.98, 0.04, 2.07)  # width, thickness, height
HALF_GAP = 0.5  # m either side of the doorway's centre


def box_depths(local, radii, lo, hi):
    """(N, P) how deep spheres (N, P, 3, in the box's axes) of `radii` (P,) enter the box
    `lo`..`hi`: the radius minus the signed distance to its surface, 0 when clear."""
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(local - centre) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    signed = outside + np.minimum(q.max(axis=-1), 0.0)
    return np.maximum(radii - signed, 0.0)


class BoxObstacles:
    """A wall across the start frame's +y at AHEAD with a doorway about x = 0, and its door
    (a box leaf hinged on the doorway's left jamb, swinging about z): the `door.Obstacles`
    protocol in numpy, world space through the walker's start frame `start` (4, 4)."""

    def __init__(self, start, gap=True):
        self.start, self.to_start = start, np.linalg.inv(start)
        t, h = WALL
        y = (AHEAD, AHEAD + t)
        ends = [(-4.0, -HALF_GAP), (HALF_GAP, 4.0)] if gap else [(-4.0, 4.0)]
        self.walls = [(np.array([a, y[0], 0.0]), np.array([b, y[1], h])) for a, b in ends]
        self.hinge = np.array([-HALF_GAP + 0.01, AHEAD + t / 2])
        w, d, top = LEAF
        self.leaf = (np.array([0.0, -d / 2, 0.0]), np.array([w, d / 2, top]))  # from the hinge

    @property
    def names(self):
        return ["Wall %d" % k for k in range(len(self.walls))] + ["Door"]

    def _local(self, centres):
        return centres @ self.to_start[:3, :3].T + self.to_start[:3, 3]

    def static_depths(self, centres, radii):
        local = self._local(centres)
        return np.stack([box_depths(local, radii, lo, hi) for lo, hi in self.walls])

    def depths(self, centres, radii, swing=None, skip=None):
        local = self._local(centres)
        a = -np.zeros(len(local)) if swing is None else -np.asarray(swing)  # the leaf's turn undone
        c, s = np.cos(a)[:, None], np.sin(a)[:, None]
        rel = local[..., :2] - self.hinge
        leaf = np.stack([c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]], -1)
        leaf = np.concatenate([leaf, local[..., 2:]], axis=-1)
        door_depth = box_depths(leaf, radii, *self.leaf)
        if skip is not None:
            door_depth = np.where(skip, 0.0, door_depth)
        return np.concatenate([self.static_depths(centres, radii), door_depth[None]])

    def doorway(self):
        """The door as the search takes it (start frame), the handle 6 cm off its face on the
        walker's side at 1.2 m, 0.9 m from the hinge."""
        w, d, top = LEAF
        return door.Doorway(
            hinge=self.hinge,
            handle=np.array([self.hinge[0] + 0.9, self.hinge[1] - d / 2 - 0.06, 1.2]),
            sign=1.0,
            centre=np.array([0.0, self.hinge[1]]),
            through=np.array([0.0, 1.0]),
            along=np.array([1.0, 0.0]),
            width=w,
            thickness=d / 2,
            bottom=0.0,
            top=top,
        )


@pytest.fixture(scope="module")
def accad(addon):
    """The door sample's ACCAD walker, analysed (read through Blender; the search is core)."""
    import bpy
    from helpers import open_sample, submodule

    bpy.ops.wm.read_homefile(use_empty=True)
    open_sample(bpy, "door.blend")
    bpy.ops.mobility.analyze_clip()
    obj = bpy.context.active_object
    built = submodule(addon, "blender.analysis").build_controller(obj)
    chained = submodule(addon, "blender.steps").chained_poses
    return built.controller, lambda schedule: chained(built.controller, schedule, at_once=True)


def test_the_search_walks_through_a_numpy_doorway(accad):
    """The whole search (paths, walks, the hold, the tests) against numpy boxes: the walk it
    finds opens the door with the hand on the handle, ends at the goal, and no capsule enters
    a box by more than 1 cm on its frames (measured again here, the leaf at its swing)."""
    controller, chain = accad
    start = controller.first_ground  # the walk starts where the character stands
    boxes = BoxObstacles(start)
    goal = np.array([0.3, AHEAD + 2.5])
    search = door.DoorSearch(controller, boxes.doorway(), goal, boxes)
    found = door.search_door(search, chain, seed=1, tries=400)
    plan = found.plan
    assert 1 <= found.walked <= found.tries and sum(found.rejections.values()) == found.tries - 1
    world_s = np.linalg.inv(start) @ plan.world
    capsules = core("body").body_capsules(
        controller.clip.skeleton, controller.analysis.bone_map, controller.analysis.size_factor
    )
    centres, radii, owner = capsules.spheres(world_s)
    held = np.isin(owner, [capsules.index(n + "_" + plan.side) for n in ("forearm", "hand")])
    reaching = plan.hold.weight > 0
    for lo, hi in boxes.walls:
        assert box_depths(centres, radii, lo, hi).max() <= 0.01 + 1e-9
    a = -plan.hold.swing[:, None]
    rel = centres[..., :2] - boxes.hinge
    leaf = np.stack(
        [np.cos(a) * rel[..., 0] - np.sin(a) * rel[..., 1],
         np.sin(a) * rel[..., 0] + np.cos(a) * rel[..., 1], centres[..., 2]], -1
    )  # fmt: skip
    in_leaf = box_depths(leaf, radii, *boxes.leaf)
    in_leaf[reaching[:, None] & held[None]] = 0.0  # the holding hand and forearm touch it
    assert in_leaf.max() <= 0.01 + 1e-9, "a capsule enters the door by %.1f cm" % (
        100 * in_leaf.max()
    )
    assert plan.hold.swing.max() > 60 * DEG
    hips = controller.clip.skeleton.index(controller.analysis.bone_map["hips"])
    assert np.hypot(*(world_s[-1, hips, :2, 3] - goal)) < 0.1
    grab, release = plan.hold.held
    hand = controller.clip.skeleton.index(controller.analysis.bone_map["hand_" + plan.side])
    wrist = world_s[grab : release + 1, hand, :3, 3]
    palm = wrist + search.grip * world_s[grab : release + 1, hand, :3, 1]
    handle = boxes.doorway().handle_at(plan.hold.swing[grab : release + 1])
    assert np.linalg.norm(palm - handle, axis=-1).max() < 0.02


def test_a_wall_without_a_doorway_finds_no_walk_and_says_why(accad):
    controller, chain = accad
    boxes = BoxObstacles(controller.first_ground, gap=False)
    search = door.DoorSearch(controller, boxes.doorway(), np.array([0.0, AHEAD + 2.5]), boxes)
    with pytest.raises(core("errors").MobilityError, match=r"no feasible walk through .* 30 tries"):
        door.search_door(search, chain, seed=1, tries=30)


def test_a_handle_out_of_reach_however_the_trunk_leans_is_found_without_the_lean(accad):
    """The screen that skips the lean (`_beyond_reach`) against the lean worked out: where it
    says a point is out of reach, the leaned shoulder is farther than the reach on every frame
    of the straight cycles (points around a shoulder, some within its leaned reach, some out)."""
    controller, _ = accad
    boxes = BoxObstacles(controller.first_ground)
    search = door.DoorSearch(controller, boxes.doorway(), np.array([0.3, AHEAD + 2.5]), boxes)
    rng = np.random.default_rng(3)
    bones = search.straight[0]
    found = within = 0
    for side in search.arms:
        reach = door.REACH * search.arm_lengths[side]
        shoulder = bones[:, search.arms[side].upper, :3, 3]
        for _ in range(60):
            frame = rng.integers(len(bones))
            toward = shoulder[frame] + rng.normal(size=3) * rng.uniform(0.3, 1.2)
            leaned = search._reaching_shoulder(bones, side, toward)
            nearest = np.linalg.norm(leaned - toward, axis=-1).min()
            within += nearest <= reach
            if search._beyond_reach(bones, side, toward, reach):
                found += 1
                assert nearest > reach
    assert found >= 20 and within >= 20, (found, within)


def test_the_slowest_stride_is_the_dark_blue_boundary_of_the_quality_model(accad):
    """The slowed stride is dark blue straight on and turning either way up to SLOW_TURN a
    cycle (the quality model asked again, at more turns than the scan), 2.5 cm shorter (a
    scan step and a half past the boundary) is not at some turn, and it is shorter than the
    step set's shortest forward sample (the coverage grid's 1.16 m on the sample walk)."""
    controller, _ = accad
    steps = core("stepsets").step_set(controller)
    stride = core("follow").Gait.of(steps).stride
    slow = door.slowest_stride(steps, stride)
    turns = np.linspace(-door.SLOW_TURN, door.SLOW_TURN, 13)

    def dark(length):
        rows = np.c_[np.full(len(turns), length - stride), turns, np.zeros(len(turns))]
        return steps.valid_many(rows)

    assert dark(slow).all() and dark(slow + 0.05).all()
    assert not dark(slow - 0.025).all()
    forward = np.abs(steps.params[:, 2]) <= np.abs(steps.params[:, 2]).min() + 1e-9
    sampled = np.hypot(*steps.moves[forward, :2].T).min()
    assert slow < sampled - 0.05 and slow < stride - 0.2


def test_paces_cover_the_way_slowed_then_ramped_then_free():
    """``Paces.pace`` covers a length with the counts it is given, slowed strides within
    their range, no cycle's stride farther than the ramp from the one before (slowed, ramp,
    free: each no shorter than the last) nor longer than the longest, and says None exactly
    where ``Paces.covered`` says no counts do."""
    paces = door.Paces((1.03, 1.08), 1.4, 0.15, 1.33)
    counts, free = (1, 2), range(5)
    lengths = np.linspace(1.0, 7.0, 241)
    covered = paces.covered(lengths, counts, free)
    assert covered.mean() > 0.5 and not covered.all()
    for length, ok in zip(lengths, covered):
        groups = paces.pace(length, counts, free)
        assert (groups is not None) == ok
        if groups is None:
            continue
        assert abs(sum(c * x for c, x in groups) - length) < 1e-9
        (n, slow), strides = groups[0], [x for _, x in groups]
        assert n in counts and 1.03 - 1e-9 <= slow <= 1.08 + 1e-9
        assert np.all(np.diff(strides) >= -1e-9) and np.all(np.diff(strides) <= 0.15 + 1e-9)
        assert max(strides) <= 1.4 + 1e-9
    # one slowed cycle, the ramp, one free one near the walk's own
    assert paces.pace(1.03 + 1.18 + 1.33, counts, free) == [
        (1, pytest.approx(1.03)),
        (1, pytest.approx(1.18)),
        (1, pytest.approx(1.33)),
    ]


HOLD_FAILURES = (door.OUT_OF_REACH, door.CLOSED, door.SWUNG_AWAY, door.OUTPACED, door.LOST)


def test_a_try_both_hands_fail_is_turned_down_for_the_hand_that_got_further(accad):
    """The arrival's screen turns a try down for the hand that got further: where either
    hand's hold of the door (``hold_door`` on the straight walk on from the arrival) is found,
    the reason is never one of a hold that is not (the other hand's 'reaching the closed
    door ...'), but what cut that hold short."""
    controller, _ = accad
    boxes = BoxObstacles(controller.first_ground)
    search = door.DoorSearch(controller, boxes.doorway(), np.array([0.3, AHEAD + 2.5]), boxes)
    search.gathering, search.pushing = door.GATHERING, door.PUSHING
    screened = []
    screen = search._arrival

    def recorded(candidate):
        cause = screen(candidate)
        screened.append((candidate, cause))
        return cause

    search._arrival = recorded
    rng = np.random.default_rng(1)
    for _ in range(120):
        search.walk(rng)
    bones, spheres = search.straight[0], search.straight[1:]
    decided = 0
    for candidate, cause in screened:
        if not cause:
            continue
        seen = search.door.seen_from(candidate.placement(search.travel))
        found = [not search._hold(seen, side, bones, *spheres).problem for side in search.arms]
        if any(found):
            decided += 1
            reason = cause.removeprefix("on arrival, ")
            assert reason not in HOLD_FAILURES, (reason, found)
    assert decided >= 3, decided


def test_a_refusal_names_the_commonest_reason_first(accad):
    """No walk found: the message names the reason most tries were turned down for first,
    with how many, then the others, all the tries counted."""
    controller, chain = accad
    boxes = BoxObstacles(controller.first_ground, gap=False)
    search = door.DoorSearch(controller, boxes.doorway(), np.array([0.0, AHEAD + 2.5]), boxes)
    with pytest.raises(core("errors").MobilityError) as refused:
        door.search_door(search, chain, seed=1, tries=30)
    message = str(refused.value)
    commonest = re.search(r"in 30 tries, the commonest reason \((\d+) of them\): ", message)
    assert commonest, message
    others = re.search(r"\(then: (.*)\); nothing was baked", message)
    counts = [int(n) for n in re.findall(r"(?:^|, )(\d+) ", others.group(1))] if others else []
    assert all(int(commonest.group(1)) >= n for n in counts), message
    assert int(commonest.group(1)) + sum(counts) == 30, message
