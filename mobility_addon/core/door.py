"""Open a door and walk through it (paper, Figure 8): random candidate paths from the walker's
start through the handle's reach and the doorway to a goal, kept within the controller's
sharpest dark-blue radius, and the door's swing while the hand holds its handle.

Everything is in the controller's start frame (x right, y forward, metres; angles counter-
clockwise seen from above), as the curve follower's. No bpy: the scene's meshes are tested by
the Blender side (blender/obstacles.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .arm import reach_weights
from .controller import Controller
from .planner import StepSet

REACH = 0.95  # of the arm's length: the most the grip is asked to reach from the shoulder
OPEN = np.radians(85.0)  # where the door swings to
WIDEST = np.radians(100.0)  # the most it swings to make way for the body
PUSH = np.radians(45.0)  # per second: the hand's steady push once it holds the handle
SHOVE = np.radians(200.0)  # per second: the fastest the hand swings the door ahead of the body
COAST = np.radians(60.0)  # per second: the least speed a released door swings on at
MARGIN = 0.03  # m (for a 0.9 m leg) the door's leaf keeps from the body's capsules
HOLD = 0.1  # s: the hand holds the handle at least this long
EASE = 0.4  # s the arm eases in before the grab and out after the release
SPACING = 0.05  # m between the points of a candidate path (for a 0.9 m leg)
DRAWS = 20  # path shapes drawn per try for one no sharper than the walk's dark-blue turns
CLEAR = 0.5  # m (for a 0.9 m leg) from the doorway: a mesh passed too near there is no detour's


@dataclass(frozen=True)
class Doorway:
    """A hinged door in the start frame: its hinge (2,), its handle when closed (3,), which
    way it swings open away from the walker (`sign` of the Z rotation), the opening's centre
    (2,), the direction through it toward the goal (2,), the one along the wall from the hinge
    to the free edge (2,), and the opening's width (m). Its leaf, for making way for the body:
    how far it reaches either side of the line from the hinge along it (`thickness`, m, its
    half thickness and any offset), and the heights of its bottom and top (m)."""

    hinge: np.ndarray
    handle: np.ndarray
    sign: float
    centre: np.ndarray
    through: np.ndarray
    along: np.ndarray
    width: float
    thickness: float = 0.0
    bottom: float = -np.inf
    top: float = np.inf

    def handle_at(self, swing) -> np.ndarray:
        """(..., 3) the handle with the door turned by `swing` (...) radians (signed)."""
        swing = np.asarray(swing, dtype=float)
        rel = self.handle[:2] - self.hinge
        c, s = np.cos(swing), np.sin(swing)
        x = self.hinge[0] + c * rel[0] - s * rel[1]
        y = self.hinge[1] + s * rel[0] + c * rel[1]
        return np.stack([x, y, np.full_like(x, self.handle[2])], axis=-1)

    def seen_from(self, placement) -> Doorway:
        """The doorway in the frame of a placement (x, y, yaw) of this frame: its origin there,
        facing its +y."""
        x, y, yaw = placement
        c, s = np.cos(yaw), np.sin(yaw)
        back = np.array([[c, s], [-s, c]])  # the placement's turn undone

        def point(p):
            return back @ (np.asarray(p[:2]) - (x, y))

        handle = np.array([*point(self.handle), self.handle[2]])
        return replace(
            self,
            hinge=point(self.hinge),
            handle=handle,
            centre=point(self.centre),
            through=back @ self.through,
            along=back @ self.along,
        )

    def reachable_openings(self, shoulder: np.ndarray, reach: float):
        """(lo, hi) (N,) the openings (radians away from the walker) that put the handle within
        `reach` of shoulders (N, 3); lo > hi where none does."""
        rel = self.handle[:2] - self.hinge
        radius = np.hypot(*rel)
        across = reach**2 - (self.handle[2] - shoulder[:, 2]) ** 2  # horizontal reach squared
        to = shoulder[:, :2] - self.hinge
        d = np.hypot(to[:, 0], to[:, 1])
        cos = (radius**2 + d**2 - np.maximum(across, 0.0)) / np.maximum(2 * radius * d, 1e-12)
        half = np.where((across > 0) & (cos <= 1.0), np.arccos(np.clip(cos, -1.0, 1.0)), -1.0)
        middle = np.arctan2(to[:, 1], to[:, 0]) - np.arctan2(rel[1], rel[0])
        middle = np.angle(np.exp(1j * middle)) * self.sign
        return middle - half, middle + half

    def opening_needed(self, centres: np.ndarray, radii: np.ndarray, margin: float = 0.0):
        """(N,) the least opening (radians away from the walker) whose leaf clears spheres
        (N, P, 3) of `radii` (P,) by `margin` on each of N frames, 0 where the closed door does:
        a sphere the leaf would sweep through (within `width` of the hinge, on the swing's side
        or touching the closed leaf) must lie behind the leaf, on its hinge side."""
        near = np.broadcast_to(radii + self.thickness + margin, centres.shape[:-1])
        rel = centres[..., :2] - self.hinge
        d = np.hypot(rel[..., 0], rel[..., 1])
        level = (centres[..., 2] + radii > self.bottom) & (centres[..., 2] - radii < self.top)
        frames, spheres = np.nonzero(level & (d - near < self.width))  # the leaf can reach
        rel, d, near = rel[frames, spheres], d[frames, spheres], near[frames, spheres]
        angle = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(self.along[1], self.along[0])
        angle = np.angle(np.exp(1j * angle)) * self.sign  # from the closed leaf, toward open
        # the angles either side of the sphere where the leaf (0..width from the hinge) touches
        # it: tangent to the leaf's side, or, past its free edge, at that edge
        tangent = np.arcsin(np.clip(near / np.maximum(d, 1e-12), 0.0, 1.0))
        along_leaf = np.sqrt(np.maximum(d**2 - near**2, 0.0)) <= self.width
        cos_edge = (d**2 + self.width**2 - near**2) / np.maximum(2 * d * self.width, 1e-12)
        edge = np.arccos(np.clip(cos_edge, -1.0, 1.0))
        half = np.where(d <= near, np.inf, np.where(along_leaf, tangent, edge))  # at the hinge
        swept = (angle + half > 0) & (angle - half < WIDEST)
        out = np.zeros(centres.shape[0])
        np.maximum.at(out, frames[swept], (angle + half)[swept])
        return out


def hermite_path(points: np.ndarray, tangents: np.ndarray, spacing: float) -> np.ndarray:
    """(Q, 2) a C1 curve through `points` (P, 2) leaving each along its tangent (P, 2, with
    the tangent's length as the cubic Hermite weight), sampled about `spacing` apart."""
    out = [points[:1]]
    for k in range(len(points) - 1):
        p0, p1, m0, m1 = points[k], points[k + 1], tangents[k], tangents[k + 1]
        steps = max(int(np.ceil(np.hypot(*(p1 - p0)) * 1.3 / spacing)), 2)
        t = (np.arange(1, steps + 1) / steps)[:, None]
        h00, h10 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t
        h01, h11 = -2 * t**3 + 3 * t**2, t**3 - t**2
        out.append(h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1)
    return np.concatenate(out)


def sharpest_turn(path: np.ndarray) -> float:
    """The largest curvature (1/m) along a sampled path (Q, 2): the turn between successive
    steps over their mean length."""
    d = np.diff(path, axis=0)
    lengths = np.hypot(*d.T)
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    return float((turn / np.maximum(0.5 * (lengths[1:] + lengths[:-1]), 1e-9)).max())


def shortest_stride(step_set: StepSet) -> float:
    """The shortest chord (m) of the controller's dark-blue steps that walk forward (no final
    orientation of their own, as `follow.sharpest_radius` takes them): the slowest the walk
    keeps to its path in dark blue."""
    params, moves = step_set.params, step_set.moves
    forward = np.abs(params[:, 2]) <= np.abs(params[:, 2]).min() + 1e-9
    return float(np.hypot(*moves[forward, :2].T).min())


@dataclass(frozen=True)
class Candidate:
    """A path (Q, 2) and the index of its point before the door, where a cycle of the walk
    ends (the walk's arrival at the door)."""

    path: np.ndarray
    arrival: int

    def placement(self, travel: float = 0.0) -> np.ndarray:
        """(x, y, yaw) of the walker at the arrival, facing along the path less the walk's
        `travel` (how far its travel heads off its facing)."""
        k = self.arrival
        d = self.path[k + 1] - self.path[k - 1]
        return np.array([*self.path[k], np.arctan2(-d[0], d[1]) - travel])


def candidate_path(
    rng: np.random.Generator,
    door: Doorway,
    goal: np.ndarray,
    size: float,
    radius: float = np.inf,
    blocked=None,
) -> Candidate:
    """A random smooth path (Q, 2) from the start (facing +y) to a point before the door toward
    the handle's side (up to in front of the wall beside it, to reach the handle from there),
    leaving it about square to the doorway, on to the goal, and that point's index. Where
    `blocked(path)` names a point (2,) the path passes a mesh too near, away from the doorway,
    the path detours to a random side of it on its way to the door or after it. A shape
    sharper than `radius` (the walk's sharpest dark-blue turn) is drawn again, DRAWS times at
    most (the last one is returned)."""
    goal = np.asarray(goal[:2], dtype=float)
    for _ in range(DRAWS):
        before = door.centre - door.through * rng.uniform(0.4, 1.5) * size
        before += door.along * rng.uniform(-0.1, 0.8) * door.width
        leave = _turned(door.through, rng.uniform(-0.35, 0.35))  # radians off square
        weights = rng.uniform(1.1, 1.6, 4)
        points = [np.zeros(2), before, goal]
        directions = [np.array([0.0, 1.0]), leave, _unit(goal - before)]
        path = _smooth(points, directions, weights, size)
        if sharpest_turn(path) > 1.0 / radius:
            continue
        at = None if blocked is None else blocked(path)
        if at is None or abs((at - door.centre) @ door.through) < CLEAR * size:
            # (too near the doorway, no detour helps)
            return _candidate(path, before)
        beyond = (at - door.centre) @ door.through
        leg = int(beyond > 0)
        way = goal - before if leg else before
        start = points[leg]
        share = np.clip((at - start) @ way / (way @ way), 0.35, 0.65)
        offset = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.9) * size
        points.insert(leg + 1, start + share * way + _turned(_unit(way), np.pi / 2) * offset)
        directions.insert(leg + 1, _unit(way))
        path = _smooth(points, directions, weights, size)
        if sharpest_turn(path) <= 1.0 / radius:
            return _candidate(path, before)
    return _candidate(path, before)


