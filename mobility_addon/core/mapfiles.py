"""Map files: ``PATH.npz`` (the cell arrays), ``PATH.json`` (kind, clip, add-on version, grid,
ranges, samples, quality settings, class or bin table with counts, and with the controller its
path length, frame rate and undeformed end) and ``PATH.png`` (``png.map_image``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import MobilityError
from .grid import MapGrid
from .maps import MAP_TYPES
from .png import map_image, write_png
from .quality import QualitySettings

MAP_FORMAT = 1
SUFFIXES = (".npz", ".json", ".png")


def _stem(path) -> Path:
    stem = Path(path)
    return stem.with_suffix("") if stem.suffix in SUFFIXES else stem


def map_metadata(cmap, clip: str, version: str, controller=None) -> dict:
    """JSON-ready description of a map: clip, ranges, thresholds, class table, counts."""
    first = cmap.layers[0]
    meta = {
        "format": MAP_FORMAT,
        "kind": cmap.kind,
        "clip": clip,
        "addon_version": version,
        "frame": "start frame of the cycle: x right, y forward, metres; angles in radians",
        "grid": first.grid.to_dict(),
        "stretch_range_m": list(first.stretch_range),
        "turn_range_rad": list(first.turn_range),
        "samples": list(first.samples),
        "settings": first.settings.to_dict(),
    }
    meta.update(cmap.metadata())
    if controller is not None:
        meta["path_length_m"] = float(controller.path_length)
        meta["frame_count"] = int(controller.frame_count)
        meta["fps"] = float(controller.clip.fps)
        meta["undeformed_end"] = [float(v) for v in controller.end_placement(0.0, 0.0, 0.0)]
    return meta


def save_map(path, cmap, clip: str, version: str, controller=None) -> dict[str, Path]:
    """Write ``PATH.npz``, ``PATH.json`` and ``PATH.png``; `path` may carry any of these
    suffixes or none. Returns the three paths by suffix."""
    stem = _stem(path)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = {ext[1:]: stem.with_name(stem.name + ext) for ext in SUFFIXES}
    meta = map_metadata(cmap, clip, version, controller)
    np.savez_compressed(out["npz"], **cmap.arrays())
    out["json"].write_text(json.dumps(meta, indent=2, allow_nan=False), encoding="utf-8")
    end = meta.get("undeformed_end")
    write_png(out["png"], map_image(cmap, end=end[:2] if end else None))
    return out


def load_map(path):
    """(map, metadata) from files written by ``save_map``."""
    stem = _stem(path)
    meta = json.loads(stem.with_name(stem.name + ".json").read_text(encoding="utf-8"))
    if meta.get("format") != MAP_FORMAT:
        raise MobilityError("%s is not a map file this version can read" % stem)
    kind = MAP_TYPES.get(meta.get("kind"))
    if kind is None:
        raise MobilityError("unknown map kind %r in %s" % (meta.get("kind"), stem))
    with np.load(stem.with_name(stem.name + ".npz")) as data:
        arrays = {k: data[k] for k in data.files}
    common = {
        "grid": MapGrid(**meta["grid"]),
        "stretch_range": tuple(meta["stretch_range_m"]),
        "turn_range": tuple(meta["turn_range_rad"]),
        "samples": tuple(meta["samples"]),
        "settings": QualitySettings.from_dict(meta["settings"]),
    }
    return kind.from_files(arrays, meta, common), meta
