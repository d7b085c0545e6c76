"""Plan Open Door on a scene and render the result with Workbench: the body's capsules on a few
frames of Blender's evaluated pose overlaid, each with the door at its swing of that frame,
coloured from blue (first) to orange (last), seen from above and behind the walker; with
`--push`, the push close up: frames from the hand's reach to after its release, each alone,
from the side (top row) and from above (bottom row), tiled into one picture.

    python scripts/render_door.py [--blend sample_blends/door.blend] [--out door.png]
        [--frames 7] [--seed 1] [--push push.png]
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector
from mobility_cli import addon_package
from render_map import quiet_blender

ROOT = Path(__file__).resolve().parent.parent
SIDES = 12  # faces around a capsule
RINGS = 4  # rings on each of its round ends
FIRST, LAST = np.array([0.15, 0.35, 0.85]), np.array([0.95, 0.55, 0.15])  # colours of the frames


def capsule_mesh(name: str, segments: np.ndarray, radii: np.ndarray):
    """One mesh of closed capsules around segments (C, 2, 3) of radii (C,)."""
    verts, faces = [], []
    around = 2 * np.pi * np.arange(SIDES) / SIDES
    # the profile from one pole to the other: (offset along the axis in radii, ring radius)
    polar = np.linspace(0.0, np.pi / 2, RINGS + 1)
    profile = [(-np.cos(a), np.sin(a), 0) for a in polar] + [
        (np.sin(a), np.cos(a), 1) for a in polar
    ]
    for (a, b), r in zip(segments, radii):
        axis = b - a
        length = np.linalg.norm(axis)
        axis = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        first = len(verts)
        for along, ring, end in profile:
            centre = (b if end else a) + along * r * axis
            verts += list(
                centre + r * ring * (np.cos(around)[:, None] * u + np.sin(around)[:, None] * v)
            )
        for k in range(len(profile) - 1):
            for j in range(SIDES):
                i0 = first + k * SIDES
                faces.append(
                    (i0 + j, i0 + (j + 1) % SIDES, i0 + SIDES + (j + 1) % SIDES, i0 + SIDES + j)
                )
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(p) for p in verts], [], faces)
    mesh.update()
    return bpy.data.objects.new(name, mesh)


def body_parts(obj, package):
    """The armature's controller, its body capsules and its bones' names, for the figures."""
    body = importlib.import_module(package.__name__ + ".core.body")
    analysis = importlib.import_module(package.__name__ + ".blender.analysis")
    controller = analysis.build_controller(obj).controller
    capsules = body.body_capsules(
        controller.clip.skeleton, controller.analysis.bone_map, controller.analysis.size_factor
    )
    return controller, capsules, list(controller.clip.skeleton.names)


def render_door(scene, obj, door, package, frames: int, path: Path) -> Path:
    """Render `frames` frames of the armature's [door] result overlaid, with the door."""
    controller, capsules, names = body_parts(obj, package)
    first, last = (round(f) for f in obj.animation_data.action.frame_range)
    held = obj.animation_data.action["mobility_door"]["held"]
    picked = sorted({*np.linspace(first, last, frames).round().astype(int), *held})
    made = []
    for k, f in enumerate(picked):
        scene.frame_set(int(f))
        mw = np.array(obj.matrix_world)
        world = np.array([mw @ np.array(obj.pose.bones[n].matrix) for n in names])
        colour = FIRST + (LAST - FIRST) * k / max(len(picked) - 1, 1)
        figure = capsule_mesh("Door Render Body %d" % f, capsules.segments(world), capsules.radii)
        swung = bpy.data.objects.new("Door Render Door %d" % f, door.data)
        swung.matrix_world = door.matrix_world.copy()
        for o in (figure, swung):
            o.color = (*colour, 1.0)
            scene.collection.objects.link(o)
            made.append(o)
    floor = bpy.data.objects.new("Door Render Floor", bpy.data.meshes.new("Door Render Floor"))
    c = np.array(door.matrix_world.translation)
    floor.data.from_pydata(
        [tuple(c + [x, y, -0.001]) for x, y in ((-6, -6), (6, -6), (6, 6), (-6, 6))],
        [],
        [(0, 1, 2, 3)],
    )
    floor.color = (0.85, 0.85, 0.82, 1.0)
    scene.collection.objects.link(floor)
    made.append(floor)
    door.hide_render = True  # its copies show it at each frame
    # from high above the approach, to the free edge's side: the walk up to the door, the hand
    # on the handle, the door swinging open and the walk beyond
    start = controller.first_ground[:3, 3]  # where the walk starts
    goal = np.array(bpy.data.objects["Goal"].matrix_world.translation)
    target = Vector((start + goal) / 2 + [0.0, 0.0, 0.5])
    along = door.matrix_world.col[0].xyz.normalized()
    back = Vector(start - goal).normalized()
    eye = target + 3.0 * along + 2.5 * back + Vector((0.0, 0.0, 8.0))
    made.append(studio_still(scene, "Door Render", eye, target, 28, (960, 640), path))
    return path