def _candidate(path: np.ndarray, before: np.ndarray) -> Candidate:
    return Candidate(path, int(np.argmin(np.hypot(*(path - before).T))))


def _smooth(points, directions, weights, size: float) -> np.ndarray:
    """The Hermite path through `points` leaving each along its direction, its tangents the
    shorter chord beside each point times `weights`."""
    points = np.array(points)
    chords = np.hypot(*np.diff(points, axis=0).T)
    lengths = np.concatenate([chords[:1], np.minimum(chords[:-1], chords[1:]), chords[-1:]])
    tangents = np.array(directions) * (lengths * weights[: len(points)])[:, None]
    return hermite_path(points, tangents, SPACING * size)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(np.hypot(*v), 1e-9)


def _turned(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@dataclass(frozen=True)
class DoorHold:
    """The hand on the handle: the door's swing per frame (signed radians), the arm's IK
    weight and wrist target per frame, the held frames (grab, release), and why it failed."""

    swing: np.ndarray  # (N,)
    weight: np.ndarray  # (N,)
    target: np.ndarray  # (N, 3)
    held: tuple[int, int]
    problem: str = ""


def hold_door(
    door: Doorway,
    shoulder: np.ndarray,
    arm: float,
    fps: float,
    centres: np.ndarray,
    radii: np.ndarray,
    margin: float = 0.0,
) -> DoorHold:
    """The door's swing and the hand on its handle, for a walk whose shoulder is at (N, 3) and
    whose body spheres (the holding arm left out) are at (N, P, 3) of `radii` per frame: the
    door is walked open. The hand takes the closed handle HOLD before the body needs the door to
    move (or as soon as it can reach it, if later) and pushes it steadily (PUSH); where the body
    coming on needs the leaf further open, the hand swings it there ahead of the body, in time
    (at most SHOVE fast), and it holds the handle for as long as it stays within reach (at
    least HOLD). Released, the door swings on (at
    least COAST), slowing evenly to a stop at OPEN (or wider, where the body needs it)."""
    n = len(shoulder)
    tau = np.arange(n, dtype=float)
    need = np.minimum(np.maximum.accumulate(door.opening_needed(centres, radii, margin)), WIDEST)
    # the least swing at most SHOVE fast that is as open as the body needs on every frame
    shove = SHOVE / fps
    ahead = np.maximum.accumulate((need - shove * tau)[::-1])[::-1] + shove * tau
    lo, hi = door.reachable_openings(shoulder, REACH * arm)
    reachable = (lo <= 1e-9) & (hi >= -1e-9)  # the closed handle
    if not reachable.any():  # (one cause for all distances: the rejections are counted by it)
        return _failed(n, "the handle stays out of the hand's reach")
    moves = int(np.argmax(ahead > 1e-9)) if ahead.max() > 1e-9 else n  # the door must move
    hold = max(round(HOLD * fps), 1)
    # the hand takes the handle HOLD before the door must move, or as soon as it can after
    within = np.flatnonzero(reachable[: max(moves - hold, 0) + 1])
    grab = int(within[-1]) if len(within) else int(np.argmax(reachable))
    if grab > moves or not reachable[grab : moves + 1].all():
        return _failed(n, "reaching the closed door before the hand reaches its handle")
    push = PUSH / fps
    since = np.maximum(tau - grab, 0.0)
    widest = max(OPEN, float(need.max()))
    opened = np.maximum(ahead, np.minimum(push * since, widest))
    reachable = (lo <= opened + 1e-9) & (opened <= hi + 1e-9)
    lost = np.flatnonzero(~reachable[grab:])
    release = grab + (int(lost[0]) - 1 if len(lost) else n - 1 - grab)
    if release - grab < hold and release < n - 1:
        return _failed(n, "the handle leaves the hand's reach as soon as the door swings")
    # released, the door swings on at its speed (at least COAST), slowing evenly to a stop
    at = opened[release]
    speed = max(at - opened[max(release - 1, 0)], COAST / fps)
    left = max(widest - at, 0.0)
    after = tau[release:] - release
    stop = 2 * left / speed
    slowing = speed * after - speed**2 * after**2 / (4 * left + 1e-12)
    coast = at + np.where(after < stop, slowing, left)
    opened[release:] = np.maximum(coast, ahead[release:])
    swing = door.sign * opened
    weight = reach_weights(n, (grab, release), round(EASE * fps))
    return DoorHold(swing, weight, door.handle_at(swing), (grab, release))


def _failed(n: int, problem: str) -> DoorHold:
    return DoorHold(np.zeros(n), np.zeros(n), np.zeros((n, 3)), (0, -1), problem)


def cycle_bodies(controller: Controller, closure: float, schedule) -> np.ndarray:
    """World bone matrices (T, B, 4, 4) of chained cycles, each deformed on its own by the batch
    controller (legs solved; the turn with the chain's heading closure, as a chained cycle
    turns) and set down where the cycle before ends: the streamer's chain but for the eased
    joins and the plants carried across them (millimetres at the feet), for testing many paths
    fast. Frames as the streamer's: a cycle's first frame is the previous one's last."""
    p = np.asarray(schedule, dtype=float)
    pose = controller.pose(p[:, 0], p[:, 1] + closure, p[:, 2])
    ends = pose.trajectory.matrices()[:, -1]  # (K, 4, 4) each cycle's end from the clip's start
    to_origin = controller.ground_inverse[0]
    place = np.eye(4)
    out = []
    for k in range(len(p)):
        world = pose.world[k] if k == 0 else pose.world[k, 1:]
        out.append(np.where(controller.moved[:, None, None], place @ world, world))
        place = place @ ends[k] @ to_origin
    return np.concatenate(out)
