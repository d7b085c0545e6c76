"""Open a door and walk through it (paper, Figure 8): the scene read (the door, its handle
and the goal in the controller's start frame, the meshes as obstacles), the search run
(core/door.py), and the first feasible walk baked with the arm holding the handle while the
door swings open, and the door's swing keyed in its own new action."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.door import DoorPlan, DoorSearch, Doorway, search_door
from ..core.errors import MobilityError
from ..core.rotations import affine_inverse
from ..core.words import count
from . import compat
from .analysis import build_controller
from .keys import write_fcurve
from .obstacles import SceneObstacles
from .steps import chained_poses, generate_steps

log = logging.getLogger(__name__)
TRIES = 1500  # candidate paths before giving up (most are turned down before the walk)
SEED = 1
DOOR_KIND = "door"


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
    fps: float = 30.0
    capture_elbow: float = 0.0  # rad/s: the clip's fastest elbow
    processor_seconds: float = 0.0  # `seconds` in processor time (what load does not inflate)
    stride: float = 0.0  # m: the walk's own (its cycles' strides are this plus their stretch)

    def strides(self) -> list[float]:
        """The stride (m) of each cycle walked: slowed for the door, then picking up again."""
        return [self.stride + float(cycle[0]) for cycle in self.plan.schedule]

    def describe(self) -> str:
        commonest = sorted(self.rejections.items(), key=lambda item: -item[1])
        rejected = ", ".join("%d %s" % (n, cause) for cause, n in commonest)
        grab, release = (self.first_frame + k for k in self.plan.hold.held)
        swing = np.abs(self.plan.hold.swing)
        k = self.plan.hold.held[1]
        speed = (swing[k + 1] - swing[k]) * self.fps if k + 1 < len(swing) else 0.0
        handle = self.first_frame + self.plan.hold.on_handle
        where = (
            "on its handle" if handle >= release else "its handle until %d, then the leaf" % handle
        )
        return (
            "Baked '%s' and '%s': %s (strides %s m, the walk's own %.2f), the %s hand on the "
            "door from frame %d to %d (%s), let go turning %.0f deg/s, the door slowing to %.0f "
            "deg; "
            "the elbow at most %.0f deg/s (the capture's fastest: %.0f); found on try %d (%d "
            "walked) in %.0f ms (rejected: %s), checked in %.0f ms, after %.0f ms preparing"
            % (
                self.action.name,
                self.door_action.name,
                count(len(self.plan.schedule), "cycle"),
                ", ".join("%.2f" % x for x in self.strides()),
                self.stride,
                "left" if self.plan.side == "l" else "right",
                grab,
                release,
                where,
                np.degrees(speed),
                np.degrees(swing[-1]),
                np.degrees(self.plan.elbow),
                np.degrees(self.capture_elbow),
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
    # the face the palm pushes: the bounding box's side toward the walker (its local x axis
    # the leaf's length; the hinge may sit on either face, not in the leaf's middle)
    toward = local_to_start((0.0, 1.0, 0.0))[:2] - hinge
    y = corners[:, 1].max() if toward @ through < 0 else corners[:, 1].min()
    face = np.array([local_to_start((0.0, y, 0.0))[:2], local_to_start((edge, y, 0.0))[:2]])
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
        face=face,
    )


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
    controller = built.controller
    preparing = time.perf_counter()
    to_start = affine_inverse(controller.first_ground)  # the walk starts where the character stands
    goal = (to_start @ np.array([*goal_obj.matrix_world.translation, 1.0]))[:2]
    door = _door_in_start_frame(door_obj, handle_obj, goal, to_start)
    size = controller.analysis.size_factor
    floor = controller.analysis.contacts.floor
    obstacles = SceneObstacles(bpy.context, obj, door_obj, floor, size)
    names = (obj.name, door_obj.name, goal_obj.name)
    search = DoorSearch(controller, door, goal, obstacles, names)
    prepared = time.perf_counter() - preparing

    def chain(schedule):
        return chained_poses(controller, schedule, at_once=True)

    found = search_door(search, chain, seed, tries, progress)
    plan, poses, attempt = found.plan, found.poses, found.tries
    searched, verify, rejections = found.seconds, found.verify_seconds, found.rejections
    baked = generate_steps(
        obj, plan.schedule, kind=DOOR_KIND, at_once=True, built=built, poses=poses, world=plan.world
    )
    frames = built.controller.first_frame + np.arange(len(poses), dtype=float)
    door_action = _key_door(door_obj, plan.hold.swing, frames)
    done = DoorResult(
        baked.action,
        door_action,
        plan,
        attempt,
        search.walked,
        dict(rejections),
        prepared,
        searched,
        verify,
        int(frames[0]),
        controller.clip.fps,
        search.elbow,
        found.processor_seconds,
        search.stride,
    )
    baked.action["mobility_door"] = {
        "door": door_obj.name,
        "handle": handle_obj.name,
        "goal": goal_obj.name,
        "hand": plan.side,
        "held": [int(frames[plan.hold.held[0]]), int(frames[plan.hold.held[1]])],
        "reaching": [int(frames[k]) for k in np.flatnonzero(plan.hold.weight > 0)[[0, -1]]],
        "on_handle": int(frames[plan.hold.on_handle]),
        "elbow_deg_s": float(np.degrees(plan.elbow)),
        "capture_elbow_deg_s": float(np.degrees(search.elbow)),
        "grip_m": search.grip,
        "strides_m": done.strides(),
        "tries": attempt,
        "walked": search.walked,
        "planning_ms": 1000 * searched,
        "check_ms": 1000 * verify,
        # [cause, count] commonest first, for the panel (JSON: causes outgrow IDProperty keys)
        "rejections": json.dumps(rejections.most_common()),
    }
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
