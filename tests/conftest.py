"""Shared fixtures. Blender-side tests use the extension built and installed as a user would.

bpy is imported lazily so that core tests never need it; the user-resources folder is pointed
at a temporary directory before the first import (see scripts/install_extension.py).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_blends"
MOCAP = ROOT.parent / "shared" / "mocap"
sys.path.insert(0, str(ROOT / "scripts"))

SAMPLE_BLENDS = sorted(p.name for p in SAMPLES.glob("*.blend"))


def pytest_collection_modifyitems(items):
    for item in items:
        if "addon" in getattr(item, "fixturenames", ()):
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


def open_sample(bpy, name: str):
    """Open a sample blend; returns its armature object, made active."""
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / name))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    return obj


@pytest.fixture
def sample(bpy):
    return lambda name: open_sample(bpy, name)


def submodule(addon, name: str):
    """A module of the installed extension, e.g. ``submodule(addon, 'core.clip')``."""
    import importlib

    return importlib.import_module(addon.__name__ + "." + name)


def evaluated_world(bpy, obj, frames, names=None):
    """Blender's own evaluated world matrices (F, B, 4, 4) of `names` (default: all bones)."""
    import numpy as np

    names = names or [b.name for b in obj.data.bones]
    out = np.empty((len(frames), len(names), 4, 4))
    bpy.context.view_layer.update()  # a just-assigned action is not evaluated before this
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f), subframe=float(f) % 1.0)
        mw = np.array(obj.matrix_world)
        for b, n in enumerate(names):
            out[k, b] = mw @ np.array(obj.pose.bones[n].matrix)
    return out
