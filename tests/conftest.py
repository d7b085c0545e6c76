"""Shared fixtures. Blender-side tests use the extension built and installed as a user would.

bpy is imported lazily so that core tests never need it; the user-resources folder is pointed
at a temporary directory before the first import (see scripts/install_extension.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT, open_sample


def pytest_collection_modifyitems(items):
    for item in items:
        if {"addon", "built_zip"} & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.blender)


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


@pytest.fixture(scope="session")
def variants(addon, tmp_path_factory):
    """The real-clip variants (scripts/make_clip_variants.py), made once: (folder, manifest)."""
    out = tmp_path_factory.mktemp("variants")
    script = ROOT / "scripts" / "make_clip_variants.py"
    subprocess.run([sys.executable, str(script), "--out", str(out)], check=True, timeout=300)
    return out, json.loads((out / "variants.json").read_text())["variants"]
