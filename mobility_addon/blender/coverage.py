"""Coverage-quality maps of an armature's clip: computed in core, placed in the scene, saved."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mathutils import Matrix

from ..core import coverage
from ..core.clip import ClipError
from ..core.quality import QualitySettings
from . import heatmap
from .analysis import build_controller

KINDS = ("PLANAR", "ORIENTATION", "VOLUME")


def addon_version() -> str:
    """The extension's version, from its manifest (beside the package, or in the repository)."""
    here = Path(__file__).resolve().parent.parent
    for manifest in (here / "blender_manifest.toml", here.parent / "blender_manifest.toml"):
        if manifest.exists():
            return tomllib.loads(manifest.read_text(encoding="utf-8"))["version"]
    return "unknown"


@dataclass(frozen=True)
class MapOptions:
    cell: float = 0.0  # m; 0 = from the clip's size
    orientation_cells: int = coverage.ORIENTATION_CELLS
    settings: QualitySettings = field(default_factory=QualitySettings)


def compute_map(controller, kind: str, options: MapOptions = MapOptions(), progress=None):
    """The map of `kind` (pure numpy: safe to run off the main thread)."""
    if kind not in KINDS:
        raise ClipError("unknown map kind %r; use one of %s" % (kind, ", ".join(KINDS)))
    cell = options.cell or None
    if kind == "PLANAR":
        return coverage.planar_map(
            controller, cell=cell, settings=options.settings, progress=progress
        )
    if kind == "ORIENTATION":
        return coverage.orientation_map(
            controller,
            cells=options.orientation_cells,
            settings=options.settings,
            progress=progress,
        )
    return coverage.volume_map(controller, cell=cell, settings=options.settings, progress=progress)


def map_name(clip: str, kind: str) -> str:
    return "%s Map %s" % (clip, kind.capitalize())


def place_map(scene, controller, cmap, kind: str):
    """The map's objects in "Mobility Maps", on the floor at the cycle's start frame; they
    replace an earlier map of the same clip and kind."""
    clip = controller.analysis.clip.name
    start = controller.trajectory.matrices()[0]
    start[2, 3] = 0.0  # on the floor
    return heatmap.build_map_objects(
        scene, cmap, map_name(clip, kind), "%s|%s" % (clip, kind), Matrix(start.tolist())
    )


def save_map(controller, cmap, kind: str, folder) -> dict:
    clip = controller.analysis.clip.name
    stem = Path(folder) / (
        "%s_%s" % ("".join(c if c.isalnum() else "_" for c in clip), kind.lower())
    )
    return coverage.save_map(stem, cmap, clip, addon_version(), controller)


def describe(cmap, kind: str) -> str:
    if kind == "ORIENTATION":
        counts = cmap.bin_counts()
        return "%d cells swept over %d orientations: %d all valid, %d mostly invalid" % (
            cmap.covered.sum(),
            len(cmap.orientations),
            counts[0],
            counts[-1],
        )
    layers = cmap.layers if kind == "VOLUME" else [cmap]
    valid = sum(int(layer.class_counts()[0]) for layer in layers)
    covered = sum(int(layer.covered.sum()) for layer in layers)
    return "%d of %d covered cells fully valid (dark blue)%s" % (
        valid,
        covered,
        " over %d layers" % len(layers) if kind == "VOLUME" else "",
    )


def coverage_map(
    obj,
    scene,
    kind: str,
    folder=None,
    options: MapOptions = MapOptions(),
    progress=None,
    report=None,
):
    """Compute, place and (with `folder`) save a map in one go, as batch runs need.
    Returns (map object, map, written paths)."""
    controller = build_controller(obj).controller
    cmap = compute_map(controller, kind, options, progress)
    map_obj = place_map(scene, controller, cmap, kind)
    paths = save_map(controller, cmap, kind, folder) if folder else {}
    if report is not None:
        report({"INFO"}, "%s: %s" % (map_obj.name, describe(cmap, kind)))
    return map_obj, cmap, paths
