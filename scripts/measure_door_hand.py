"""The pushing hand on the door, on Blender's evaluated pose: per seed, on the sample scene and
with its doorway moved 1 m and turned 30 deg (as `bench_plan.py --door` builds it), the worst
gap of the palm (the hand's head plus the grip along the hand's Y axis) from the handle while it
holds the handle, and from the leaf's face (less the palm's 1 cm) while it pushes the leaf, with
the frames they happen on (as `tests/test_door.py` measures them); then the plan's other door
measures: the hold (s) and the door's swing under it, the pushing elbow's fastest (deg/s, the
plan's report), the released door's largest speed-up from one frame to the next (deg/s) and
whether it starts again, the hips' speed in the cycles before the door and in the last one (as
the test's `hips_speeds`), how far the walk ends from the goal, and with `--depths` the deepest
a body capsule enters the wall or the door (the holding arm's left out of the door while it
reaches, as the test does).

    .venv/bin/python scripts/measure_door_hand.py [--seeds 10] [--first 1]
        [--scene sample|moved|both] [--frames SEED] [--depths]

(--frames SEED: every held frame's gap of that seed too)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector
from mathutils.bvhtree import BVHTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender import door  # noqa: E402
from mobility_addon.blender.analysis import build_controller  # noqa: E402
from mobility_addon.core import body  # noqa: E402
from mobility_addon.core.errors import MobilityError  # noqa: E402

SAMPLES = ROOT / "sample_blends"
ONTO_FACE_FRAMES = 5  # the test skips the frames the palm moves from the handle onto the face


def open_scene(moved: bool):
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "door.blend"))
    if moved:  # 1 m further away and turned 30 degrees about the doorway
        wall = bpy.data.objects["Wall"].matrix_world.copy()
        centre = wall.translation
        move = (
            Matrix.Translation(centre + wall.col[1].xyz)
            @ Matrix.Rotation(np.radians(30.0), 4, "Z")
            @ Matrix.Translation(-centre)
        )
        for name in ("Wall", "Door", "Goal"):
            o = bpy.data.objects[name]
            o.matrix_world = move @ o.matrix_world
        bpy.context.view_layer.update()
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def mesh_tree(obj):
    m = np.array(obj.matrix_world)
    verts = [tuple(m[:3, :3] @ np.array(v.co) + m[:3, 3]) for v in obj.data.vertices]
    return BVHTree.FromPolygons(verts, [list(p.vertices) for p in obj.data.polygons])


def palm_gaps(obj, controller, side):
    """Per held frame: (frame, 'handle' | 'onto' | 'leaf', gap m)."""
    info = obj.animation_data.action["mobility_door"]
    bone = obj.pose.bones[controller.analysis.bone_map["hand_" + side]]
    handle, leaf = bpy.data.objects["Handle"], bpy.data.objects["Door"]
    grab, release = info["held"]
    rows = []
    for f in range(grab, release + 1):
        bpy.context.scene.frame_set(f)
        m = np.array(obj.matrix_world) @ np.array(bone.matrix)
        palm = m[:3, 3] + info["grip_m"] * m[:3, 1] / np.linalg.norm(m[:3, 1])
        if f <= info["on_handle"]:
            gap = np.linalg.norm(palm - np.array(handle.matrix_world.translation))
            rows.append((f, "handle", float(gap)))
        else:
            _, _, _, off = mesh_tree(leaf).find_nearest(Vector(palm))
            on = "leaf" if f >= info["on_handle"] + ONTO_FACE_FRAMES else "onto"
            rows.append((f, on, abs(off - 0.01 * controller.analysis.size_factor)))
    return rows


def door_measures(obj, controller, depths: bool) -> str:
    """The hold, the elbow, the released door, the goal and (`depths`) the capsules' depth."""
    action = obj.animation_data.action
    info = action["mobility_door"]
    fps = controller.clip.fps
    first, last = (round(f) for f in action.frame_range)
    grab, release = info["held"]
    swing, deepest = [], 0.0
    capsules = body.body_capsules(
        controller.clip.skeleton, controller.analysis.bone_map, controller.analysis.size_factor
    )
    names = list(controller.clip.skeleton.names)
    arm = [capsules.index(n + "_" + info["hand"]) for n in ("forearm", "hand")]
    reaching = range(info["reaching"][0], info["reaching"][1] + 1)
    frames = range(first, last + 1)
    worlds = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        swing.append(bpy.data.objects["Door"].rotation_euler.z)
        mw = np.array(obj.matrix_world)
        worlds.append([mw @ np.array(obj.pose.bones[n].matrix) for n in names])
    if depths:  # (the spheres spaced over all frames at once, as the test does)
        centres, radii, owner = capsules.spheres(np.array(worlds))
        wall = mesh_tree(bpy.data.objects["Wall"])
        for k, f in enumerate(frames):
            bpy.context.scene.frame_set(f)
            for name in ("Wall", "Door"):
                keep = ~np.isin(owner, arm) if name == "Door" and f in reaching else owner >= 0
                tree = wall if name == "Wall" else mesh_tree(bpy.data.objects[name])
                for p, r in zip(centres[k][keep], radii[keep]):
                    at, normal, _, d = tree.find_nearest(Vector(p))
                    inside = (Vector(p) - at).dot(normal) < -0.5 * d
                    deepest = max(deepest, r - (-d if inside else d))
    speed = np.abs(np.diff(np.array(swing)[release - first :])) * fps
    rises = np.degrees(np.diff(speed).max(initial=0.0))
    restarts = int(np.sum((speed[:-1] < 1e-6) & (speed[1:] > 1e-6)))
    hips_bone = names.index(controller.analysis.bone_map["hips"])
    hips = np.array(worlds)[:, hips_bone, :2, 3]
    goal = np.array(bpy.data.objects["Goal"].matrix_world.translation)[:2]
    # the hips' speed per cycle: the cycle the hand takes the handle in and the one before it
    n = controller.frame_count - 1  # frames a cycle
    speeds = np.hypot(*np.diff(hips, axis=0).T) * fps
    cycles = np.array([speeds[k : k + n].mean() for k in range(0, len(speeds), n)])
    taken = (grab - first) // n
    pushed = np.degrees(abs(swing[release - first] - swing[grab - first]))
    out = "hold %.2f s (the door swinging %.1f deg under it), elbow %.0f deg/s" % (
        (release - grab) / fps, pushed, info["elbow_deg_s"])  # fmt: skip
    out += ", released door speeds up %.1f deg/s (restarts %d)" % (max(rises, 0.0), restarts)
    out += ", hips %.2f m/s before the door, %.2f in the last cycle" % (
        cycles[max(taken - 1, 0) : taken + 1].max(), cycles[-1])  # fmt: skip
    out += ", goal %.1f cm" % (100 * np.hypot(*(hips[-1] - goal)))
    if depths:
        out += ", deepest %.1f mm" % (1000 * max(deepest, 0.0))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds --first.. this many")
    parser.add_argument("--first", type=int, default=1)
    parser.add_argument("--scene", choices=("sample", "moved", "both"), default="both")
    parser.add_argument("--frames", type=int, default=0, help="every held frame of this seed")
    parser.add_argument("--depths", action="store_true", help="the capsules' depth in meshes")
    args = parser.parse_args(argv)
    mobility_addon.register()
    scenes = ("sample", "moved") if args.scene == "both" else (args.scene,)
    seeds = [args.frames] if args.frames else range(args.first, args.first + args.seeds)
    worst = 0.0
    for scene in scenes:
        for seed in seeds:
            obj = open_scene(scene == "moved")
            objects = [bpy.data.objects[n] for n in ("Door", "Handle", "Goal")]
            try:
                result = door.plan_door(obj, *objects, seed=seed)
            except MobilityError as exc:
                print("%s seed %2d: %s" % (scene, seed, exc))
                continue
            controller = build_controller(obj).controller
            rows = palm_gaps(obj, controller, result.plan.side)
            info = obj.animation_data.action["mobility_door"]
            line = "%-6s seed %2d: %s hand, held %d-%d (on the handle to %d)" % (
                scene, seed, info["hand"], *info["held"], info["on_handle"])  # fmt: skip
            for part in ("handle", "leaf"):
                gaps = [(g, f) for f, p, g in rows if p == part]
                if gaps:
                    g, f = max(gaps)
                    line += "; %s worst %.1f mm (frame %d)" % (part, 1000 * g, f)
                    worst = max(worst, g)
            print(line + "\n    " + door_measures(obj, controller, args.depths), flush=True)
            if args.frames:
                for f, p, g in rows:
                    print("  frame %d %-6s %.1f mm" % (f, p, 1000 * g))
    print("the palm's worst gap over all: %.1f mm" % (1000 * worst))
    mobility_addon.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
