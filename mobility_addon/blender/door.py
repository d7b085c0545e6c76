"""Open a door and walk through it (paper, Figure 8): random paths through the handle's reach
and the doorway to a goal are walked by the armature's controller (core/follow.py) and tested
against the scene's meshes (body capsules, the door at its swing of each frame) and for the
hand's reach of the handle; the first feasible one is baked with the arm holding the handle
while the door swings open, and the door's swing keyed in its own new action."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.arm import ARM_ROLES, arm_chains, arm_length, solve_arm
from ..core.body import body_capsules
from ..core.door import (
    MARGIN,
    DoorHold,
    Doorway,
    candidate_path,
    cycle_bodies,
    hold_door,
    sharpest_turn,
    shortest_stride,
)
from ..core.errors import MobilityError
from ..core.follow import Gait, follow_path, sharpest_radius
from ..core.stepsets import step_set
from ..core.stream import heading_closure
from ..core.words import count
from . import compat
from .analysis import build_controller
from .keys import write_fcurve
from .obstacles import SceneObstacles
from .steps import chained_poses, generate_steps

log = logging.getLogger(__name__)
TRIES = 1500  # candidate paths before giving up (most are turned down before the walk)
PENETRATION = 0.01  # m (for a 0.9 m leg): the deepest a body capsule may enter a mesh
GOAL_TOLERANCE = 0.05  # m (for a 0.9 m leg): how near the goal the walk must end
SEED = 1
SCREEN_STEP = 2  # every other point of a candidate path is screened before the walk
GRIP = 0.08  # m (for a 0.9 m leg) from the wrist along the hand: the palm holds the handle
DOOR_KIND = "door"
STRIDES = 4  # strides a walk is drawn with, from the shortest dark-blue one to the walk's own


@dataclass(frozen=True)
class DoorPlan:
    """A feasible walk: its cycles, its chained frames' bones (T, B, 4, 4) with the arm on the
    handle, the door's hold, and the deepest penetration found on the baked frames."""

    schedule: tuple
    world: np.ndarray
    hold: DoorHold
    side: str
    depth: float


@dataclass(frozen=True)
class DoorResult:
    action: object  # the armature's '<action> [door]'
    door_action: object  # the door's '<door> [door]'
    plan: DoorPlan
    tries: int
    walked: int  # of the tries, the paths walked (the rest were turned down before)
    rejections: dict  # cause -> count
    prepare_seconds: float  # the controller's dark-blue steps and the scene's trees
    seconds: float  # planning: paths, walks and tests until the first feasible one
    verify_seconds: float  # the feasible walk's frames made and tested exactly
    first_frame: int  # the scene frame of the walk's first frame

    def describe(self) -> str:
        rejected = ", ".join("%d %s" % (n, cause) for cause, n in sorted(self.rejections.items()))
        grab, release = (self.first_frame + k for k in self.plan.hold.held)
        return (
            "Baked '%s' and '%s': %s, the %s hand on the handle from frame %d to %d; found on "
            "try %d (%d walked) in %.0f ms (rejected: %s), checked in %.0f ms, after %.0f ms "
            "preparing"
            % (
                self.action.name,
                self.door_action.name,
                count(len(self.plan.schedule), "cycle"),
                "left" if self.plan.side == "l" else "right",
                grab,
                release,
                self.tries,
                self.walked,
                1000 * self.seconds,
                rejected or "none",
                1000 * self.verify_seconds,
                1000 * self.prepare_seconds,
            )
        )


