"""Render a map object of the scene from above with Workbench, as a user sees it in Solid mode
with Attribute colours, with the character's start pose on it (used by the demo, and to look at
maps headless).

    python scripts/render_map.py --blend FILE.blend --map "ACCAD_Walk Map Planar" --out map.png
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import sys
import tempfile
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector
from mobility_cli import addon_package

MARGIN = 0.05  # share of the picture left around the map, its legend and the character
SIDES = 10  # faces around each bone's cylinder
BODY = np.array([0.55, 0.57, 0.62])  # the figure's colour, lit from LIGHT
LIGHT = np.array([0.3, -0.5, 0.81])
INK = (0.02, 0.02, 0.02, 1.0)  # the scale's colour, as the map legend's labels
# What Blender prints that a user need not read: its GPU set-up's complaints on a headless
# machine while the render succeeds, and its log of files read, saved and installed (we say
# what we wrote and installed)
NOISE = re.compile(
    r"^(EGL Error \(0x[0-9a-fA-F]+\)|[\d:.]+ +(render|blend) +\| |Info: Saved copy as "
    r"|STATUS Installed )"
)


@contextlib.contextmanager
def quiet_blender(noise=NOISE):
    """Blender's C code writes to the process's own stdout and stderr: capture both meanwhile
    and pass on every line but known harmless noise (`noise`)."""
    streams = ((1, sys.stdout), (2, sys.stderr))
    for _, stream in streams:
        stream.flush()
    with contextlib.ExitStack() as stack:
        files = {fd: stack.enter_context(tempfile.TemporaryFile()) for fd, _ in streams}
        saved = {fd: os.dup(fd) for fd, _ in streams}
        try:
            for fd, _ in streams:
                os.dup2(files[fd].fileno(), fd)
            yield
        finally:
            for fd, stream in streams:
                stream.flush()
                os.dup2(saved[fd], fd)
                os.close(saved[fd])
                files[fd].seek(0)
                text = files[fd].read().decode(errors="replace")
                kept = [line for line in text.splitlines(keepends=True) if not noise.match(line)]
                stream.write("".join(kept))
                stream.flush()


def _addon():
    """The enabled Mobility package (an installed extension or this repo's)."""
    names = [n for n in sys.modules if n.split(".")[-1] == "mobility_addon"]
    if not names:
        raise LookupError("the Mobility add-on is not enabled")
    return importlib.import_module(min(names, key=len))


def armature_of(scene, map_obj):
    """The armature whose clip the map was made of (the map's tag is '<clip>|<kind>')."""
    clip = map_obj.get("mobility_map", "").split("|")[0]
    glue = importlib.import_module(_addon().__name__ + ".blender.analysis")
    for obj in scene.objects:
        if obj.type == "ARMATURE" and obj.animation_data is not None:
            try:
                if glue.source_action(obj)[0].name == clip:
                    return obj
            except ValueError:  # MobilityError: no usable clip
                continue
    return None


def figure_mesh(armature) -> bpy.types.Object:
    """A mesh of closed cylinders along the bones at the first frame of the analysed cycle,
    shaded into its colour attribute so that flat Workbench light shows its shape."""
    glue = importlib.import_module(_addon().__name__ + ".blender.analysis")
    fk = importlib.import_module(_addon().__name__ + ".core.clip").forward_kinematics
    analysis = glue.analyze_armature(armature, stored_cycle=True).analysis
    world = fk(analysis.clip)[analysis.cycle.start]
    radius = 0.045 * analysis.leg_length
    around = 2 * np.pi * np.arange(SIDES) / SIDES
    verts, faces = [], []
    for b, name in enumerate(analysis.clip.skeleton.names):
        length = armature.data.bones[name].length
        head = world[b, :3, 3]
        tail = head + world[b, :3, :3] @ np.array([0.0, length, 0.0])
        axis = tail - head
        if np.linalg.norm(axis) < radius:
            continue
        axis /= np.linalg.norm(axis)
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        ring = radius * (np.cos(around)[:, None] * u + np.sin(around)[:, None] * v)
        first = len(verts)
        verts += [*(head + ring), *(tail + ring)]
        for k in range(SIDES):
            j = (k + 1) % SIDES
            faces.append((first + k, first + j, first + SIDES + j, first + SIDES + k))
        faces.append(tuple(first + k for k in reversed(range(SIDES))))
        faces.append(tuple(first + SIDES + k for k in range(SIDES)))
    mesh = bpy.data.meshes.new("Mobility Map Figure")
    mesh.from_pydata([tuple(p) for p in verts], [], faces)
    mesh.update()
    normals = np.array([p.normal for p in mesh.polygons])
    shade = 0.35 + 0.65 * np.clip(normals @ (LIGHT / np.linalg.norm(LIGHT)), 0.0, 1.0)
    rgba = np.concatenate([shade[:, None] * BODY, np.ones((len(faces), 1))], axis=1)
    colours = mesh.color_attributes.new("quality", "FLOAT_COLOR", "CORNER")
    sizes = np.array([p.loop_total for p in mesh.polygons])
    colours.data.foreach_set(
        "color_srgb", np.repeat(rgba, sizes, axis=0).astype(np.float32).ravel()
    )
    return bpy.data.objects.new("Mobility Map Figure", mesh)


def _bounds(objects, to_map: Matrix):
    """Lowest and highest corner of the objects' evaluated bounds, in the map's frame."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    corners = [
        to_map @ o.matrix_world @ Vector(c)
        for o in objects
        for c in o.evaluated_get(depsgraph).bound_box
    ]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    return lo, hi


def _inked(obj):
    """`obj` drawn in the ink colour by Workbench's Attribute colours (a colour attribute) and by
    Blender 4.5 (its object colour)."""
    mesh = obj.data
    colours = mesh.color_attributes.new("quality", "FLOAT_COLOR", "CORNER")
    colours.data.foreach_set("color_srgb", np.tile(INK, len(mesh.loops)).astype(np.float32))
    obj.color = INK
    return obj


def scale_bar(scene, map_obj, objects) -> list:
    """A metre scale on the floor under `objects` in the map's frame: a bar of a round length
    (1, 2 or 5 times a power of ten metres, at most a third of their width) with its length
    written beside it, as two new mesh objects linked to the scene."""
    png = importlib.import_module(_addon().__name__ + ".core.png")
    bpy.context.view_layer.update()
    lo, hi = _bounds(objects, map_obj.matrix_world.inverted())
    length = png.nice_length((hi.x - lo.x) / 3)
    thick = length / 25
    y = lo.y - 4 * thick
    tick = 2.5 * thick
    boxes = [(0.0, length, -thick / 2, thick / 2), (0.0, thick, -tick, tick)]
    boxes.append((length - thick, length, -tick, tick))
    verts = [
        (lo.x + x, y + yy, 0.002) for x0, x1, y0, y1 in boxes for x, yy in
        ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
    ]  # fmt: skip
    mesh = bpy.data.meshes.new("Mobility Map Scale")
    mesh.from_pydata(verts, [], [tuple(range(4 * k, 4 * k + 4)) for k in range(len(boxes))])
    bar = _inked(bpy.data.objects.new("Mobility Map Scale", mesh))
    curve = bpy.data.curves.new("Mobility Map Scale Label", "FONT")
    curve.body, curve.size = png.metre_label(length), 4 * thick
    curve.align_y = "CENTER"
    text = bpy.data.objects.new("Mobility Map Scale Label", curve)
    label_mesh = bpy.data.meshes.new_from_object(text)
    bpy.data.objects.remove(text)
    bpy.data.curves.remove(curve)
    label = _inked(bpy.data.objects.new("Mobility Map Scale Label", label_mesh))
    bar.matrix_world = map_obj.matrix_world
    label.matrix_world = map_obj.matrix_world @ Matrix.Translation(
        (lo.x + length + 2 * tick, y, 0.002)
    )
    for obj in (bar, label):
        scene.collection.objects.link(obj)
    return [bar, label]


def frame_camera(scene, map_obj, objects, size: int = 900):
    """An orthographic camera looking down on `objects`, the map's +Y up, and the (width,
    height) in pixels that frames them whole with a margin; the camera is linked to the scene."""
    bpy.context.view_layer.update()
    lo, hi = _bounds(objects, map_obj.matrix_world.inverted())
    width, height = (hi.x - lo.x) * (1 + 2 * MARGIN), (hi.y - lo.y) * (1 + 2 * MARGIN)
    cam = bpy.data.objects.new("Mobility Map Camera", bpy.data.cameras.new("Mobility Map Camera"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = max(width, height)
    cam.data.clip_end = hi.z - lo.z + 20.0
    scene.collection.objects.link(cam)
    centre = Matrix.Translation(((lo.x + hi.x) / 2, (lo.y + hi.y) / 2, hi.z + 10.0))
    cam.matrix_world = map_obj.matrix_world @ centre
    pixels = round(size * min(1.0, width / height)), round(size * min(1.0, height / width))
    return cam, pixels


def render_map(scene, map_obj, path: Path, size: int = 900) -> Path:
    """Top view of `map_obj`, its legend, the character's start pose and a metre scale,
    forward up, other objects hidden; the picture frames them whole (Blender's harmless EGL
    complaints on a headless machine are kept out of the output). The scene's render settings
    and visibility are restored and the figure, scale and camera removed afterwards."""
    armature = armature_of(scene, map_obj)
    figure = figure_mesh(armature) if armature is not None else None
    shown = {map_obj, *map_obj.children}
    if figure is not None:
        scene.collection.objects.link(figure)
        shown.add(figure)
    cam, scale = None, []
    paper = bpy.data.worlds.new("Mobility Map Paper")  # an opaque white background
    paper.color = (1.0, 1.0, 1.0)
    try:
        scale = scale_bar(scene, map_obj, shown)
        shown.update(scale)
        cam, (width, height) = frame_camera(scene, map_obj, shown, size)
        r, shading = scene.render, scene.display.shading
        hidden = [o for o in scene.objects if o not in shown and o is not cam and not o.hide_render]
        temporary = [  # (owner, attribute, value while rendering)
            (scene, "camera", cam),
            (scene, "world", paper),
            (r, "film_transparent", False),
            (r, "engine", "BLENDER_WORKBENCH"),
            (r, "resolution_x", width),
            (r, "resolution_y", height),
            (r, "resolution_percentage", 100),
            (r, "filepath", str(path)),
            (shading, "light", "FLAT"),
            (shading, "color_type", "VERTEX"),  # "Attribute" in the UI
            (scene.view_settings, "view_transform", "Standard"),  # the map's colours as they are
            *((o, "hide_render", True) for o in hidden),
        ]
        saved = [(owner, name, getattr(owner, name)) for owner, name, _ in temporary]
        try:
            for owner, name, value in temporary:
                setattr(owner, name, value)
            with quiet_blender():
                bpy.ops.render.render(write_still=True)
        finally:
            for owner, name, value in saved:
                setattr(owner, name, value)
    finally:
        bpy.data.worlds.remove(paper)
        for obj in (cam, figure, *scale):
            if obj is not None:
                data = obj.data
                bpy.data.objects.remove(obj)
                (bpy.data.cameras if obj is cam else bpy.data.meshes).remove(data)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, required=True)
    parser.add_argument("--map", required=True, help="name of the map object")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    map_obj = bpy.data.objects.get(args.map)
    if map_obj is None:
        sys.exit("render_map: no object named '%s'" % args.map)
    with addon_package():
        print(render_map(bpy.context.scene, map_obj, args.out.resolve()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
