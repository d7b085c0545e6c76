"""Render a map object of the scene from above with Workbench, as a user sees it in Solid mode
with Attribute colours (used by the demo, and to look at maps headless).

    python scripts/render_map.py --blend FILE.blend --map "ACCAD_Walk Map Planar" --out map.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy
from mathutils import Matrix, Vector


def render_map(scene, map_obj, path: Path, size: int = 900) -> Path:
    """Top view of `map_obj` and its legend, forward up, other objects hidden; the scene's
    render settings and visibility are restored afterwards."""
    shown = {map_obj, *map_obj.children}
    to_map = map_obj.matrix_world.inverted()
    corners = [
        to_map @ o.matrix_world @ Vector(c) for o in shown if o.type == "MESH" for c in o.bound_box
    ]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    cam_data = bpy.data.cameras.new("Mobility Map Camera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = max(hi.x - lo.x, hi.y - lo.y) * 1.06
    cam = bpy.data.objects.new("Mobility Map Camera", cam_data)
    scene.collection.objects.link(cam)
    centre = Matrix.Translation(((lo.x + hi.x) / 2, (lo.y + hi.y) / 2, hi.z + 10.0))
    cam.matrix_world = map_obj.matrix_world @ centre  # looking down, the map's +Y up
    r, shading = scene.render, scene.display.shading
    hidden = [o for o in scene.objects if o not in shown and o is not cam and not o.hide_render]
    temporary = [  # (owner, attribute, value while rendering)
        (scene, "camera", cam),
        (r, "engine", "BLENDER_WORKBENCH"),
        (r, "resolution_x", size),
        (r, "resolution_y", size),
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
        bpy.ops.render.render(write_still=True)
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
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
    print(render_map(bpy.context.scene, map_obj, args.out.resolve()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