def _door_in_start_frame(door_obj, handle_obj, goal_xy, to_start: np.ndarray) -> Doorway:
    """The door's hinge, handle and opening in the start frame (x right, y forward)."""
    m = np.array(door_obj.matrix_world)
    if abs(m[2, 2]) < 0.999 * np.linalg.norm(m[:3, 2]):
        raise MobilityError(
            "door '%s' does not stand upright: its swing is its Z rotation, so clear its X and "
            "Y rotations" % door_obj.name
        )
    corners = np.array([tuple(c) for c in door_obj.bound_box])  # local
    xs = corners[:, 0]
    edge = xs.max() if abs(xs.max()) >= abs(xs.min()) else xs.min()
    mid_y = 0.5 * (corners[:, 1].min() + corners[:, 1].max())

    def local_to_start(p):
        return (to_start @ m @ np.array([*p, 1.0]))[:3]

    hinge = local_to_start((0.0, 0.0, 0.0))[:2]
    centre = local_to_start((edge / 2, mid_y, 0.0))[:2]
    free = local_to_start((edge, mid_y, 0.0))[:2]
    along = (free - hinge) / np.linalg.norm(free - hinge)
    through = np.array([-along[1], along[0]])
    if (goal_xy - centre) @ through < 0:
        through = -through
    handle = (to_start @ np.array([*handle_obj.matrix_world.translation, 1.0]))[:3]
    # open away from the walker: the handle moves toward the goal's side
    moving = np.array([-(handle[1] - hinge[1]), handle[0] - hinge[0]])
    sign = 1.0 if moving @ through > 0 else -1.0
    width = float(np.linalg.norm(free - hinge))
    # the leaf's reach either side of the line from the hinge along it, and its heights
    leaf = np.array([local_to_start(c) for c in corners])
    side = (leaf[:, :2] - hinge) @ np.array([-along[1], along[0]])
    return Doorway(
        hinge,
        handle,
        sign,
        centre,
        through,
        along,
        width,
        thickness=float(np.abs(side).max()),
        bottom=float(leaf[:, 2].min()),
        top=float(leaf[:, 2].max()),
    )


def _world_spheres(capsules, world_s: np.ndarray, start: np.ndarray):
    """Capsule spheres of start-frame bone matrices, in world space."""
    centres, radii, owner = capsules.spheres(world_s)
    return centres @ start[:3, :3].T + start[:3, 3], radii, owner


