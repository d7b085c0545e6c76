"""Coverage-quality maps of an armature's clip: computed in core, placed in the scene, saved."""

from __future__ import annotations

import contextlib
from pathlib import Path

import bpy
from mathutils import Matrix

from ..core import mapfiles, maps
from ..core.errors import MobilityError
from ..core.grid import MapRequest
from ..core.quality import QualitySettings
from ..core.version import addon_version
from . import heatmap
from .analysis import build_controller
from .progress import CANCELLED, FAILED, PASS, RUNNING, BackgroundJob

COMPUTE = {
    "PLANAR": maps.planar_map,
    "ORIENTATION": maps.orientation_map,
    "VOLUME": maps.volume_map,
}
KINDS = tuple(COMPUTE)


def check_kind(kind: str) -> str:
    if kind not in COMPUTE:
        raise MobilityError("unknown map kind %r; use one of %s" % (kind, ", ".join(KINDS)))
    return kind


def compute_map(controller, kind: str, request: MapRequest = MapRequest(), progress=None):
    """The map of `kind` (pure numpy: safe to run off the main thread)."""
    return COMPUTE[check_kind(kind)](controller, request, progress=progress)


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


def save_map(controller, cmap, folder) -> dict:
    """Write the map's files into `folder`; all of them or, with a clear error, none."""
    clip = controller.analysis.clip.name
    folder = Path(bpy.path.abspath(str(folder)))
    stem = folder / ("%s_%s" % ("".join(c if c.isalnum() else "_" for c in clip), cmap.kind))
    try:
        return mapfiles.save_map(stem, cmap, clip, addon_version(), controller)
    except OSError as exc:
        for ext in mapfiles.SUFFIXES:  # none of a half-written set stays
            with contextlib.suppress(OSError):
                stem.with_name(stem.name + ext).unlink(missing_ok=True)
        raise MobilityError(
            "cannot write the map's files to '%s' (%s); pick a folder you can write to, or "
            "leave Export Folder empty" % (folder, exc.strerror or exc)
        ) from None


def finish_map(scene, controller, cmap, kind: str, folder=None, report=None):
    """Save a computed map's files into `folder` (if any), then place it and report its
    summary: a folder that cannot be written leaves nothing behind. Returns (map object,
    written paths)."""
    paths = save_map(controller, cmap, folder) if folder else {}
    map_obj = place_map(scene, controller, cmap, kind)
    if report is not None:
        report({"INFO"}, "%s: %s" % (map_obj.name, cmap.summary()))
    return map_obj, paths


def map_request(cell: float = 0.0, lean: float = 0.0) -> MapRequest:
    """What the panel and the CLI ask of a map: the cell size (0: from the clip) and the lean
    into turns the deformations are measured with (``core.lean``)."""
    return MapRequest(cell=cell, settings=QualitySettings(lean=lean))


def coverage_map(
    obj,
    scene,
    kind: str,
    folder=None,
    request: MapRequest = MapRequest(),
    progress=None,
    report=None,
):
    """Compute, place and (with `folder`) save a map in one go, as batch runs need.
    Returns (map object, map, written paths)."""
    controller = build_controller(obj).controller
    cmap = compute_map(controller, kind, request, progress)
    map_obj, paths = finish_map(scene, controller, cmap, kind, folder, report)
    return map_obj, cmap, paths


class MapJob:
    """The modal coverage operator's state machine: the map is computed off the main thread
    (``BackgroundJob``), then placed and saved on the main thread by ``finish_map``."""

    def __init__(self, obj, kind: str, cell: float = 0.0, folder=None, lean: float = 0.0):
        check_kind(kind)  # before the work starts, so bad input is reported at once
        request = map_request(cell, lean)
        self.controller = build_controller(obj).controller
        self.kind, self.folder = kind, folder or None
        self.map_obj = None
        self.job = BackgroundJob(
            lambda shown: compute_map(self.controller, kind, request, shown), "Coverage map"
        )

    def start(self, context) -> None:
        self.job.start(context)

    def step(self, context, event, report) -> set:
        """One modal event; returns the operator's result set."""
        state = self.job.step(event)
        if state == PASS:
            return {"PASS_THROUGH"}
        if state == RUNNING:
            return {"RUNNING_MODAL"}
        if state == FAILED:
            error = self.job.error
            if isinstance(error, MobilityError):
                report({"ERROR"}, str(error))
            else:  # a bug, not bad input: say what kind of failure it was
                report({"ERROR"}, "Coverage map failed: %s: %s" % (type(error).__name__, error))
            return {"CANCELLED"}
        if state == CANCELLED:
            report({"WARNING"}, "Coverage map cancelled; nothing was changed")
            return {"CANCELLED"}
        try:
            self.map_obj, _ = finish_map(
                context.scene, self.controller, self.job.result, self.kind, self.folder, report
            )
        except (MobilityError, OSError) as exc:
            report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}
