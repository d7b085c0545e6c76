"""Benchmark the streaming controller: the cost of producing one frame, as steering does.

    .venv/bin/python scripts/bench_stream.py [--blend sample_blends/accad_walk.blend]
        [--frames 2000] [--lean 1.0] [--lookahead 0 12] [--json OUT.json]

The parameters change every 10 frames (as keyboard steering would). Both legs are solved over
the whole cycle (as the batch does) when the parameters are set and when a cycle starts, with
the frames ahead predicted from the parameter ramp. Without a lookahead (0: every solve in the
step that needs it) those steps cost the most (the p90 and max), the others only carry the
body; with one (the steering session's, ``SteerSettings.lookahead``) the streamer plans that
many frames ahead and spreads each solve over the steps before it is needed. Both are run, one
after the other; the mean is what a second of streaming costs; with --lean the lean into
turns too. The CPU p90 (this thread's) says what a busy machine's waits leave out, and each
stage of a spread solve is listed with its CPU time. With numba the compiled kernels are
used, from the cache bench_coverage uses (``build/numba_cache``: the first run compiles them,
about 80 s of a core, before any step is timed).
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
from mobility_addon.core import kernels  # noqa: E402
from mobility_addon.core.steering import SteerSettings  # noqa: E402
from mobility_addon.core.stream import ChainSettings, StreamingController  # noqa: E402

P90_GOAL_MS = 1.0  # no slow frames (issue 29)


def percentiles(prefix: str, seconds: np.ndarray) -> dict:
    """{prefix_p50 .. prefix_max: ms} of per-frame times."""
    ms = 1e3 * seconds
    out = {"%s_p%d" % (prefix, q): float(np.percentile(ms, q)) for q in (50, 90, 99)}
    out[prefix + "_max"] = float(ms.max())
    out[prefix + "_mean"] = float(ms.mean())
    return out


def bench(controller, lean: float, lookahead: int, frames: int, pace: float) -> dict:
    t0 = time.perf_counter()
    streamer = StreamingController(controller, ChainSettings(lean=lean), lookahead=lookahead)
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    times, cpu = np.empty(frames), np.empty(frames)
    for f in range(frames):
        if f % 10 == 0:
            streamer.set_parameters(
                rng.uniform(-0.2, 0.2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3)
            )
        t, c = time.perf_counter(), time.thread_time()
        streamer.step()
        times[f], cpu[f] = time.perf_counter() - t, time.thread_time() - c
        if pace:
            time.sleep(pace)
    return {
        "lookahead": lookahead,
        "streamer_setup_ms": 1e3 * setup,
        **percentiles("frame_ms", times),
        **percentiles("frame_cpu_ms", cpu),  # this thread's
        "slow_frames": int(np.sum(times > 1e-3 * P90_GOAL_MS)),
        "waited": streamer.waited,  # frames whose step solved their legs
        "stage_cpu_ms": [1e3 * c for c in streamer.stage_costs],  # a spread solve's stages
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--lean", type=float, default=0.0, help="lean into turns, 0..2")
    parser.add_argument("--lookahead", type=int, nargs="+", default=[0, SteerSettings().lookahead])
    parser.add_argument(
        "--pace", type=float, default=0.0, help="seconds between frames (0: back to back)"
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    # before register(), which would start them without a cache, in the background
    kernels.start(str(ROOT / "build" / "numba_cache"), background=False)
    mobility_addon.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
        bpy.context.view_layer.objects.active = obj
        bpy.ops.mobility.analyze_clip()
        t0 = time.perf_counter()
        controller = build_controller(obj).controller
        setup = time.perf_counter() - t0
        runs = [bench(controller, args.lean, k, args.frames, args.pace) for k in args.lookahead]
    finally:
        mobility_addon.unregister()
    result = {
        "bpy": bpy.app.version_string,
        "cpus": len(os.sched_getaffinity(0)),
        "kernels": kernels.status(),
        "load": os.getloadavg()[0],
        "clip_frames": controller.frame_count,
        "lean": args.lean,
        "controller_setup_ms": 1e3 * setup,
        "runs": runs,
    }
    print(
        "bench_stream: %s CPUs (load %.1f), Python %s, bpy %s, %s"
        % (
            result["cpus"],
            result["load"],
            platform.python_version(),
            result["bpy"],
            result["kernels"],
        )
    )
    print(
        "cycle of %d frames, lean %g, parameters set every 10 frames; controller %.1f ms"
        % (result["clip_frames"], args.lean, result["controller_setup_ms"])
    )
    for r in runs:
        print(
            "lookahead %2d: per frame p50 %.3f, p90 %.3f, p99 %.3f, max %.3f ms, mean %.3f "
            "(CPU p50 %.3f, p90 %.3f, p99 %.3f); %d frames over %.0f ms, %d waited for a "
            "solve; p90 %s the goal"
            % (
                r["lookahead"],
                r["frame_ms_p50"],
                r["frame_ms_p90"],
                r["frame_ms_p99"],
                r["frame_ms_max"],
                r["frame_ms_mean"],
                r["frame_cpu_ms_p50"],
                r["frame_cpu_ms_p90"],
                r["frame_cpu_ms_p99"],
                r["slow_frames"],
                P90_GOAL_MS,
                r["waited"],
                "under" if r["frame_ms_p90"] < P90_GOAL_MS else "OVER",
            )
        )
        if r["stage_cpu_ms"]:
            print(
                "  a solve spread over the steps: %d stages, %.2f ms of CPU (%s)"
                % (
                    len(r["stage_cpu_ms"]),
                    sum(r["stage_cpu_ms"]),
                    " ".join("%.2f" % c for c in r["stage_cpu_ms"]),
                )
            )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        print("wrote " + str(args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
