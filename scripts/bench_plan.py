"""Benchmark the step planner: planning time to placements 1-8 m away at any facing, on the
clip's own controller (its dark-blue steps found once, timed apart).

    .venv/bin/python scripts/bench_plan.py [--blend sample_blends/accad_walk.blend]
        [--targets 40] [--seed 1]
    .venv/bin/python scripts/bench_plan.py --door [--seeds 5]

Prints the time to find the dark-blue step set, then the planning time (median, 90th
percentile, worst) and the step counts; the goal is under 0.1 s a plan. With --door: the Open
Door planner on sample_blends/door.blend and with its doorway moved 1 m and turned 30 deg, over
several seeds: tries, walks, planning time (the search) and the check of the found walk.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender import analysis, door, plan  # noqa: E402
from mobility_addon.core.clip import ClipError  # noqa: E402
from mobility_addon.core.planner import plan_to  # noqa: E402

GOAL_S = 0.1


def bench_door(seeds: int) -> None:
    """Open Door planning time on the sample scene and on its doorway moved and turned."""
    from mathutils import Matrix

    for scene in ("sample", "moved 1 m, turned 30 deg"):
        found, searched, checked = [], [], []
        for seed in range(1, seeds + 1):
            bpy.ops.wm.open_mainfile(filepath=str(ROOT / "sample_blends" / "door.blend"))
            obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
            if scene != "sample":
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
            objects = [bpy.data.objects[n] for n in ("Door", "Handle", "Goal")]
            try:
                result = door.plan_door(obj, *objects, seed=seed)
            except ClipError as exc:
                print("  seed %d: %s" % (seed, exc))
                continue
            walked = result.tries - sum(
                n for cause, n in result.rejections.items() if "sharply" in cause or "near" in cause
            )
            found.append((result.tries, walked))
            searched.append(result.seconds)
            checked.append(result.verify_seconds)
        if not searched:
            print("door (%s): no seed found a walk" % scene)
            continue
        s = np.array(searched)
        print(
            "door (%s): %d of %d seeds planned; tries median %d (walked %d); planning median "
            "%.2f s, worst %.2f s (goal %.0f ms: %s); the found walk checked in %.0f ms"
            % (
                scene,
                len(s),
                seeds,
                np.median([t for t, _ in found]),
                np.median([w for _, w in found]),
                np.median(s),
                s.max(),
                1000 * GOAL_S,
                "met" if np.median(s) < GOAL_S else "not met",
                1000 * np.median(checked),
            )
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--targets", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--door", action="store_true", help="benchmark Open Door instead")
    parser.add_argument("--seeds", type=int, default=5, help="Open Door seeds per scene")
    args = parser.parse_args(argv)
    mobility_addon.register()
    if args.door:
        try:
            bench_door(args.seeds)
        finally:
            mobility_addon.unregister()
        return 0
    try:
        bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        controller = analysis.build_controller(obj).controller
        start = time.perf_counter()
        steps = plan.step_set(controller)
        print(
            "dark-blue step set: %d steps in %.2f s (once per controller)"
            % (len(steps.params), time.perf_counter() - start)
        )
        rng = np.random.default_rng(args.seed)
        seconds, counts, failed = [], [], 0
        for _ in range(args.targets):
            distance, bearing = rng.uniform(1, 8), rng.uniform(-np.pi, np.pi)
            target = np.array(
                [distance * np.sin(bearing), distance * np.cos(bearing), rng.uniform(-np.pi, np.pi)]
            )
            try:
                result = plan_to(target, [steps])
            except ClipError:
                failed += 1
                continue
            seconds.append(result.seconds)
            counts.append(len(result.steps))
        s = np.array(seconds)
        print(
            "%d placements 1-8 m away, any facing: planned %d (%d not within the budget)"
            % (args.targets, len(s), failed)
        )
        print(
            "planning time: median %.1f ms, p90 %.1f ms, worst %.1f ms (goal %.0f ms: %s)"
            % (
                1000 * np.median(s),
                1000 * np.percentile(s, 90),
                1000 * s.max(),
                1000 * GOAL_S,
                "met at the median" if np.median(s) < GOAL_S else "not met",
            )
        )
        print("steps: %d to %d, median %d" % (min(counts), max(counts), np.median(counts)))
    finally:
        mobility_addon.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
