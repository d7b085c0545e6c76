"""The scene's meshes as obstacles for the body capsules (core/body.py): one BVH tree per mesh
object in world space (mathutils.bvhtree), the door's at its closed pose, queried for the
nearest surface point of every capsule sphere near it; the door at another swing is the same
tree with the spheres turned back about its hinge."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from mathutils.bvhtree import BVHTree

from ..core.body import penetration

# A mesh whose top stays this close above the floor (m for a 0.9 m leg) is ground, not an
# obstacle: the feet stand on it.
FLOOR_CLEARANCE = 0.02
# Slack (m) when whole frames are found far from an obstacle by a cheaper sum than the box test
CULL_SLACK = 1e-6
# Slack (of the mesh's distance from the world origin, at least 1 m) for the tree's single
# precision when a sphere is found clear of the faces unqueried
CLEAR_SLACK = 1e-4
# A face this far (the same unit) off its own plane is not flat: its mesh is queried sphere
# by sphere
FLAT = 1e-6


@dataclass(frozen=True)
class Obstacle:
    name: str
    tree: BVHTree  # world space (the door's: closed)
    to_local: np.ndarray  # (4, 4) world to the object's own axes (scale removed)
    lo: np.ndarray  # (3,) bounding box in those axes: a thin wall's is a thin slab
    hi: np.ndarray
    faces: Faces | None  # its faces in those axes, None unless all are flat


@dataclass(frozen=True)
class Faces:
    """An obstacle's F flat faces in its own axes: their boxes, outward planes and corners."""

    lo: np.ndarray  # (F, 3)
    hi: np.ndarray  # (F, 3)
    normal: np.ndarray  # (F, 3) unit, outward (the faces' winding)
    offset: np.ndarray  # (F,) normal . a point of the face
    boxed: np.ndarray  # (F,) bool: the face is its box (a rectangle along the axes)
    corners: np.ndarray  # (C, 3) every face's corners, face after face
    first: np.ndarray  # (F,) each face's first corner in `corners`
    slack: float  # CLEAR_SLACK in scene units

    def clear(self, points: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(M,) True for the points (M, 3) whose spheres of `radii` (M,) `_depths`' query would
        find at no depth: farther than their radius from every face, and not behind any face
        that can be their nearest by half their distance (its inside test)."""
        square = np.zeros((len(points), len(self.lo)))
        for k in range(3):  # (axis by axis: quicker than one (M, F, 3) array)
            x = points[:, k, None]
            gap = np.maximum(np.maximum(self.lo[:, k] - x, x - self.hi[:, k]), 0.0)
            square += gap * gap
        apart = np.sqrt(square)  # (M, F) at most the distance to each face
        beyond = apart.copy()  # (M, F) at least the distance: a boxed face's is its box's
        if not self.boxed.all():
            to_corner = np.linalg.norm(points[:, None] - self.corners, axis=-1)
            unboxed = np.flatnonzero(~self.boxed)
            beyond[:, unboxed] = np.minimum.reduceat(to_corner, self.first, axis=1)[:, unboxed]
        nearest = beyond.min(axis=1) + self.slack  # the nearest face is no farther
        behind = self.offset - points @ self.normal.T
        can_be_nearest = apart <= nearest[:, None]
        inside = can_be_nearest & (behind > 0.5 * apart - self.slack)
        return (apart.min(axis=1) > radii + self.slack) & ~inside.any(axis=1)


def _faces(local: np.ndarray, polys: list, unit: float) -> Faces | None:
    """`Faces` of the polygons (vertex indices into `local` (V, 3)), None unless all are flat
    (within FLAT `unit`s). All faces at once: each face's corners run on in one array."""
    if not polys:
        return None
    tolerance = FLAT * unit
    counts = np.array([len(p) for p in polys])
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    face = np.repeat(np.arange(len(polys)), counts)  # the face of each corner
    corners = local[np.concatenate([np.asarray(p) for p in polys])]
    following = local[np.concatenate([np.roll(p, -1) for p in polys])]
    # Newell's normal: the polygon's area vector (twice its area), out on its winding's side
    area = np.add.reduceat(np.cross(corners, following), first)
    length = np.linalg.norm(area, axis=1)
    if np.any(length < 1e-12):
        return None
    normal = area / length[:, None]
    plane = np.sum(corners * normal[face], axis=1)
    if np.any(np.maximum.reduceat(plane, first) - np.minimum.reduceat(plane, first) > tolerance):
        return None
    lo, hi = np.minimum.reduceat(corners, first), np.maximum.reduceat(corners, first)
    # a rectangle along two axes (its corners its box's, its area the box's) is as far from
    # any point as its box
    extent = hi - lo
    at_bound = (np.abs(corners - lo[face]) <= tolerance) | (np.abs(corners - hi[face]) <= tolerance)
    box_area = np.prod(np.sort(extent, axis=1)[:, 1:], axis=1)
    boxed = (
        (counts == 4)
        & (np.sum(extent <= tolerance, axis=1) == 1)
        & (np.minimum.reduceat(at_bound.all(axis=1).astype(int), first) == 1)
        & (np.abs(length / 2 - box_area) <= tolerance * extent.max(axis=1))
    )
    offset = np.add.reduceat(plane, first) / counts
    return Faces(lo, hi, normal, offset, boxed, corners, first, CLEAR_SLACK * unit)


def _obstacle(name, tree: BVHTree, points: np.ndarray, polys: list, axes: np.ndarray) -> Obstacle:
    """One obstacle of `tree` and its vertices `points`, its box in the frame `axes` (4, 4)."""
    rot = axes[:3, :3] / np.linalg.norm(axes[:3, :3], axis=0)
    to_local = np.eye(4)
    to_local[:3, :3] = rot.T
    to_local[:3, 3] = -rot.T @ axes[:3, 3]
    local = points @ to_local[:3, :3].T + to_local[:3, 3]
    # the faces' boxes bound distances in axes that keep them (not a sheared object's; the
    # matrices are single precision)
    rigid = np.allclose(rot.T @ rot, np.eye(3), atol=1e-5)
    unit = max(1.0, float(np.abs(points).max())) if len(points) else 1.0
    faces = _faces(local, polys, unit) if rigid else None
    return Obstacle(name, tree, to_local, local.min(axis=0), local.max(axis=0), faces)


def _world_tree(objects, depsgraph) -> tuple[BVHTree, np.ndarray, list]:
    """One tree of the evaluated meshes of `objects` in world space, its vertices and faces."""
    verts, polys = [], []
    for obj in objects:
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            co = np.empty(3 * len(mesh.vertices))
            mesh.vertices.foreach_get("co", co)
            m = np.array(obj.matrix_world)
            world = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
            base = sum(len(v) for v in verts)
            polys += [[base + i for i in p.vertices] for p in mesh.polygons]
            verts.append(world)
        finally:
            evaluated.to_mesh_clear()
    points = np.concatenate(verts) if verts else np.zeros((0, 3))
    tree = BVHTree.FromPolygons([tuple(p) for p in points], polys)
    return tree, points, polys


def _hierarchy(obj) -> list:
    """`obj` and its mesh descendants (a handle or a knob modelled on the door)."""
    return [obj] + [c for c in obj.children_recursive if c.type == "MESH"]


class SceneObstacles:
    """The walls and obstacles (every visible mesh but the character's and the floor's) and the
    door (a mesh object whose origin is its hinge, swinging about its vertical axis)."""

    def __init__(self, context, rig, door=None, floor: float = 0.0, size: float = 1.0):
        depsgraph = context.evaluated_depsgraph_get()
        own = set(rig.children_recursive)  # the character's own meshes
        door_parts = set(_hierarchy(door)) if door is not None else set()
        self.static: list[Obstacle] = []
        for obj in context.scene.objects:
            if obj.type != "MESH" or obj in own or obj in door_parts or not obj.visible_get():
                continue
            if any(m.type == "ARMATURE" and m.object == rig for m in obj.modifiers):
                continue
            tree, points, polys = _world_tree([obj], depsgraph)
            obstacle = _obstacle(obj.name, tree, points, polys, np.array(obj.matrix_world))
            if obstacle.hi[2] + obstacle.to_local[2, 3] <= floor + FLOOR_CLEARANCE * size:
                continue
            self.static.append(obstacle)
        self.door = None
        self.hinge = np.array(door.matrix_world.translation)[:2] if door is not None else None
        if door is not None and door.type == "MESH":
            tree, points, polys = _world_tree(_hierarchy(door), depsgraph)
            self.door = _obstacle(door.name, tree, points, polys, np.array(door.matrix_world))
            # the door at any swing stays within this distance of its hinge (seen from above)
            self.door_reach = float(np.max(np.linalg.norm(points[:, :2] - self.hinge, axis=1)))
            self.door_z = (float(points[:, 2].min()), float(points[:, 2].max()))

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.static] + ([self.door.name] if self.door else [])

    def depths(self, centres: np.ndarray, radii: np.ndarray, swing=None, skip=None) -> np.ndarray:
        """(O, N, P) how deep each sphere (centres (N, P, 3), radii (P,)) enters each obstacle
        (`names` order) on each of N frames, the door turned by `swing` (N,) radians about its
        hinge (counter-clockwise seen from above). `skip` (N, P) bool: spheres not to test
        against the door (a hand holding its handle)."""
        out = np.zeros((len(self.names),) + centres.shape[:2])
        out[: len(self.static)] = self.static_depths(centres, radii)
        if self.door is not None:
            # only frames with a sphere within the door's reach of its hinge can touch it
            reach = float(radii.max()) + CULL_SLACK
            rel = centres[..., :2] - self.hinge
            close = np.sum(rel * rel, axis=-1) < (self.door_reach + reach) ** 2
            close &= (centres[..., 2] > self.door_z[0] - reach) & (
                centres[..., 2] < self.door_z[1] + reach
            )
            frames = np.flatnonzero(close.any(axis=1))
            if len(frames):
                turned = centres[frames]
                if swing is not None:
                    turned = turned.copy()
                    a = -np.asarray(swing, dtype=float)[frames, None]
                    c, s = np.cos(a), np.sin(a)
                    rel = rel[frames]
                    turned[..., 0] = self.hinge[0] + c * rel[..., 0] - s * rel[..., 1]
                    turned[..., 1] = self.hinge[1] + s * rel[..., 0] + c * rel[..., 1]
                held = None if skip is None else skip[frames]
                out[-1][frames] = self._depths(self.door, turned, radii, held)
        return out

    def static_depths(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(S, N, P) ``depths`` for the static obstacles alone (not the door)."""
        out = np.zeros((len(self.static),) + centres.shape[:2])
        for k, obstacle in enumerate(self.static):
            out[k] = self._depths(obstacle, centres, radii)
        return out

    @staticmethod
    def _depths(obstacle: Obstacle, centres, radii, skip=None) -> np.ndarray:
        """(N, P) how deep each sphere (centres (N, P, 3), radii (P,)) enters `obstacle`, the
        spheres `skip` (N, P) marks left out."""
        depth = np.zeros(centres.shape[:2])
        # only frames reaching its box along its thinnest axis (a wall's across) can touch it
        k = int(np.argmin(obstacle.hi - obstacle.lo))
        across = centres @ obstacle.to_local[k, :3] + obstacle.to_local[k, 3]
        reach = radii + CULL_SLACK
        kept = np.flatnonzero(
            np.any((across > obstacle.lo[k] - reach) & (across < obstacle.hi[k] + reach), axis=1)
        )
        if not len(kept):
            return depth
        if len(kept) < len(centres):  # the others at no depth: the kept frames measured alone
            centres = centres[kept]
            skip = None if skip is None else skip[kept]
        # only spheres reaching into the bounding box (in the object's axes) can touch the mesh
        local = centres @ obstacle.to_local[:3, :3].T + obstacle.to_local[:3, 3]
        near = np.all(
            (local > obstacle.lo - radii[:, None]) & (local < obstacle.hi + radii[:, None]),
            axis=-1,
        )
        if skip is not None:
            near &= ~skip
        frames, spheres = np.nonzero(near)
        if len(frames) and obstacle.faces is not None:
            # most spheres in the box (through a doorway) are clear of its faces: not queried
            unclear = ~obstacle.faces.clear(local[frames, spheres], radii[spheres])
            frames, spheres = frames[unclear], spheres[unclear]
        if not len(frames):
            return depth
        points = centres[frames, spheres]
        # the tree's query is the one call per sphere; the rest is numpy
        nearest = [obstacle.tree.find_nearest(p) for p in points.tolist()]
        missed = np.array([n[0] is None for n in nearest])
        hit = [n for n in nearest if n[0] is not None]
        found = np.full(len(points), np.inf)
        inside = np.zeros(len(points), dtype=bool)
        if hit:
            # one flat array of (location, normal, distance) rows: far quicker than per Vector
            rows = chain.from_iterable((*n[0], *n[1], n[3]) for n in hit)
            flat = np.fromiter(rows, float, 7 * len(hit)).reshape(-1, 7)
            location, normal, distance = flat[:, :3], flat[:, 3:6], flat[:, 6]
            offset = points[~missed] - location
            found[~missed] = distance
            # inside, the nearest surface point lies straight along a face's inward normal;
            # outside, beside an edge, the offset is square to the face (a dot product of 0)
            inside[~missed] = np.sum(offset * normal, axis=1) < -0.5 * distance
        depth[kept[frames], spheres] = penetration(found, inside, radii[spheres])
        return depth
