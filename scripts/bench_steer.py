"""Benchmark live steering: the cost of one tick (stream step + pose write) on the sample rigs.

    .venv/bin/python scripts/bench_steer.py [--blend FILE.blend ...] [--frames 1000]
        [--lookahead 0 12] [--json OUT.json]

A key is pressed every 10 frames (turns, strides and orientations, as a person steering would),
so each tick includes the eased parameters and the predicted plants of the feet in the air.
Each rig is steered without a lookahead (0: each whole-cycle solve of the legs in the tick
that needs it, on every press and cycle start) and with the session's (``SteerSettings``: the
solves spread over the ticks before their frames), one after the other. Blender's own
depsgraph evaluation of the written pose (done when the viewport redraws) is timed apart. The
goals: a median tick under 2 ms (60 fps with room to spare) and a p90 under 1 ms (no slow
ticks); the CPU p90 (this thread's) says what a busy machine's waits leave out. With numba the
compiled kernels are used, from the cache bench_coverage uses (``build/numba_cache``: the first
run compiles them, about 80 s of a core, before any tick is timed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender.steer import PoseWriter, new_session  # noqa: E402
from mobility_addon.core import kernels  # noqa: E402
from mobility_addon.core.steering import SteerSettings  # noqa: E402

RIGS = ("accad_walk.blend", "cmu_walk.blend", "retarget_walk.blend")
KEYS = ("LEFT", "LEFT", "UP", "RIGHT", "A", "DOWN", "RIGHT", "D")
GOAL_MS = 2.0  # the median tick
P90_GOAL_MS = 1.0  # no tick slow: the p90 (issue 29)


def bench(blend: Path, frames: int, lookahead: int) -> dict:
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    t0 = time.perf_counter()
    session = new_session(obj, SteerSettings(stay_valid=False, lookahead=lookahead))
    write = PoseWriter(obj, session.controller)
    setup = time.perf_counter() - t0
    step, pose, depsgraph, cpu = (np.empty(frames) for _ in range(4))
    for f in range(frames):
        if f % 10 == 0:
            session.press(KEYS[(f // 10) % len(KEYS)])
        t, c = time.perf_counter(), time.thread_time()
        frame = session.advance()[0]
        t1 = time.perf_counter()
        write(obj, frame)
        t2 = time.perf_counter()
        cpu[f] = time.thread_time() - c
        bpy.context.view_layer.update()
        depsgraph[f], pose[f], step[f] = time.perf_counter() - t2, t2 - t1, t1 - t
    tick = step + pose
    return {
        "blend": blend.name,
        "lookahead": lookahead,
        "bones": len(obj.pose.bones),
        "setup_ms": 1e3 * setup,
        "step_ms_median": 1e3 * float(np.median(step)),
        "pose_write_ms_median": 1e3 * float(np.median(pose)),
        **{"tick_ms_p%d" % q: 1e3 * float(np.percentile(tick, q)) for q in (50, 90, 99)},
        "tick_ms_max": 1e3 * float(tick.max()),
        # this thread's CPU: what a busy machine's waits leave out
        **{"tick_cpu_ms_p%d" % q: 1e3 * float(np.percentile(cpu, q)) for q in (50, 90, 99)},
        "slow_ticks": int(np.sum(tick > 1e-3 * P90_GOAL_MS)),
        "waited": session.stream.waited,  # ticks that solved the legs of their own frame
        "depsgraph_ms_median": 1e3 * float(np.median(depsgraph)),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--blend", type=Path, nargs="+", default=[ROOT / "sample_blends" / r for r in RIGS]
    )
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--lookahead", type=int, nargs="+", default=[0, SteerSettings().lookahead])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    # before register(), which would start them without a cache, in the background
    kernels.start(str(ROOT / "build" / "numba_cache"), background=False)
    mobility_addon.register()
    try:
        results = [bench(blend, args.frames, k) for blend in args.blend for k in args.lookahead]
    finally:
        mobility_addon.unregister()
    print(
        "bench_steer: %d CPUs (load %.1f), Python %s, bpy %s, %s; %d ticks per rig, a key "
        "every 10"
        % (
            len(os.sched_getaffinity(0)),
            os.getloadavg()[0],
            platform.python_version(),
            bpy.app.version_string,
            kernels.status(),
            args.frames,
        )
    )
    for r in results:
        print(
            "%-20s %3d bones, lookahead %2d: tick p50 %.3f ms (step %.3f + pose write %.3f), "
            "p90 %.3f, p99 %.3f, max %.3f (CPU p50 %.3f, p90 %.3f, p99 %.3f); %d ticks over "
            "%.0f ms, %d waited for a solve; median %s, p90 %s; depsgraph %.3f ms"
            % (
                r["blend"],
                r["bones"],
                r["lookahead"],
                r["tick_ms_p50"],
                r["step_ms_median"],
                r["pose_write_ms_median"],
                r["tick_ms_p90"],
                r["tick_ms_p99"],
                r["tick_ms_max"],
                r["tick_cpu_ms_p50"],
                r["tick_cpu_ms_p90"],
                r["tick_cpu_ms_p99"],
                r["slow_ticks"],
                P90_GOAL_MS,
                r["waited"],
                ("under %.0f ms" if r["tick_ms_p50"] < GOAL_MS else "OVER %.0f ms") % GOAL_MS,
                ("under %.0f ms" if r["tick_ms_p90"] < P90_GOAL_MS else "OVER %.0f ms")
                % P90_GOAL_MS,
                r["depsgraph_ms_median"],
            )
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
        print("wrote " + str(args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
