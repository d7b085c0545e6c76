"""Benchmark ``kernels._metrics_lanes`` and ``_balance_lanes`` (L samples at once) against
``_metrics_sample`` and ``_balance_sample`` (one at a time) on the same samples of the ACCAD
walk cycle, one thread, CPU time:

    .venv-numba/bin/python scripts/bench_metrics_lanes.py [--samples 256] [--rounds 15]

The samples' legs, collisions and balance come first, sample by sample as ``kernels._quality``
has them (tests/test_kernels.py's ``_per_sample``); then, interleaved round by round, the
metrics and the balance of every sample by each route in a compiled loop (the metrics' bits
reset from their copy before each, the same work for both), the median ns a sample per route.
The results are checked bit for bit first.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from test_kernels import _in_lanes, _per_sample  # noqa: E402

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender.analysis import build_controller  # noqa: E402
from mobility_addon.core import grid, kernels, sampling  # noqa: E402


def drivers(numba):
    """The compiled loops: every sample's metrics by ``_metrics_sample``, and by
    ``_metrics_lanes`` group by group, `reps` times."""
    one, lanes = kernels._metrics_sample, kernels._metrics_lanes

    @numba.njit(nogil=True, error_model="numpy")
    def per_sample(solved, turns, rows, ints, par, over, common, spin, start, bits, counts, reps):
        heading = np.empty((3, bits.shape[1]))
        for _ in range(reps):
            for s in range(bits.shape[0]):
                for i in range(bits.shape[1]):
                    bits[s, i] = start[s, i]
                one(solved, turns, s, rows, ints, par, over, common, spin[s], bits[s], heading,
                    False, counts[s])  # fmt: skip

    @numba.njit(nogil=True, error_model="numpy")
    def in_lanes(solved, turns, rows, ints, par, over, common, re, im, start, bits, counts, reps):
        n, m = bits.shape[1], bits.shape[2]
        heading, lane = np.empty((3, n, m)), np.empty(kernels.ML_ROWS * kernels.LANES)
        for _ in range(reps):
            for g in range(bits.shape[0]):
                for i in range(n):
                    for q in range(m):
                        bits[g, i, q] = start[g, i, q]
                lanes(solved[g], turns[g], rows, ints, par, over, common, re[g], im[g], bits[g],
                      heading, lane, False, counts[g])  # fmt: skip

    return per_sample, in_lanes


def balance_drivers(numba):
    """The compiled loops of the balance: every sample's by ``_balance_sample``, and by
    ``_balance_lanes`` group by group, `reps` times."""
    one, lanes = kernels._balance_sample, kernels._balance_lanes

    @numba.njit(nogil=True, error_model="numpy")
    def per_sample(solved, turns, rows, par, fixed, xy, spin, out, reps):
        upper, ground, frames, at_rest, walking, fps, leg = fixed
        n = out.shape[1]
        centre, world = np.empty(n, dtype=np.complex128), np.empty(n, dtype=np.complex128)
        corners, mark = np.empty((2, 6)), np.empty(n, dtype=np.bool_)
        for _ in range(reps):
            for s in range(out.shape[0]):
                one(solved, turns, s, rows, par, upper, ground, xy[s], spin[s], frames, at_rest,
                    walking, fps, leg, centre, world, corners, mark, out[s])  # fmt: skip

    @numba.njit(nogil=True, error_model="numpy")
    def in_lanes(solved, turns, rows, par, fixed, x_re, x_im, s_re, s_im, out, reps):
        upper, ground, frames, at_rest, walking, fps, leg = fixed
        n, m = out.shape[1], out.shape[2]
        centre, mark = np.empty((4, n, m)), np.empty(n, dtype=np.bool_)
        lane = np.empty(kernels.BL_ROWS * kernels.LANES)
        corners = np.empty(kernels.BL_CORNERS * kernels.LANES)
        for _ in range(reps):
            for g in range(out.shape[0]):
                lanes(solved[g], turns[g], rows, par, upper, ground, x_re[g], x_im[g],
                      s_re[g], s_im[g], frames, at_rest, walking, fps, leg, centre, mark, corners,
                      lane, out[g])  # fmt: skip

    return per_sample, in_lanes


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--blend", default=str(ROOT / "sample_blends" / "accad_walk.blend"))
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--reps", type=int, default=10)
    args = p.parse_args(argv)
    kernels.start(str(ROOT / "build" / "numba_cache"), background=False)
    mobility_addon.register()
    try:  # Blender 4.5 as a module hangs at exit on classes left registered
        bpy.ops.wm.open_mainfile(filepath=args.blend)
        obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        bpy.context.view_layer.objects.active = obj
        bpy.ops.mobility.analyze_clip()
        bench(build_controller(obj).controller, args)
    finally:
        mobility_addon.unregister()
    return 0


def bench(controller, args) -> None:
    """The samples' legs, then the routes checked and timed (prints them)."""
    import numba  # pyright: ignore[reportMissingImports]

    ranges = grid.MapRequest().ranges(controller.path_length)
    rng = np.random.default_rng(29)
    count = args.samples
    samples = np.array([rng.uniform(*r, count) for r in ranges] + [np.zeros(count)])
    samples[2, 1::2] = rng.uniform(-1.3, 1.3, count // 2)  # every other one oriented
    model = sampling.QualityModel(controller)
    per, (rows, ints, par, common), balance = _per_sample(kernels, model, samples)
    solved, turns, spin, xy, bits, away = per
    over = np.array(
        [[kernels._over2(v[at + j]) for at in (kernels.M_CHANGE, kernels.M_SPEED) for j in range(3)]
         for v in par]
    )  # fmt: skip
    fixed = (rows, ints, par, over, common)
    per_sample, in_lanes = drivers(numba)
    want, work = np.empty((count, kernels.M_COUNT)), bits.copy()
    runs = {"sample": lambda reps: per_sample(solved, turns, *fixed, spin, bits, work, want, reps)}
    for m in (8, 16):
        grouped = [_in_lanes(x, m) for x in (solved, turns, spin.real, spin.imag)]
        start = _in_lanes(bits, m)
        got, lanes_work = np.empty((count // m, kernels.M_COUNT, m)), start.copy()
        runs["lanes%d" % m] = lambda reps, g=grouped, b=start, w=lanes_work, got=got: in_lanes(
            g[0], g[1], *fixed, g[2], g[3], b, w, got, reps
        )
        runs["lanes%d" % m](1)
        runs["sample"](1)
        flat = np.moveaxis(got, 1, -1).reshape(count, kernels.M_COUNT)
        assert flat.tobytes() == want.tobytes(), "lanes %d differ" % m
    one_b, lanes_b = balance_drivers(numba)
    balance = tuple(np.asarray(b) if isinstance(b, np.ndarray) else b for b in balance)
    balance = balance[:4] + (bool(balance[4]), float(balance[5]), float(balance[6]))
    out = np.empty_like(away)
    runs["balance"] = lambda reps: one_b(solved, turns, rows, par, balance, xy, spin, out, reps)
    runs["balance"](1)
    assert out.tobytes() == away.tobytes()
    for m in (8, 16):
        grouped = [_in_lanes(x, m) for x in (solved, turns, xy.real, xy.imag, spin.real, spin.imag)]
        got = np.empty((count // m, bits.shape[1], m))
        runs["balance%d" % m] = lambda reps, g=grouped, got=got: lanes_b(
            g[0], g[1], rows, par, balance, *g[2:], got, reps
        )
        runs["balance%d" % m](1)
        assert np.moveaxis(got, -1, 1).reshape(away.shape).tobytes() == away.tobytes()
    times = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, run in runs.items():
            c0 = time.process_time()
            run(args.reps)
            times[name].append((time.process_time() - c0) / (args.reps * count) * 1e9)
    print("load %s, %d samples x %d frames" % (os.getloadavg()[0], count, bits.shape[1]))
    for name, values in times.items():
        base = statistics.median(times["balance" if name.startswith("balance") else "sample"])
        med = statistics.median(values)
        print("%-9s %7.1f ns a sample (min %.1f)  x%.2f" % (name, med, min(values), base / med))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
