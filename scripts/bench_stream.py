"""Benchmark the streaming controller: the cost of producing one frame, as steering does.

    .venv/bin/python scripts/bench_stream.py [--blend sample_blends/accad_walk.blend]
        [--frames 2000] [--lean 1.0] [--json OUT.json]

The parameters change every 10 frames (as keyboard steering would). Both legs are solved over
the whole cycle (as the batch does) when the parameters are set and when a cycle starts, with
the frames ahead predicted from the parameter ramp: those frames cost the most (the p90 and
max), the others only carry the body; the mean is what a second of steering costs; with --lean
the lean into turns too. The CPU p90 (this thread's) says what a busy machine's waits leave out.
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
from mobility_addon.blender.analysis import build_controller  # noqa: E402
from mobility_addon.core.stream import ChainSettings, StreamingController  # noqa: E402

P90_GOAL_MS = 1.0  # no slow frames (issue 29)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--lean", type=float, default=0.0, help="lean into turns, 0..2")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    mobility_addon.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
        bpy.context.view_layer.objects.active = obj
        bpy.ops.mobility.analyze_clip()
        t0 = time.perf_counter()
        controller = build_controller(obj).controller
        streamer = StreamingController(controller, ChainSettings(lean=args.lean))
        setup = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        times, cpu = np.empty(args.frames), np.empty(args.frames)
        for f in range(args.frames):
            if f % 10 == 0:
                streamer.set_parameters(
                    rng.uniform(-0.2, 0.2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3)
                )
            t, c = time.perf_counter(), time.thread_time()
            streamer.step()
            times[f], cpu[f] = time.perf_counter() - t, time.thread_time() - c
    finally:
        mobility_addon.unregister()
    result = {
        "bpy": bpy.app.version_string,
        "cpus": len(os.sched_getaffinity(0)),
        "clip_frames": controller.frame_count,
        "lean": args.lean,
        "setup_ms": 1e3 * setup,
        "frame_ms_median": 1e3 * float(np.median(times)),
        "frame_ms_mean": 1e3 * float(times.mean()),
        "frame_ms_p90": 1e3 * float(np.percentile(times, 90)),
        "frame_ms_max": 1e3 * float(times.max()),
        "frame_cpu_ms_p90": 1e3 * float(np.percentile(cpu, 90)),  # this thread's
        "frames_per_s": float(1.0 / np.median(times)),
    }
    print(
        "bench_stream: %s CPUs, Python %s, bpy %s"
        % (result["cpus"], platform.python_version(), result["bpy"])
    )
    print(
        "cycle of %d frames, lean %g; controller + streamer set-up %.1f ms"
        % (result["clip_frames"], args.lean, result["setup_ms"])
    )
    print(
        "per frame: median %.3f ms, mean %.3f ms, p90 %.3f ms (CPU %.3f), max %.3f ms "
        "(%.0f frames/s); p90 %s the %.0f ms goal"
        % (
            result["frame_ms_median"],
            result["frame_ms_mean"],
            result["frame_ms_p90"],
            result["frame_cpu_ms_p90"],
            result["frame_ms_max"],
            result["frames_per_s"],
            "under" if result["frame_ms_p90"] < P90_GOAL_MS else "OVER",
            P90_GOAL_MS,
        )
    )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        print("wrote " + str(args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
