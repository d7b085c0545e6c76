"""Blender 4.5 LTS and 5.0 side by side: the samples open on both without a warning, and the
demo's job gives the same results on both.

Each version runs in its own interpreter (``.venv`` has bpy 5.0.1, ``.venv45`` bpy 4.5), so
these tests run once, from the main suite, and skip a version whose environment is absent.
"""

from __future__ import annotations

import json
import os
import subprocess
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from helpers import ROOT, SAMPLE_BLENDS, SAMPLES

PYTHONS = {"4.5": ROOT / ".venv45" / "bin" / "python", "5.0": ROOT / ".venv" / "bin" / "python"}
DEMO = ROOT / "scripts" / "demo.py"
OPEN_ALL = """
import sys, bpy
for path in sys.argv[1:]:
    bpy.ops.wm.open_mainfile(filepath=path)
    print("opened %s, saved by %d.%d" % (path, *bpy.data.version[:2]), flush=True)
"""


def python_of(version: str):
    python = PYTHONS[version]
    if not python.exists():
        pytest.skip(
            "no %s environment for Blender %s (python3 scripts/dev.py test makes it)"
            % (python.parent.parent.name, version)
        )
    return python


def run(python, *args, timeout=120, user=None):
    """Run `python` on `args`; `user` is the run's own Blender user folder (the extension
    repository lives there: two runs sharing one would wait on each other's lock)."""
    env = dict(os.environ)
    if user is not None:
        env["BLENDER_USER_RESOURCES"] = str(user)
    proc = subprocess.run(
        [str(python), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        env=env,
    )
    return proc, (proc.stdout + proc.stderr).splitlines()


def error_lines(lines):
    return [line for line in lines if line.startswith("Error:")]


@pytest.mark.parametrize("version", sorted(PYTHONS))
def test_samples_open_without_a_newer_blender_warning(version):
    paths = [SAMPLES / name for name in SAMPLE_BLENDS]
    proc, lines = run(python_of(version), "-c", OPEN_ALL, *paths)
    assert proc.returncode == 0, proc.stderr
    assert len(SAMPLE_BLENDS) == 12
    assert sum(line.startswith("opened ") for line in lines) == len(paths)
    assert [line for line in lines if "newer Blender" in line] == []
    assert error_lines(lines) == []  # also: no "Not freed memory blocks" at exit
    # written by the LTS, so every supported version reads them as an older file
    assert {line.rsplit(" ", 1)[-1] for line in lines if line.startswith("opened ")} == {"4.5"}


def test_demo_agrees_on_45_and_50(tmp_path):
    """The demo's job (short: two chained cycles, the planar map, no renders) on both versions:
    the same analysis, the same baked placements, the same planar map classes."""
    pythons = {v: python_of(v) for v in ("4.5", "5.0")}

    def demo(version):
        out = tmp_path / version
        (out / "user").mkdir(parents=True)
        return run(
            pythons[version],
            DEMO,
            "--out",
            out,
            "--dist",
            out / "dist",
            "--steps",
            "2",
            "--maps",
            "planar",
            "--no-render",
            timeout=300,
            user=out / "user",
        )

    with ThreadPoolExecutor(2) as pool:
        runs = dict(zip(pythons, pool.map(demo, pythons)))
    for version, (proc, lines) in runs.items():
        assert proc.returncode == 0, "%s: %s" % (version, proc.stderr[-2000:])
        assert lines[-1] == "all results are in %s" % (tmp_path / version)
        assert error_lines(lines) == [], version
        assert [line for line in lines if "newer Blender" in line] == [], version
        # Blender's own log lines and headless EGL complaints are kept out of what it prints
        assert [line for line in lines if "| Read blend" in line or "EGL" in line] == [], version

    def load(version, name):
        return json.loads((tmp_path / version / name).read_text())

    results = {v: load(v, "accad_walk_results.json") for v in pythons}
    assert results["4.5"]["blender"].startswith("4.5")
    assert results["5.0"]["blender"].startswith("5.0")

    # the analysis: contacts, cycle, phases and bone map exactly; lengths to a micrometre
    a45, a50 = (load(v, "accad_walk_analysis.json") for v in pythons)
    assert _close(a45, a50)
    assert a45["contacts"] == a50["contacts"] and a45["cycle"] == a50["cycle"]

    # what was baked: the placement computed, and the hips where each Blender evaluates the keys
    r45, r50 = results["4.5"], results["5.0"]
    for key in ("right_m", "forward_m", "facing_deg"):
        assert r45["deform"]["placement"][key] == pytest.approx(
            r50["deform"]["placement"][key], abs=1e-6
        )
    assert (r45["steps"]["cycles"], r45["steps"]["frames"]) == (
        r50["steps"]["cycles"],
        r50["steps"]["frames"],
    )
    for job in ("deform", "steps"):
        e45, e50 = r45[job]["baked_end"], r50[job]["baked_end"]
        assert e45["action"] == e50["action"] and e45["frame"] == e50["frame"]
        assert np.allclose(e45["location_m"], e50["location_m"], atol=1e-5)  # 10 micrometres
        assert np.allclose(e45["rotation"], e50["rotation"], atol=1e-5)
        assert r45[job]["max_shortfall_m"] == pytest.approx(r50[job]["max_shortfall_m"], abs=1e-6)

    # the planar map, cell by cell
    classes = {}
    for version in pythons:
        npz = tmp_path / version / results[version]["maps"]["planar"]["files"]["npz"]
        with np.load(npz) as data:
            classes[version] = data["classes"]
    assert classes["4.5"].shape == classes["5.0"].shape
    assert np.array_equal(classes["4.5"], classes["5.0"])
    assert r45["maps"]["planar"]["summary"] == r50["maps"]["planar"]["summary"]


def _close(a, b, tol=1e-6) -> bool:
    """Nested JSON values equal, floats within `tol`."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return abs(a - b) <= tol
    return a == b