class _Tester:
    """Everything one candidate walk is tested with, built once per plan."""

    def __init__(self, obj, controller, door_obj, handle_obj, goal_obj):
        analysis = controller.analysis
        size = analysis.size_factor
        self.size = size
        self.start = controller.first_ground  # the walk starts where the character stands
        self.to_start = np.linalg.inv(self.start)
        goal = (self.to_start @ np.array([*goal_obj.matrix_world.translation, 1.0]))[:2]
        self.goal = goal
        self.door = _door_in_start_frame(door_obj, handle_obj, goal, self.to_start)
        sk = controller.clip.skeleton
        self.arms = arm_chains(sk, analysis.bone_map)
        if not self.arms:
            raise MobilityError(
                "'%s' has no arm mapped to reach the handle with: map an upper arm, forearm and "
                "hand (Bone Map)" % obj.name
            )
        self.grip = GRIP * size
        self.arm_lengths = {
            side: arm_length(arm, controller.world, self.grip) for side, arm in self.arms.items()
        }
        self.capsules = body_capsules(sk, analysis.bone_map, size)
        self.held_capsules = {
            side: np.array(
                [name in ("forearm_" + side, "hand_" + side) for name in self.capsules.names]
            )
            for side in self.arms
        }
        self.arm_capsules = {
            side: np.isin(self.capsules.names, [r + "_" + side for r in ARM_ROLES])
            for side in self.arms
        }
        self.obstacles = SceneObstacles(bpy.context, obj, door_obj, analysis.contacts.floor, size)
        self.steps = step_set(controller)
        if not len(self.steps.params):
            raise MobilityError(
                "'%s' has no fully valid (dark-blue) deformation to walk with" % analysis.clip.name
            )
        self.radius = sharpest_radius(self.steps)
        gait = Gait.of(self.steps)
        self.stride, self.travel = gait.stride, gait.travel
        self.shortest = min(shortest_stride(self.steps), self.stride)
        # the body's measures on the clip, for screening paths before walking them
        hips = sk.index(analysis.bone_map["hips"])
        shoulders = [controller.world[:, a.upper, :3, 3] for a in self.arms.values()]
        self.hip_height = float(np.median(controller.world[:, hips, 2, 3]))
        self.shoulder_height = float(np.median(shoulders[0][:, 2]))
        self.shoulder_width = 0.5 * float(
            np.median(np.linalg.norm(shoulders[0] - shoulders[-1], axis=-1))
        )
        self.widths = self._half_widths(controller)
        self._check_scale(obj, door_obj, analysis.contacts.floor)
        if -self.door.centre @ self.door.through >= 0:  # the walker starts at the origin
            raise MobilityError(
                "'%s' is on the same side of '%s' as '%s' starts: put the goal beyond the door"
                % (goal_obj.name, door_obj.name, obj.name)
            )
        self.closure = heading_closure(controller)
        self.fps = controller.clip.fps
        self.walked = 0  # paths followed so far
        self._depths_of = (None, None)  # the last path `_trunk_depths` measured, and its depths
        # the strides a walk is drawn with, and two cycles of each walked straight from the
        # start, for `_arrival`
        self.strides = np.linspace(self.shortest, self.stride, STRIDES)
        self.straight = []
        for stride in self.strides:
            cycle = (stride - self.stride, 0.0, 0.0)
            bones = controller.ground_inverse[0] @ cycle_bodies(
                controller, self.closure, [cycle] * 2
            )
            self.straight.append((bones, *self.capsules.spheres(bones)))

    def _check_scale(self, obj, door_obj, floor: float) -> None:
        """MobilityError when the character cannot use the door at all: the handle above its
        reach, or the doorway narrower than its body (a character and a scene at other scales:
        centimetres against metres)."""
        up = self.door.handle[2] - floor
        reach = self.shoulder_height - floor + max(self.arm_lengths.values())
        if up > reach:
            raise MobilityError(
                "the handle is %.2f m above the floor, out of the reach of '%s' (%.2f m at "
                "most): are the character and the scene at the same scale?" % (up, obj.name, reach)
            )
        across = 2 * float(self.widths.max())
        if across > self.door.width:
            raise MobilityError(
                "'%s' is %.2f m wide, narrower than '%s' (%.2f m across): widen the door, or "
                "check that the character and the scene are at the same scale"
                % (door_obj.name, self.door.width, obj.name, across)
            )

    def _half_widths(self, controller) -> np.ndarray:
        """(2,) how far the body reaches either side of its ground path on the clip's cycle,
        its capsules below and above half way from the hips to the shoulders (swinging hands
        and feet below, the shoulders and elbows above): the screen's widths."""
        centres, radii, _ = self.capsules.spheres(controller.world)
        local = np.einsum("nij,npj->npi", controller.ground_inverse[:, :3, :3], centres)
        local += controller.ground_inverse[:, None, :3, 3]
        side = np.abs(local[..., 0]) + radii
        high = local[..., 2] > (self.hip_height + self.shoulder_height) / 2
        return np.array([side[~high].max(initial=0.0), side[high].max(initial=0.0)])

    def walk(self, rng) -> tuple[tuple | None, str]:
        """(schedule, '') of a random path the walk follows to the goal, or (None, cause)."""
        candidate = candidate_path(rng, self.door, self.goal, self.size, self.radius, self._blocked)
        path = candidate.path
        if sharpest_turn(path) > 1.0 / self.radius:
            return None, "turning more sharply than the walk can in dark blue"
        # shorter strides than the walk's own give the hand time to open the door; none
        # shorter than the dark-blue forward steps, which the walk could not keep to
        k = rng.integers(len(self.strides))
        cause = self._screen(path) or self._arrival(candidate, k)
        if cause:
            return None, cause
        stride = self.strides[k]
        # a cycle ends on the arrival, the walk from there timed for the hand (`_arrival`)
        self.walked += 1
        approach = follow_path(path[: candidate.arrival + 1], self.steps, lookahead=stride)
        onward = follow_path(
            path[candidate.arrival :], self.steps, approach.placements[-1], lookahead=stride
        )
        miss = np.hypot(*(onward.placements[-1, :2] - self.goal))
        if not onward.schedule or miss > GOAL_TOLERANCE * self.size:
            return None, "ending away from the goal"
        return approach.schedule + onward.schedule, ""

    def _arrival(self, candidate, k: int) -> str:
        """Why walking on from the candidate's arrival would not let either hand open the door
        ('' when it would): straight cycles of the `k`th stride walked on from there, a screen
        for the walk that follows the path from there."""
        door = self.door.seen_from(candidate.placement(self.travel))
        first = ""
        for side in self.arms:
            problem = self._hold(door, side, *self.straight[k]).problem
            if not problem:
                return ""
            first = first or problem
        return "on arrival, " + first

    def _hold(self, door, side, world_s, body, radii, owner) -> DoorHold:
        """The hand of `side` on `door` for bones (T, B, 4, 4) and their body spheres (T, P, 3)
        of `radii` (P,) and capsules `owner` (P,) (all in the door's frame): the spheres of
        that arm, which takes the handle, left out."""
        others = ~self.arm_capsules[side][owner]
        shoulder = world_s[:, self.arms[side].upper, :3, 3]
        arm, margin = self.arm_lengths[side], MARGIN * self.size
        return hold_door(door, shoulder, arm, self.fps, body[:, others], radii[others], margin)

    def _trunk_depths(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(S, P) how deep the body on every other point (P, 2) of `path` enters each static
        mesh, a sphere as wide as the body's half width (`widths`) at the hips and at the
        shoulders, and those points."""
        if self._depths_of[0] is path:  # the path `_blocked` saw goes on to `_screen`
            return self._depths_of[1]
        along = path[::SCREEN_STEP]
        heights = (self.hip_height, self.shoulder_height)
        points = np.concatenate([np.c_[along, np.full(len(along), z)] for z in heights])
        world = points @ self.start[:3, :3].T + self.start[:3, 3]
        radii = np.repeat(self.widths, len(along))
        depth = self.obstacles.static_depths(world[None], radii)[:, 0]
        found = depth.reshape(len(depth), 2, len(along)).max(axis=1), along
        self._depths_of = (path, found)
        return found

    def _blocked(self, path: np.ndarray) -> np.ndarray | None:
        """The point (2,) of `path` where the trunk enters a static mesh deepest, if any."""
        depth, along = self._trunk_depths(path)
        if not depth.size or depth.max() <= 0:
            return None
        return along[int(np.argmax(depth.max(axis=0)))]

    def _screen(self, path: np.ndarray) -> str:
        """Why a path is not worth walking, from the path alone ('' when it may be): the trunk
        on the path would enter a mesh, or the path never passes within an arm and a shoulder
        of the handle. A heuristic: the walk keeps near its path, not on it."""
        depth, _ = self._trunk_depths(path)
        for k, obstacle in enumerate(self.obstacles.static):
            if depth[k].max() > 0:
                return "passing '%s' too near to walk by" % obstacle.name
        rise = self.door.handle[2] - self.shoulder_height
        reach = np.sqrt(max(max(self.arm_lengths.values()) ** 2 - rise**2, 0.0))
        gap = np.hypot(*(path - self.door.handle[:2]).T).min()
        if gap > reach + self.shoulder_width + self.stride / 4:
            return "out of the handle's reach"
        return ""

    def test(self, schedule, world: np.ndarray) -> tuple[DoorPlan | None, str]:
        """(plan, '') when the chained frames' bones (T, B, 4, 4, world) of `schedule` reach
        the handle with either hand, which walks the door open ahead of the body, and stay
        clear of every mesh, else (None, cause) of the hand that came closest."""
        world_s = self.to_start @ world
        spheres = self.capsules.spheres(world_s)
        causes = []
        for side, arm in self.arms.items():
            hold = self._hold(self.door, side, world_s, *spheres)
            if hold.problem:
                causes.append((np.inf, hold.problem))
                continue
            solved = solve_arm(arm, world_s, hold.target, hold.weight, self.grip)
            centres, radii, owner = _world_spheres(self.capsules, solved.world, self.start)
            skip = (hold.weight[:, None] > 0) & self.held_capsules[side][owner][None]
            depths = self.obstacles.depths(centres, radii, hold.swing, skip)
            worst = depths.max(axis=(1, 2))
            k = int(np.argmax(worst))
            if worst[k] <= PENETRATION * self.size:
                world = self.start @ solved.world
                return DoorPlan(tuple(schedule), world, hold, side, float(worst[k])), ""
            causes.append((worst[k], "hitting '%s'" % self.obstacles.names[k]))
        return None, min(causes)[1]


def plan_door(
    obj,
    door_obj,
    handle_obj,
    goal_obj,
    report=None,
    seed: int = SEED,
    tries: int = TRIES,
    progress=None,
):
    """Plan and bake the walk through the door: `<action> [door]` on the armature and
    `<door> [door]` on the door (its swing). Nothing is baked when no try is feasible.
    `progress(done, total)` is called after every try."""
    for label, thing in (("door", door_obj), ("handle", handle_obj), ("goal", goal_obj)):
        if thing is None:
            raise MobilityError("No %s: pick the %s object (Open Door)" % (label, label))
    if door_obj.type != "MESH":
        raise MobilityError(
            "door '%s' is a %s, not a mesh" % (door_obj.name, door_obj.type.lower())
        )
    if door_obj.rotation_mode not in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        raise MobilityError(
            "door '%s' turns by %s; its swing is keyed as its Z rotation: set its Rotation "
            "Mode to XYZ Euler" % (door_obj.name, door_obj.rotation_mode.replace("_", " ").lower())
        )
    if handle_obj.parent != door_obj:
        raise MobilityError(
            "handle '%s' is not a child of the door '%s': parent it to the door (Ctrl P) so it "
            "swings with it" % (handle_obj.name, door_obj.name)
        )
    _check_door_input(door_obj, handle_obj, goal_obj)
    built = build_controller(obj)
    preparing = time.perf_counter()
    tester = _Tester(obj, built.controller, door_obj, handle_obj, goal_obj)
    carry = tester.start @ built.controller.ground_inverse[0]  # the cycle to the walk's start
    prepared = time.perf_counter() - preparing
    rng = np.random.default_rng(seed)
    rejections: Counter = Counter()
    started = time.perf_counter()
    found = None
    for attempt in range(1, tries + 1):
        if progress is not None:
            progress(attempt - 1, tries)
        schedule, cause = tester.walk(rng)
        if schedule is None:
            rejections[cause] += 1
            continue
        world = carry @ cycle_bodies(built.controller, tester.closure, schedule)
        candidate, cause = tester.test(schedule, world)
        if candidate is None:
            rejections[cause] += 1
            continue
        searched = time.perf_counter() - started
        # the walk as it will be baked (legs solved): tested again
        checking = time.perf_counter()
        poses = chained_poses(built.controller, schedule, at_once=True)
        plan, cause = tester.test(schedule, np.array([p.world for p in poses]))
        if plan is None:
            rejections[cause + " once the legs are solved"] += 1
            continue
        found = (plan, poses, attempt, searched, time.perf_counter() - checking)
        break
    if found is None:
        summary = ", ".join("%d %s" % (n, c) for c, n in sorted(rejections.items()))
        raise MobilityError(
            "no feasible walk through '%s' in %d tries (%s); nothing was baked. Widen the "
            "doorway, move obstacles away or move the goal further beyond the door"
            % (door_obj.name, tries, summary)
        )
    plan, poses, attempt, searched, verify = found
    baked = generate_steps(
        obj, plan.schedule, kind=DOOR_KIND, at_once=True, built=built, poses=poses, world=plan.world
    )
    frames = built.controller.first_frame + np.arange(len(poses), dtype=float)
    door_action = _key_door(door_obj, plan.hold.swing, frames)
    baked.action["mobility_door"] = {
        "door": door_obj.name,
        "handle": handle_obj.name,
        "goal": goal_obj.name,
        "hand": plan.side,
        "held": [int(frames[plan.hold.held[0]]), int(frames[plan.hold.held[1]])],
        "reaching": [int(frames[k]) for k in np.flatnonzero(plan.hold.weight > 0)[[0, -1]]],
        "grip_m": tester.grip,
        "tries": attempt,
        "walked": tester.walked,
        "planning_ms": 1000 * searched,
        "check_ms": 1000 * verify,
        # [cause, count] commonest first, for the panel (JSON: causes outgrow IDProperty keys)
        "rejections": json.dumps(rejections.most_common()),
    }
    done = DoorResult(
        baked.action,
        door_action,
        plan,
        attempt,
        tester.walked,
        dict(rejections),
        prepared,
        searched,
        verify,
        int(frames[0]),
    )
    log.info("%s", done.describe())
    if report is not None:
        report({"INFO"}, done.describe())
    return done


PROBE = np.radians(30.0)  # the door's Z rotation is turned this much: the evaluated door follows


def _check_door_input(door_obj, handle_obj, goal_obj) -> None:
    """MobilityError unless the objects stand at finite places, the door has faces to test
    the walk against, and turning the door's own Z rotation turns the evaluated door (no
    driver or constraint holds it, or its swing would not show and the walk would pass
    through a closed door). Changes nothing: the probe turn is undone."""
    for label, thing in (("door", door_obj), ("handle", handle_obj), ("goal", goal_obj)):
        if not np.isfinite(np.array(thing.matrix_world)).all():
            raise MobilityError(
                "%s '%s' is at no finite place (its transform holds NaN or infinity): set its "
                "Location, Rotation and Scale to numbers" % (label, thing.name)
            )
    depsgraph = bpy.context.evaluated_depsgraph_get()
    if not len(door_obj.evaluated_get(depsgraph).data.polygons):
        raise MobilityError(
            "door '%s' has no faces: the walk is tested against the door's faces, so give it a "
            "leaf (a box of faces, say)" % door_obj.name
        )

    def yaw() -> float:
        m = door_obj.evaluated_get(depsgraph).matrix_world
        return float(np.arctan2(m[1][0], m[0][0]))

    closed, before = door_obj.rotation_euler.z, yaw()
    try:
        door_obj.rotation_euler.z = closed + PROBE
        bpy.context.view_layer.update()
        turned = float(np.angle(np.exp(1j * (yaw() - before))))
    finally:
        door_obj.rotation_euler.z = closed
        bpy.context.view_layer.update()
    if abs(turned - PROBE) > 1e-3:
        ad = door_obj.animation_data
        drivers = [d.data_path for d in ad.drivers if "rotation" in d.data_path] if ad else []
        holders = ["a driver on its %s" % drivers[0]] if drivers else []
        holders += ["its constraint '%s'" % c.name for c in door_obj.constraints if c.enabled]
        raise MobilityError(
            "door '%s' does not swing by its Z rotation: %s holds it (turning it %d deg turns "
            "the door %d deg), so the walk would pass through a closed door; remove or "
            "disable it"
            % (
                door_obj.name,
                " and ".join(holders) or "something other than its own rotation",
                round(np.degrees(PROBE)),
                round(np.degrees(turned)),
            )
        )


def _key_door(door_obj, swing: np.ndarray, frames: np.ndarray):
    """`<door> [door]`: the door's Z rotation, closed as it stands plus the swing, keyed per
    frame in a new action (the previous one replaced); its other channels are not keyed."""
    name = "%s [%s]" % (door_obj.name, DOOR_KIND)
    old = bpy.data.actions.get(name)
    if old is not None:
        bpy.data.actions.remove(old)
    closed = door_obj.rotation_euler.z
    action, slot = compat.new_action_for(door_obj, name)
    action.use_fake_user = True  # kept with the file whatever the door plays (README)
    action["mobility_door_closed"] = closed
    bag = compat.ensure_channelbag(action, slot)
    write_fcurve(bag, "rotation_euler", 2, frames, closed + swing, group="Object Transforms")
    return action
