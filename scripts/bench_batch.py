"""Benchmark the batch: the sample clips with planar maps, with 1 and with 2 worker processes.

    .venv/bin/python scripts/bench_batch.py [--clips sample_blends] [--jobs 1 2] [--json OUT.json]

Each run starts from an empty results folder. Reports per run the total time (workers' start-up
included), the mean time per clip (a worker's own timing: load, analysis, map), and each
worker's start-up (Blender as a module imported, factory settings, the add-on registered), then
the speed-up of every run over the first; then what a clip costs: the workers' CPU seconds
(user + sys, start-up included) over the clips, and per stage the mean CPU and wall seconds a
clip (every thread of the worker counted: ``batch.Stages``), the workers' CPU outside the clips
(start-up, exit) and the maps' route (compiled kernels or numpy: run it with a Python that has
numba for the kernels). The goal: under 1.5 CPU-s a clip with --jobs 2.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import batch

ROOT = Path(__file__).resolve().parent.parent
GOAL_CPU_S = 1.5  # a clip's CPU with --jobs 2 (issue 29)


def run(folder: Path, jobs: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        out = Path(tmp)
        start, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        manifest = batch.make_manifest(
            folder, out, {"maps": ["planar"], "cell": 0.0, "save_blends": False}
        )
        result = batch.run_clips(out, jobs=jobs, echo=lambda line: None)
        total = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, ended and waited for
    records = result["records"]
    failed = [r["clip"] for r in records if r["status"] != "ok"]
    if failed:
        raise SystemExit("clips did not pass: %s" % ", ".join(failed))
    stages = sorted({name for r in records for name in r["cpu_s"]}, key=_stage_order)
    return {
        "jobs": jobs,
        "clips": len(manifest["clips"]),
        "total_s": total,
        "per_clip_s": statistics.mean(r["timings_s"]["total"] for r in records),
        "startup_s": result["startup_s"],
        "routes": sorted(set(result["routes"])),
        "workers_cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        "clips_cpu_s": sum(r["cpu_s"]["total"] for r in records),
        "stages": {
            name: {
                "cpu_s": sum(r["cpu_s"].get(name, 0.0) for r in records) / len(records),
                "wall_s": sum(r["timings_s"].get(name, 0.0) for r in records) / len(records),
            }
            for name in stages
        },
    }


STAGES = ("load", "analysis", "maps", "controller", "writing", "scene", "total")


def _stage_order(name: str) -> tuple:
    """The sums first (load, analysis, maps), then their parts, the total last."""
    if name.startswith("map_"):
        return (STAGES.index("controller") + 0.5, name)
    return (STAGES.index(name) if name in STAGES else len(STAGES) - 1, name)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clips", type=Path, default=ROOT / "sample_blends")
    p.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    print("%d cores; clips from %s, planar maps" % (os.cpu_count(), args.clips))
    runs = [run(args.clips, jobs) for jobs in args.jobs]
    for r in runs:
        print(
            "--jobs %d: %d clips in %.1f s, %.2f s per clip, start-up per worker %s s, "
            "speed-up %.2fx"
            % (
                r["jobs"],
                r["clips"],
                r["total_s"],
                r["per_clip_s"],
                ", ".join("%.2f" % s for s in r["startup_s"]),
                runs[0]["total_s"] / r["total_s"],
            )
        )
    for r in runs:
        per_clip = r["workers_cpu_s"] / r["clips"]
        outside = (r["workers_cpu_s"] - r["clips_cpu_s"]) / len(r["startup_s"])
        print(
            "--jobs %d: %.2f CPU-s a clip (workers' user + sys %.1f s, start-up included); %s"
            % (
                r["jobs"],
                per_clip,
                r["workers_cpu_s"],
                "under the %.1f CPU-s goal" % GOAL_CPU_S
                if per_clip < GOAL_CPU_S
                else "OVER the %.1f CPU-s goal" % GOAL_CPU_S,
            )
        )
        print("   maps on the %s" % " / ".join(r["routes"]))
        for name, x in r["stages"].items():
            print("   %-14s %6.3f CPU-s, %6.3f s wall a clip" % (name, x["cpu_s"], x["wall_s"]))
        print("   %-14s %6.3f CPU-s a worker (start-up and exit: outside the clips)"
              % ("worker", outside))  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    sys.exit(main())
