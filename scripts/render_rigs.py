"""Render a result keyed on a Rigify rig's controls with Workbench: a Rigify human generated
from the human metarig, the ACCAD walk retargeted onto its controls (as the tests do it),
Generate Steps turning left; the body's capsules on a few frames of Blender's evaluated pose
(blue first, orange last) and the IK foot controls it keyed as small boxes under them.

    python scripts/render_rigs.py [--out docs/rigify_steps.png] [--frames 8]
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector
from mobility_cli import addon_package
from render_door import FIRST, LAST, capsule_mesh, studio_still

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import rigs  # noqa: E402  (the tests' Rigify retarget)


def render(scene, obj, frames: int, path: Path) -> Path:
    names = [b.name for b in obj.data.bones]  # the twist segments of the legs too
    # the deform bones of the trunk, head and legs, each a capsule head to tail
    widths = {"DEF-spine": 0.07, "DEF-thigh": 0.06, "DEF-shin": 0.045, "DEF-foot": 0.035}
    widths["DEF-toe"] = 0.03
    drawn = [i for i, n in enumerate(names) if n.split(".")[0] in widths]
    radii = np.array([widths[names[i].split(".")[0]] for i in drawn])
    lengths = np.array([obj.data.bones[n].length for n in names])
    first, last = (round(f) for f in obj.animation_data.action.frame_range)
    picked = np.linspace(first, last, frames).round().astype(int)
    box = bpy.data.meshes.new("Rig Render Box")
    s = 0.035
    box.from_pydata(
        [(x, y, z) for x in (-s, s) for y in (-2 * s, 2 * s) for z in (-s, s)],
        [],
        [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)],
    )
    centre = []
    for k, f in enumerate(picked):
        scene.frame_set(int(f))
        mw = np.array(obj.matrix_world)
        world = np.array([mw @ np.array(obj.pose.bones[n].matrix) for n in names])
        colour = FIRST + (LAST - FIRST) * k / max(len(picked) - 1, 1)
        segments = np.stack(
            [world[:, :3, 3], world[:, :3, 3] + world[:, :3, 1] * lengths[:, None]], axis=1
        )
        figure = capsule_mesh("Rig Render Body %d" % f, segments[drawn], radii)
        figure.color = (*colour, 1.0)
        scene.collection.objects.link(figure)
        for side in "LR":
            control = bpy.data.objects.new("Rig Render foot_ik.%s %d" % (side, f), box)
            control.matrix_world = Matrix(mw.tolist()) @ obj.pose.bones["foot_ik." + side].matrix
            control.color = (0.9, 0.15, 0.1, 1.0)
            scene.collection.objects.link(control)
        centre.append(world[:, :3, 3].mean(axis=0))
    floor = bpy.data.objects.new("Rig Render Floor", bpy.data.meshes.new("Rig Render Floor"))
    c = np.mean(centre, axis=0)
    floor.data.from_pydata(
        [tuple(c + [x, y, -c[2] - 0.001]) for x, y in ((-8, -8), (8, -8), (8, 8), (-8, 8))],
        [],
        [(0, 1, 2, 3)],
    )
    floor.color = (0.95, 0.95, 0.93, 1.0)
    scene.collection.objects.link(floor)
    target = Vector(c)
    start, end = Vector(centre[0]), Vector(centre[-1])
    side = (end - start).cross(Vector((0.0, 0.0, 1.0))).normalized()
    eye = target + 4.5 * side - 1.5 * (end - start).normalized() + Vector((0, 0, 3.5))
    studio_still(scene, "Rig Render", eye, target, 30, (960, 540), path)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "rigify_steps.png")
    parser.add_argument("--frames", type=int, default=8)
    args = parser.parse_args(argv)
    with addon_package() as package:
        bpy.ops.wm.read_homefile(use_empty=True)
        rig = rigs.make_rigify(bpy)
        walk = ROOT / "sample_blends" / "accad_walk.blend"
        rigs.retarget_walk(bpy, rig, walk, rigs.RIGIFY_TARGETS, ("DEF-thigh.L", "DEF-thigh.R"))
        bpy.context.view_layer.objects.active = rig
        steps = importlib.import_module(package.__name__ + ".blender.steps")
        print(steps.generate_steps(rig, [(0.1, np.radians(25), 0.0)] * 3).describe())
        print(render(bpy.context.scene, rig, args.frames, args.out.resolve()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
