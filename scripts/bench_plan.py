"""Benchmark the step planner: planning time to placements 1-8 m away at any facing, on the
clip's own controller (its dark-blue steps found once, timed apart).

    .venv/bin/python scripts/bench_plan.py [--blend sample_blends/accad_walk.blend]
        [--targets 40] [--seed 1]

Prints the time to find the dark-blue step set, then the planning time (median, 90th
percentile, worst) and the step counts, then the time to plan the walk along a 10 m S-curve
(core.follow, 3 m radius); the goal is under 0.1 s a plan.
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
from mobility_addon.blender import analysis, plan  # noqa: E402
from mobility_addon.core.clip import ClipError  # noqa: E402
from mobility_addon.core.follow import follow_path  # noqa: E402
from mobility_addon.core.planner import plan_to  # noqa: E402

GOAL_S = 0.1


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--targets", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    mobility_addon.register()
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
        bench_follow(steps)
    finally:
        mobility_addon.unregister()
    return 0


def s_curve(length: float = 10.0, radius: float = 3.0, points: int = 200) -> np.ndarray:
    """(P, 2) an S of two arcs of `radius` (left, then right), `length` metres in all, from
    the character heading forward."""
    turn = length / 2 / radius
    a = np.linspace(0.0, turn, points // 2)
    left = np.stack([radius * np.cos(a) - radius, radius * np.sin(a)], -1)
    # the right arc's centre lies on the other side of the left arc's end
    end, heading = left[-1], turn
    centre = end + radius * np.array([np.cos(heading), np.sin(heading)])
    b = np.pi + heading - a[1:]
    right = np.stack([centre[0] + radius * np.cos(b), centre[1] + radius * np.sin(b)], -1)
    return np.concatenate([left, right])


def bench_follow(steps, repeats: int = 5) -> None:
    """Planning time of the walk along a 10 m S-curve of 3 m radius (the step set is built)."""
    curve = s_curve()
    runs = [follow_path(curve, steps) for _ in range(repeats)]
    seconds = np.array([r.seconds for r in runs])
    print(
        "follow a 10 m S-curve (3 m radius): %d cycles, %d departures; planning time median "
        "%.1f ms, worst %.1f ms over %d runs (goal %.0f ms: %s)"
        % (
            len(runs[0].schedule),
            len(runs[0].departures),
            1000 * np.median(seconds),
            1000 * seconds.max(),
            repeats,
            1000 * GOAL_S,
            "met at the median" if np.median(seconds) < GOAL_S else "not met",
        )
    )


if __name__ == "__main__":
    sys.exit(main())