def render_push(scene, obj, door, package, path: Path, tiles: int = 5) -> Path:
    """`tiles` frames of the push (the grab, on the door, the release, after it), each alone
    with the door at its swing, seen from the side and from above, tiled: top row the side,
    bottom row above, left to right in time; each tile titled by its frame in the log."""
    controller, capsules, names = body_parts(obj, package)
    info = obj.animation_data.action["mobility_door"]
    grab, release = info["held"]
    after = release + round(0.3 * controller.clip.fps)
    picked = np.linspace(grab - round(0.1 * controller.clip.fps), after, tiles).round()
    picked[np.argmin(np.abs(picked - release))] = release
    for o in scene.objects:
        o.hide_render = o.type != "LIGHT"
    for name in ("Wall", "Door Render Floor"):  # the wall and the floor stay
        if name in bpy.data.objects:
            bpy.data.objects[name].hide_render = False
    scene.frame_set(round(obj.animation_data.action.frame_range[0]))  # the door closed
    through = Vector(door.matrix_world.col[1].xyz).normalized()  # across the wall
    along = Vector(door.matrix_world.col[0].xyz).normalized()
    hinge = door.matrix_world.translation
    width = door.dimensions.x
    centre = hinge + along * (0.5 * width) * (1 if door.bound_box[6][0] > 0 else -1)
    rows = []
    for view in ("side", "above"):
        if "Wall" in bpy.data.objects:  # (seen along it from the side, the wall hides all)
            bpy.data.objects["Wall"].hide_render = view == "side"
        row = []
        for k, f in enumerate(picked):
            scene.frame_set(int(f))
            mw = np.array(obj.matrix_world)
            world = np.array([mw @ np.array(obj.pose.bones[n].matrix) for n in names])
            colour = FIRST + (LAST - FIRST) * k / max(len(picked) - 1, 1)
            figure = capsule_mesh("Push Body", capsules.segments(world), capsules.radii)
            swung = bpy.data.objects.new("Push Door", door.data)
            swung.matrix_world = door.matrix_world.copy()
            swung.color = (0.55, 0.55, 0.6, 1.0)
            figure.color = (*colour, 1.0)
            for o in (figure, swung):
                scene.collection.objects.link(o)
            hips = Vector(world[names.index(controller.analysis.bone_map["hips"]), :3, 3])
            target = (hips + centre) / 2 + Vector((0.0, 0.0, 0.2))
            if view == "side":  # across the walk, from the free edge's side, the wall hidden
                eye = target + along * 4.0 * (1 if door.bound_box[6][0] > 0 else -1)
                eye += Vector((0.0, 0.0, 0.3))
            else:
                eye = target + Vector((0.0, 0.0, 4.0)) - through * 0.01
            tile = path.with_name("%s_%s_%d.png" % (path.stem, view, k))
            camera = studio_still(scene, "Push", eye, target, 50, (480, 480), tile)
            for o in (figure, swung, camera):
                bpy.data.objects.remove(o)
            row.append(tile)
            print("%s tile %d: frame %d" % (view, k, f))
        rows.append(row)
    return tile_images(rows, path)


def tile_images(rows, path: Path) -> Path:
    """One PNG of the PNGs in `rows` (lists of paths, top row first), the tiles removed."""
    pixels = []
    for row in rows:
        images = [bpy.data.images.load(str(p)) for p in row]
        arrays = []
        for image in images:
            w, h = image.size
            arrays.append(np.array(image.pixels[:]).reshape(h, w, 4))
            bpy.data.images.remove(image)
        pixels.append(np.concatenate(arrays, axis=1))
        for p in row:
            p.unlink()
    grid = np.concatenate(pixels[::-1], axis=0)  # (Blender's pixels start at the bottom)
    h, w = grid.shape[:2]
    out = bpy.data.images.new("Push Tiles", w, h)
    out.pixels[:] = grid.ravel()
    out.filepath_raw, out.file_format = str(path), "PNG"
    out.save()
    return path


def studio_still(scene, name: str, eye, target, lens: float, size, path: Path):
    """A Workbench still (studio light, object colours, shadows, on white) from a new camera at
    `eye` looking at `target`, `size` (width, height) pixels, written to `path`; returns the
    camera (Blender's log lines kept out of the output)."""
    cam = bpy.data.objects.new(name + " Camera", bpy.data.cameras.new(name + " Camera"))
    scene.collection.objects.link(cam)
    cam.location = eye
    cam.rotation_euler = (target - eye).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    paper = bpy.data.worlds.new(name + " Paper")
    paper.color = (1.0, 1.0, 1.0)
    r, shading = scene.render, scene.display.shading
    scene.camera, scene.world = cam, paper
    r.engine = "BLENDER_WORKBENCH"
    (r.resolution_x, r.resolution_y), r.resolution_percentage = size, 100
    r.image_settings.file_format, r.image_settings.color_mode = "PNG", "RGB"
    r.image_settings.compression = 90
    r.film_transparent = False
    r.filepath = str(path)
    shading.light, shading.color_type = "STUDIO", "OBJECT"
    shading.show_shadows = True
    scene.view_settings.view_transform = "Standard"
    with quiet_blender():
        bpy.ops.render.render(write_still=True)
    return cam


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "door.blend")
    parser.add_argument("--out", type=Path, default=Path("door.png"))
    parser.add_argument("--frames", type=int, default=7)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--push", type=Path, help="also the push close up, to this PNG")
    args = parser.parse_args(argv)
    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    door_obj, handle, goal = (bpy.data.objects[n] for n in ("Door", "Handle", "Goal"))
    with addon_package() as package:
        planner = importlib.import_module(package.__name__ + ".blender.door")
        print(planner.plan_door(obj, door_obj, handle, goal, seed=args.seed).describe())
        scene = bpy.context.scene
        print(render_door(scene, obj, door_obj, package, args.frames, args.out.resolve()))
        if args.push is not None:
            print(render_push(scene, obj, door_obj, package, args.push.resolve()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
