"""Shared fixtures. Blender-side tests use the extension built and installed as a user would.

bpy is imported lazily so that core tests never need it; the user-resources folder is pointed
at a temporary directory before the first import (see scripts/install_extension.py).
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT, open_sample

# What can differ on Blender 4.5 LTS runs again there (dev.py test: -m lts): actions and slots,
# importers and exporters, keys as written and read back, operators, panels, the extension's
# install, files saved and reopened. The numpy-heavy measures on the pose (maps, door, follow,
# steering, lean, motion quality) go through the same glue and run on 5.0 only.
LTS_MODULES = {
    "test_analyze",
    "test_cli",
    "test_coverage_operator",
    "test_deform",
    "test_extension",
    "test_faults",
    "test_fk_parity",
    "test_library",
    "test_markers",
    "test_panels",
    "test_real_clips",
    "test_steps",
    "test_variants",
}


def pytest_collection_modifyitems(items):
    for item in items:
        if {"addon", "built_zip"} & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.blender)
        if item.get_closest_marker("blender") and item.module.__name__ in LTS_MODULES:
            item.add_marker(pytest.mark.lts)


@pytest.fixture(scope="session")
def built_zip(tmp_path_factory) -> Path:
    import build_extension

    return build_extension.build(tmp_path_factory.mktemp("dist"))


@pytest.fixture(scope="session")
def addon(built_zip):
    """The installed, enabled extension package ``bl_ext.<repo>.mobility_addon``."""
    import install_extension

    package = install_extension.install(built_zip)
    yield package
    install_extension.disable(package)


@pytest.fixture
def bpy(addon):
    """bpy with an empty scene (add-ons stay enabled, unlike read_factory_settings)."""
    import bpy as _bpy

    _bpy.ops.wm.read_homefile(use_empty=True)
    return _bpy


@pytest.fixture
def sample(bpy):
    return lambda name: open_sample(bpy, name)


@pytest.fixture
def walk(addon, sample, bpy):
    """The ACCAD walk sample, analysed, its armature active."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    return obj


@pytest.fixture(scope="session")
def variants(addon, tmp_path_factory):
    """The real-clip variants (scripts/make_clip_variants.py), made once for the whole run (the
    first pytest-xdist worker to need them makes them, the others wait): (folder, manifest)."""
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the run's folder, above each worker's own
    out = shared / "variants"
    with open(shared / "variants.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "variants.json").exists():
            script = ROOT / "scripts" / "make_clip_variants.py"
            command = [sys.executable, str(script), "--out", str(out)]
            subprocess.run(command, check=True, timeout=600)
    return out, json.loads((out / "variants.json").read_text())["variants"]
