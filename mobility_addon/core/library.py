"""A controller library on disk: ``library.json``, the controllers a batch run found: one entry
per controller a clip holds (its cycle, start, stop or step), so a clip id can repeat.

Format 1 (JSON, UTF-8)::

    {"format": 1, "addon_version": "0.1.0",
     "controllers": [
       {"clip": "walks__accad_walk.blend--ACCAD_Walk",   # the clip id, its folder beside the file
        "source": "walks/accad_walk.blend",              # the input file, relative to the batch's
        "action": "ACCAD_Walk",                          #   folder; the action (null: the file's
        "kind": "CYCLE",                                 #   only clip); CYCLE, START, STOP, STEP
        "frames": [1, 34],                               # the controller's frames in the file
        "fps": 120.0, "leg_length_m": 0.93,
        "skeleton": {"bones": ["Hips", ...], "rest_lengths_m": [0.0, ...]},
        "valid_parameters": {"planar": "walks__accad_walk.blend--ACCAD_Walk/cycle/planar_valid.npz"}
       }
     ]}

``rest_lengths_m``: per bone, its rest head to its parent's rest head in world metres (0 for a
root), what every file format keeps (importers make up bone tails).
``valid_parameters`` maps a map kind to an ``.npz`` (path relative to ``library.json``) of the
map's dark-blue (fully valid) parameter sets: arrays ``stretch_m``, ``turn_rad`` and
``orientation_rad`` of equal length, one row per valid cell (planar, volume layers) or per valid
orientation of a cell's sweep (orientation map). These are the planners' action set.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .clip import ClipError
from .quality import VALID

LIBRARY_FORMAT = 1
PARAMETERS = ("stretch_m", "turn_rad", "orientation_rad")


@dataclass(frozen=True)
class Skeleton:
    """What makes controllers chainable: bone names and rest lengths (head to parent head, m)."""

    bones: tuple[str, ...]
    rest_lengths_m: tuple[float, ...]


@dataclass(frozen=True)
class LibraryEntry:
    clip: str
    source: str
    action: str | None
    kind: str
    frames: tuple[int, int]
    fps: float
    leg_length_m: float
    skeleton: Skeleton
    valid_parameters: dict[str, str] = field(default_factory=dict)  # map kind -> .npz path


@dataclass(frozen=True)
class Library:
    entries: tuple[LibraryEntry, ...]
    addon_version: str
    folder: Path = Path()  # where library.json is: parameter paths are relative to it

    def parameters(self, entry: LibraryEntry, kind: str) -> dict[str, np.ndarray]:
        """The dark-blue parameter sets of one of the entry's maps."""
        return load_parameters(self.folder / entry.valid_parameters[kind])


def valid_parameters(cmap) -> dict[str, np.ndarray]:
    """The dark-blue parameter sets of a planar, orientation or volume map."""
    if cmap.kind == "orientation":
        rows, cols, k = np.nonzero(cmap.sweep == VALID)
        stretch, turn = cmap.stretch[rows, cols], cmap.turn[rows, cols]
        orientation = cmap.orientations[k]
    else:
        cells = [(layer, layer.classes == VALID) for layer in cmap.layers]
        stretch = np.concatenate([layer.stretch[v] for layer, v in cells])
        turn = np.concatenate([layer.turn[v] for layer, v in cells])
        orientation = np.concatenate([np.full(v.sum(), layer.orientation) for layer, v in cells])
    return dict(
        zip(PARAMETERS, (np.asarray(a, dtype=np.float64) for a in (stretch, turn, orientation)))
    )


def save_parameters(path, params: dict[str, np.ndarray]) -> None:
    np.savez_compressed(path, **{k: params[k] for k in PARAMETERS})


def load_parameters(path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in PARAMETERS}


def save_library(path, entries, addon_version: str) -> None:
    data = {
        "format": LIBRARY_FORMAT,
        "addon_version": addon_version,
        "controllers": [asdict(e) for e in entries],
    }
    Path(path).write_text(json.dumps(data, indent=1, allow_nan=False), encoding="utf-8")


def load_library(path) -> Library:
    path = Path(path)
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("format") != LIBRARY_FORMAT:
        raise ClipError("%s is not a library file this version can read" % path)
    entries = []
    for e in data["controllers"]:
        sk = e.pop("skeleton")
        entries.append(
            LibraryEntry(
                **{**e, "frames": tuple(e["frames"])},
                skeleton=Skeleton(tuple(sk["bones"]), tuple(sk["rest_lengths_m"])),
            )
        )
    return Library(tuple(entries), data["addon_version"], path.parent)
