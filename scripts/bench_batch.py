"""Benchmark the batch: the sample clips with planar maps, with 1 and with 2 worker processes.

    .venv/bin/python scripts/bench_batch.py [--clips sample_blends] [--jobs 1 2] [--json OUT.json]

Each run starts from an empty results folder. Reports per run the total time (workers' start-up
included), the mean time per clip (a worker's own timing: load, analysis, map), and each
worker's start-up (Blender as a module imported, factory settings, the add-on registered), then
the speed-up of every run over the first.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import batch

ROOT = Path(__file__).resolve().parent.parent


def run(folder: Path, jobs: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        out = Path(tmp)
        start = time.perf_counter()
        manifest = batch.make_manifest(
            folder, out, {"maps": ["planar"], "cell": 0.0, "save_blends": False}
        )
        result = batch.run_clips(out, jobs=jobs, echo=lambda line: None)
        total = time.perf_counter() - start
    records = result["records"]
    failed = [r["clip"] for r in records if r["status"] != "ok"]
    if failed:
        raise SystemExit("clips did not pass: %s" % ", ".join(failed))
    return {
        "jobs": jobs,
        "clips": len(manifest["clips"]),
        "total_s": total,
        "per_clip_s": statistics.mean(r["timings_s"]["total"] for r in records),
        "startup_s": result["startup_s"],
    }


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
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    sys.exit(main())
