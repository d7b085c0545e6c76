"""Profile the compiled quality kernel with Linux perf: where a sample's time goes, by function
and by kind of instruction (packed vector, scalar floating point, integer and control).

    .venv-numba/bin/python scripts/profile_kernels.py [--blend sample_blends/accad_walk.blend]
        [--object NAME] [--seconds 8] [--classes-only] [--hot FUNCTION] [--out build/profile]

Runs itself under ``perf record -e cpu-clock`` (no hardware counters needed), measuring the
planar map's 64 x 64 samples in a loop; the child writes the entry address of every function
of the kernel's library and copies each function's machine code out of memory. The samples'
addresses are then attributed to the functions (the nearest entry below), and each sample to
the instruction before it (the sample's skid) as packed (``v...pd``, mask), scalar (``v...sd``)
or other. ``--hot NAME`` prints the hottest 256-byte stretches of that function's code,
disassembled (``objdump``), with their samples: a scalar stretch in a lane loop is a loop
LLVM did not vectorise (``docs/performance.md`` tells what that has been so far).
"""

from __future__ import annotations

import argparse
import bisect
import collections
import ctypes
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FUNCTION = re.compile(r"kernels\d+(_[a-z_]+)B")
INSTRUCTION = re.compile(r"\s+([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*([a-z0-9]+)")


def child(args) -> None:
    """Measure in a loop; write the functions' entries and code into `args.out`."""
    import numpy as np
    from bench_coverage import _ranges, open_clip  # (this folder's: a clip opened, analysed)

    import mobility_addon
    from mobility_addon.core import grid, kernels, quality, sampling

    kernels.start(str(ROOT / "build" / "numba_cache"), background=False)
    if not kernels.ready():
        raise SystemExit(
            "profile_kernels: the compiled kernels are unavailable: %s" % kernels.status()
        )
    mobility_addon.register()
    _, controller = open_clip(args)
    model = sampling.QualityModel(controller, quality.QualitySettings())
    stretch, turn = grid.parameter_grid(*_ranges(controller), (64, 64))
    kernel = kernels.get("quality")
    assert kernel is not None  # (ready above)
    entries = {}
    for compiled in kernel.overloads.values():
        library = compiled.library
        for fn in library._shared_module.functions:  # numba's: cached code has no other list
            own = fn.name.startswith("_ZN") and "cpython" not in fn.name  # not the wrappers
            if own and not fn.is_declaration and (m := FUNCTION.search(fn.name)):
                entries[m.group(1)] = library._codegen._engine.get_function_address(fn.name)
    ordered = sorted(entries.items(), key=lambda e: e[1])
    for (name, start), (_, end) in zip(ordered, ordered[1:] + [(None, ordered[-1][1] + 0x40000)]):
        (args.out / (name + ".bin")).write_bytes(ctypes.string_at(start, min(end - start, 0x40000)))
    (args.out / "entries.json").write_text(json.dumps(entries))
    measure = model.measure_classes if args.classes_only else model.measure
    flat = [np.ascontiguousarray(p, dtype=float).reshape(-1) for p in (stretch, turn)]
    until = time.perf_counter() + args.seconds
    while time.perf_counter() < until:
        measure(flat[0], flat[1], 0.0)
    mobility_addon.unregister()


def kind(mnemonic: str) -> str:
    if mnemonic.startswith("v") and mnemonic.endswith(("sd", "ss")):
        return "scalar"
    return "packed" if mnemonic.startswith(("v", "k")) else "other"


def report(args) -> None:
    entries = json.loads((args.out / "entries.json").read_text())
    starts = sorted((address, name) for name, address in entries.items())
    addresses = [a for a, _ in starts]
    ips = subprocess.run(
        ["perf", "script", "-i", str(args.out / "perf.data"), "-F", "ip"],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    hits = {name: collections.Counter() for name in entries}
    for ip in (int(x, 16) for x in ips):
        j = bisect.bisect_right(addresses, ip) - 1
        if j >= 0 and ip - addresses[j] < 0x40000:
            hits[starts[j][1]][ip - addresses[j]] += 1
    total = sum(sum(h.values()) for h in hits.values())
    print(
        "%d samples in the kernel (%d in all)%s"
        % (total, len(ips), " (classes only)" * args.classes_only)
    )
    for name, h in sorted(hits.items(), key=lambda e: -sum(e[1].values())):
        count = sum(h.values())
        if not count:
            continue
        code = disassemble(args.out / (name + ".bin"))
        kinds, before = collections.Counter(), None
        for offset, mnemonic, _ in code:
            if before and offset in h:
                kinds[kind(before)] += h[offset]
            before = mnemonic
        shares = "  ".join("%s %.0f%%" % (k, 100 * v / count) for k, v in kinds.most_common())
        print("%-18s %5.1f%%   %s" % (name, 100 * count / max(total, 1), shares))
    if args.hot and args.hot not in hits:
        raise SystemExit("profile_kernels: no function %r; one of %s" % (args.hot, sorted(hits)))
    if args.hot:
        hot(args.hot, hits[args.hot], disassemble(args.out / (args.hot + ".bin")))


def disassemble(path: Path) -> list[tuple[int, str, str]]:
    text = subprocess.run(
        ["objdump", "-D", "-b", "binary", "-mi386:x86-64", str(path)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [
        (int(m.group(1), 16), m.group(2), line)
        for line in text.splitlines()
        if (m := INSTRUCTION.match(line))
    ]


def hot(name: str, h: collections.Counter, code) -> None:
    stretches = collections.Counter()
    for offset, count in h.items():
        stretches[offset // 256] += count
    for stretch, count in stretches.most_common(4):
        print("\n%s %05x-%05x: %d samples" % (name, stretch * 256, stretch * 256 + 256, count))
        for offset, _, line in code:
            if offset // 256 == stretch and h.get(offset):
                print("%6d %s" % (h[offset], line.strip()[:110]))


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--object", help="armature object (default: the active or first armature)")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--classes-only", action="store_true")
    parser.add_argument("--hot", default=None, help="a function to show the hottest code of")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "profile")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args)
    for tool in ("perf", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit("profile_kernels: needs %s (Linux perf and binutils)" % tool)
    args.out.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, __file__, "--child", "--blend", str(args.blend)]
    command += ["--object", args.object] if args.object else []
    command += ["--seconds", str(args.seconds), "--out", str(args.out)]
    command += ["--classes-only"] * args.classes_only
    record = ["perf", "record", "-q", "-e", "cpu-clock", "-F", "2000"]
    record += ["-o", str(args.out / "perf.data"), "--"]
    subprocess.run(record + command, check=True, stdout=subprocess.DEVNULL)
    report(args)


if __name__ == "__main__":
    main()
