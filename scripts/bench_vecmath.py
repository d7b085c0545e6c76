"""Benchmark core.vecmath against libm (math.*) in compiled lane loops: ns an element over
4096 contiguous doubles, and whether LLVM vectorised the loop.

    .venv-numba/bin/python scripts/bench_vecmath.py [--rounds 15] [--reps 400]

Each round times ours and libm's loop back to back (processor time, ``reps`` passes each), so
the machine's drift hits both alike; the table gives the medians over the rounds. "packed"
counts the loop's packed double multiplies and additions (vmulpd, vaddpd, vsubpd, vfmadd*pd)
on zmm (AVX-512) and ymm (AVX2) registers; "calls" the calls left in it (libm's, for theirs).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mobility_addon.core import vecmath  # noqa: E402

L = 4096
jit = numba.njit(error_model="numpy")  # as the kernels compile theirs
sin_cos = numba.njit(inline="always")(vecmath.sin_cos)
atan2 = numba.njit(inline="always")(vecmath.atan2)
asin = numba.njit(inline="always")(vecmath.asin)
acos = numba.njit(inline="always")(vecmath.acos)
exp = numba.njit(inline="always")(vecmath.exp)
hypot = numba.njit(inline="always")(vecmath.hypot)


@jit
def ours_sin_cos(x, c, s):
    for lane in range(x.shape[0]):
        c[lane], s[lane] = sin_cos(x[lane])


@jit
def libm_sin_cos(x, c, s):
    for lane in range(x.shape[0]):
        c[lane] = math.cos(x[lane])
        s[lane] = math.sin(x[lane])


@jit
def ours_atan2(y, x, out):
    for lane in range(x.shape[0]):
        out[lane] = atan2(y[lane], x[lane])


@jit
def libm_atan2(y, x, out):
    for lane in range(x.shape[0]):
        out[lane] = math.atan2(y[lane], x[lane])


@jit
def ours_asin(x, out):
    for lane in range(x.shape[0]):
        out[lane] = asin(x[lane])


@jit
def libm_asin(x, out):
    for lane in range(x.shape[0]):
        out[lane] = math.asin(x[lane])


@jit
def ours_acos(x, out):
    for lane in range(x.shape[0]):
        out[lane] = acos(x[lane])


@jit
def libm_acos(x, out):
    for lane in range(x.shape[0]):
        out[lane] = math.acos(x[lane])


@jit
def ours_exp(x, out):
    for lane in range(x.shape[0]):
        out[lane] = exp(x[lane])


@jit
def libm_exp(x, out):
    for lane in range(x.shape[0]):
        out[lane] = math.exp(x[lane])


@jit
def ours_hypot(y, x, out):
    for lane in range(x.shape[0]):
        out[lane] = hypot(y[lane], x[lane])


@jit
def libm_hypot(y, x, out):
    for lane in range(x.shape[0]):
        out[lane] = math.hypot(y[lane], x[lane])


def cases():
    """name: (ours, libm, inputs and outputs)."""
    rng = np.random.default_rng(0)
    unit = rng.uniform(-1.0, 1.0, L)
    out = [np.empty(L), np.empty(L)]
    return {
        "sin_cos": (ours_sin_cos, libm_sin_cos, (rng.uniform(-10.0, 10.0, L), *out)),
        "atan2": (ours_atan2, libm_atan2, (rng.uniform(-1.0, 1.0, L), unit, out[0])),
        "asin": (ours_asin, libm_asin, (unit, out[0])),
        "acos": (ours_acos, libm_acos, (unit, out[0])),
        "exp": (ours_exp, libm_exp, (rng.uniform(-10.0, 10.0, L), out[0])),
        "hypot": (ours_hypot, libm_hypot, (rng.uniform(-1.0, 1.0, L), unit, out[0])),
    }


PACKED = re.compile(r"\bv(?:mul|add|sub|fmadd\w*|fmsub\w*)pd\b")


def vectorised(fn) -> tuple[int, int, int]:
    """(zmm, ymm packed double arithmetic instructions, calls) in the loop's own function (the
    assembly's first; the Python wrapper after it calls numba's runtime)."""
    asm = fn.inspect_asm(fn.signatures[0]).split("@function")[1]
    lines = asm.splitlines()
    packed = [line for line in lines if PACKED.search(line)]
    return (
        sum("zmm" in line for line in packed),
        sum("ymm" in line for line in packed),
        sum(line.split()[:1] in (["call"], ["callq"]) for line in lines),
    )


def ns_per_element(fn, args, reps: int) -> float:
    t = time.process_time()
    for _ in range(reps):
        fn(*args)
    return (time.process_time() - t) / reps / L * 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--reps", type=int, default=400)
    opts = parser.parse_args()
    table = cases()
    for ours, libm, args in table.values():  # compile first
        ours(*args)
        libm(*args)
    times = {name: ([], []) for name in table}
    for _ in range(opts.rounds):
        for name, (ours, libm, args) in table.items():
            times[name][0].append(ns_per_element(ours, args, opts.reps))
            times[name][1].append(ns_per_element(libm, args, opts.reps))
    print("numba %s, load %s" % (numba.__version__, " ".join("%.2f" % v for v in os.getloadavg())))
    head = ("", "ours ns", "libm ns", "speedup", "ours", "libm")
    print("%-8s %10s %10s %8s   %-24s %-24s" % head)
    for name, (ours, libm, _) in table.items():
        a, b = float(np.median(times[name][0])), float(np.median(times[name][1]))
        shown = ["zmm %d ymm %d calls %d" % vectorised(fn) for fn in (ours, libm)]
        print("%-8s %10.2f %10.2f %7.1fx   %-24s %-24s" % (name, a, b, b / a, *shown))


if __name__ == "__main__":
    main()
