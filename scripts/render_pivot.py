"""Stick figures of a deformation's legs seen from above in the pelvis frame (pelvis at the
centre facing up), on Blender's evaluated pose of the baked action: left leg blue, right leg
red, frames from light to dark, the planted feet's lines drawn thick. Two panels: Pivot Feet off
(left) and on (right). Defaults: issue 24's right side step cell.

    python scripts/render_pivot.py [--blend sample_blends/accad_sidestep_right.blend]
        [--controller STEP] [--stretch -0.2842] [--turn -86.79] [--orientation -75]
        [--frames 27 71] [--out docs/pivot_feet.png]
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path

import bpy
import numpy as np
from mobility_cli import addon_package

ROOT = Path(__file__).resolve().parent.parent
SIZE = 480  # pixels per panel
REACH = 0.75  # metres from the pelvis to the panel's edge
LEG = ("thigh", "shin", "foot", "toe")


def leg_points(obj, frames, chains):
    """(F, 2, 5, 3) world positions of each leg's thigh, shin, foot and toe heads and the toe's
    tail, on Blender's evaluated pose."""
    out = np.empty((len(frames), 2, 5, 3))
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        mw = np.array(obj.matrix_world)
        for s, chain in enumerate(chains):
            bones = [obj.pose.bones[n] for n in chain]
            points = [b.head for b in bones] + [bones[-1].tail]
            out[k, s] = [(mw @ np.append(np.array(p), 1.0))[:3] for p in points]
    return out


def panel(points, planted, title_colour):
    """(SIZE, SIZE, 4) uint8: points (F, 2 sides, 5 joints, 2) in the pelvis frame, m."""
    img = np.full((SIZE, SIZE, 4), 255, dtype=np.uint8)
    scale = SIZE / (2 * REACH)

    def line(a, b, rgb, width):
        t = np.linspace(0.0, 1.0, 200)[:, None]
        p = a + t * (b - a)
        x = np.round(SIZE / 2 + p[:, 0] * scale).astype(int)
        y = np.round(SIZE / 2 - p[:, 1] * scale).astype(int)
        for dx in range(-width, width + 1):
            for dy in range(-width, width + 1):
                ok = (x + dx >= 0) & (x + dx < SIZE) & (y + dy >= 0) & (y + dy < SIZE)
                img[y[ok] + dy, x[ok] + dx, :3] = rgb

    for gx in (-0.5, 0.0, 0.5):  # a 0.5 m grid
        line(np.array([gx, -REACH]), np.array([gx, REACH]), (225, 225, 225), 0)
        line(np.array([-REACH, gx]), np.array([REACH, gx]), (225, 225, 225), 0)
    count = len(points)
    for k in range(count):
        shade = 0.25 + 0.75 * k / max(count - 1, 1)
        for side, base in ((0, (40, 90, 220)), (1, (220, 50, 40))):
            rgb = tuple(int(255 - shade * (255 - c)) for c in base)
            joints = points[k, side]
            for j in range(len(joints) - 1):
                foot = j >= 2
                width = 1 if foot and planted[k, side] else 0
                line(joints[j], joints[j + 1], rgb, width)
    line(np.array([0.0, 0.0]), np.array([0.0, 0.12]), (0, 0, 0), 1)  # the pelvis facing
    img[:6, :, :3] = title_colour
    return img


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--blend", default=str(ROOT / "sample_blends" / "accad_sidestep_right.blend")
    )
    parser.add_argument("--controller", default="STEP")
    parser.add_argument("--stretch", type=float, default=-0.2842)
    parser.add_argument("--turn", type=float, default=-86.79)
    parser.add_argument("--orientation", type=float, default=-75.0)
    parser.add_argument("--frames", type=int, nargs=2, default=(27, 71))
    parser.add_argument("--every", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "docs" / "pivot_feet.png"))
    args = parser.parse_args(argv)
    bpy.ops.wm.open_mainfile(filepath=args.blend)
    with addon_package() as package:
        png = importlib.import_module(package.__name__ + ".core.png")
        bonemap = importlib.import_module(package.__name__ + ".core.bonemap")
        obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
        bpy.context.view_layer.objects.active = obj
        obj.mobility.controller = args.controller
        bpy.ops.mobility.analyze_clip()
        action = obj.animation_data.action
        skeleton = importlib.import_module(package.__name__ + ".blender.rig").read_skeleton(obj)
        roles = bonemap.guess_bone_map(skeleton)
        chain = [[roles[r + "_" + s] for r in LEG] for s in "lr"]
        panels = []
        for pivot, colour in ((False, (200, 200, 200)), (True, (20, 28, 128))):
            obj.animation_data.action = action
            bpy.ops.mobility.deform_clip(
                stretch=args.stretch,
                turn=math.radians(args.turn),
                orientation=math.radians(args.orientation),
                pivot_feet=pivot,
            )
            result = obj.animation_data.action
            frames = np.arange(args.frames[0], args.frames[1] + 1, args.every)
            joints = leg_points(obj, frames, chain)
            hip_l, hip_r = joints[:, 0, 0, :2], joints[:, 1, 0, :2]
            across = hip_r - hip_l
            forward = np.stack([-across[:, 1], across[:, 0]], -1)
            forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
            right = np.stack([forward[:, 1], -forward[:, 0]], -1)
            centre = 0.5 * (hip_l + hip_r)
            rel = joints[..., :2] - centre[:, None, None]
            local = np.stack(
                [np.sum(rel * right[:, None, None], -1), np.sum(rel * forward[:, None, None], -1)],
                -1,
            )
            planted = np.zeros((len(frames), 2), dtype=bool)
            for s, side in enumerate("LR"):
                starts = sorted(m.frame for m in result.pose_markers if m.name == side + "_contact")
                ends = sorted(m.frame for m in result.pose_markers if m.name == side + "_release")
                for a, b in zip(starts, ends):
                    planted[:, s] |= (frames >= a) & (frames <= b)
            panels.append(panel(local, planted, colour))
            obj.animation_data.action = action
        gap = np.full((SIZE, 12, 4), 255, dtype=np.uint8)
        png.write_png(args.out, np.concatenate([panels[0], gap, panels[1]], axis=1))
        print("wrote", args.out)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:])
