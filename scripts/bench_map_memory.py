"""Benchmark a map's memory at the smallest cell it accepts: the map must stay within the budget
that the cell cap (core/grid.py MAX_CELLS) stands for, about 1 GB, scene objects included.

    .venv/bin/python scripts/bench_map_memory.py [--blend sample_blends/accad_walk.blend]
        [--kinds PLANAR VOLUME]

Each kind runs in its own process (peak memory is per process): the smallest accepted cell is
found from the refusal of a too-small one, the map is computed and placed in the scene, and the
process's peak resident memory (and the baseline after opening the file) is printed.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUDGET_MB = 1024.0


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def one(blend: Path, kind: str) -> dict:
    import bpy

    sys.path.insert(0, str(ROOT))
    import mobility_addon
    from mobility_addon.blender import analysis, coverage
    from mobility_addon.core.errors import MobilityError
    from mobility_addon.core.grid import MapRequest

    mobility_addon.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend))
        obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        controller = analysis.build_controller(obj).controller
        base = peak_mb()
        try:
            coverage.compute_map(controller, kind, MapRequest(cell=1e-4))
            raise SystemExit("a 0.1 mm cell was accepted")
        except MobilityError as exc:
            cell = float(str(exc).rsplit("at least ", 1)[1].split(" m")[0])
        start = time.perf_counter()
        cmap = coverage.compute_map(controller, kind, MapRequest(cell=cell))
        coverage.place_map(bpy.context.scene, controller, cmap, kind)
        seconds = time.perf_counter() - start
        return {
            "kind": kind,
            "cell_m": cell,
            "seconds": seconds,
            "baseline_mb": base,
            "peak_mb": peak_mb(),
        }
    finally:
        mobility_addon.unregister()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--kinds", nargs="+", default=["PLANAR", "VOLUME"])
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(one(args.blend, args.one)))
        return 0
    worst = 0.0
    for kind in args.kinds:
        proc = subprocess.run(
            [sys.executable, __file__, "--blend", str(args.blend), "--one", kind],
            capture_output=True,
            text=True,
            check=True,
        )
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        worst = max(worst, r["peak_mb"])
        print(
            "%-8s smallest cell %.4f m: %.1f s, peak %.0f MB (%.0f MB after opening the file)"
            % (r["kind"], r["cell_m"], r["seconds"], r["peak_mb"], r["baseline_mb"])
        )
    print("budget %.0f MB: %s" % (BUDGET_MB, "met" if worst <= BUDGET_MB else "NOT met"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
