"""A controller library: which controllers chain (skeletons, support at their ends) and the
library on disk, ``library.json``: one entry per controller a clip holds (its cycle, start, stop
or step), so a clip id can repeat. A batch run writes one; the scene's library exports one.

Format 2 (JSON, UTF-8; format 1 is the same without ``object`` and ``ends``, and still loads)::

    {"format": 2, "addon_version": "0.1.0",
     "controllers": [
       {"clip": "walks__accad_walk.blend--ACCAD_Walk",   # the clip id, its folder beside the file
        "source": "walks/accad_walk.blend",              # the input file, relative to the batch's
        "action": "ACCAD_Walk",                          #   folder; the action (null: the file's
        "kind": "CYCLE",                                 #   only clip); CYCLE, START, STOP, STEP
        "frames": [1, 34],                               # the controller's frames in the file
        "fps": 120.0, "leg_length_m": 0.93,
        "skeleton": {"bones": ["Hips", ...], "rest_lengths_m": [0.0, ...]},
        "valid_parameters": {
            "planar": "walks__accad_walk.blend--ACCAD_Walk/cycle/planar_valid.npz"},
        "object": "ACCAD_Walk",                          # the armature in its .blend (or null)
        "ends": ["r", "r"]                               # support at its first and last frame
       }
     ]}

``rest_lengths_m``: per bone, its rest head to its parent's rest head in world metres (0 for a
root), what every file format keeps (importers make up bone tails).
``valid_parameters`` maps a map kind to an ``.npz`` (path relative to ``library.json``) of the
map's dark-blue (fully valid) parameter sets: arrays ``stretch_m``, ``turn_rad`` and
``orientation_rad`` of equal length, one row per valid cell (planar, volume layers) or per valid
orientation of a cell's sweep (orientation map), or per valid sample of the step planner's
grid over the controller's limits (``steps``). These are the planners' action set.

Which controller can follow which comes from the support at its ends (``ends``): ``REST`` (both
feet planted, standing: a start step's first frame, a stop step's last, both ends of a step from
rest) or the foot that touches down there (``l``, ``r``: a gait cycle's ends, a start step's
last frame, a stop step's first). A controller follows another when its first support is the
other's last, so start -> cycle -> stop, a stop step ends a walk and a start step begins one,
and the feet alternate across every join.

Parity is not enough: a forward walk and a walk back both touch down on the left foot, but the
forward walk's foot lands ahead of the hips and the walk back's behind them, so the plant carried
across their join is out of the leg's reach and the ball slides by decimetres. So every ordered
pair of a library's controllers is also baked once, undeformed (``stream.join_slide``: the
streamer's ``F G^-1`` carry, eased join and leg solve), and a controller may not follow another
when a planted ball slides more than ``JOIN_SLIDE`` (scaled by the leg length) across their join.
The pairs are measured from the clips when a planner needs them (a scene library keeps them with
the .blend), so ``library.json`` does not store them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import MobilityError
from .quality import VALID

LIBRARY_FORMAT = 2
READABLE_FORMATS = (1, 2)
PARAMETERS = ("stretch_m", "turn_rad", "orientation_rad")
REST = "REST"
REST_LENGTH_TOLERANCE = 0.01  # chainable skeletons: rest lengths within 1 %
# m for a 0.9 m leg: the most a planted ball may slide across an undeformed join, half the 1 cm
# the feet hold within across a plan's joins (the steps' deformations take the other half)
JOIN_SLIDE = 0.005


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
    object: str | None = None  # the armature object in its file (format 2)
    ends: tuple[str, str] | None = None  # support at the first and last frame (format 2)


@dataclass(frozen=True)
class Library:
    entries: tuple[LibraryEntry, ...]
    addon_version: str
    folder: Path = Path()  # where library.json is: parameter paths are relative to it

    def parameters(self, entry: LibraryEntry, kind: str) -> dict[str, np.ndarray]:
        """The dark-blue parameter sets of one of the entry's maps."""
        return load_parameters(self.folder / entry.valid_parameters[kind])


def skeleton_mismatch(skeleton: Skeleton, other: Skeleton) -> str:
    """Why controllers of `other` cannot be chained with `skeleton`'s ("" when they can): the
    same bones in the same order, rest lengths within 1 %."""
    if skeleton.bones != other.bones:
        missing = [b for b in skeleton.bones if b not in other.bones]
        extra = [b for b in other.bones if b not in skeleton.bones]
        if not missing and not extra:
            return "its bones are the same but in another order"
        parts = []
        if missing:
            parts.append("lacks %s" % ", ".join(missing[:4]) + (" ..." if len(missing) > 4 else ""))
        if extra:
            parts.append("has %s" % ", ".join(extra[:4]) + (" ..." if len(extra) > 4 else ""))
        return "its skeleton %s" % " and ".join(parts)
    ours, theirs = np.array(skeleton.rest_lengths_m), np.array(other.rest_lengths_m)
    rel = np.abs(theirs - ours) / np.maximum(ours, 1e-9)
    rel[np.maximum(ours, theirs) < 1e-6] = 0.0  # roots and bones at their parent's head
    worst = int(np.argmax(rel)) if len(rel) else 0
    if len(rel) and rel[worst] > REST_LENGTH_TOLERANCE:
        return "bone '%s' is %.3f m long at rest, not %.3f m (more than %.0f %% apart)" % (
            skeleton.bones[worst],
            theirs[worst],
            ours[worst],
            100 * REST_LENGTH_TOLERANCE,
        )
    return ""


def support_ends(kind: str, contacts, start: int, end: int) -> tuple[str, str]:
    """(first, last) support of a controller of `kind` over frames start..end of a take whose
    contacts (``FootContacts``, frame indices of the take) are given: REST at an end at rest,
    else the foot whose touch-down is nearest that end."""

    def landing(frame: int) -> str:
        starts = [
            (abs(a - frame), side) for side, found in contacts.intervals.items() for a, _ in found
        ]
        return min(starts)[1] if starts else REST

    first, last = kind_ends(kind)
    return first or landing(start), last or landing(end)


def kind_ends(kind: str) -> tuple[str | None, str | None]:
    """The support at the ends of a controller of `kind` as far as its kind tells: REST at an
    end at rest, None (a foot, unknown which) at a walking end."""
    return (
        REST if kind in ("START", "STEP") else None,
        REST if kind in ("STOP", "STEP") else None,
    )


def follows(last: str | None, first: str | None) -> bool:
    """Whether a controller whose first support is `first` can follow one ending on `last`
    (None: unknown, as for a format-1 entry, follows and is followed by anything)."""
    return last is None or first is None or last == first


def join_refused(slide: float, size_factor: float) -> bool:
    """Whether a join whose planted ball slides `slide` m (``stream.join_slide``) is refused, for
    a character `size_factor` times a 0.9 m leg."""
    return slide > JOIN_SLIDE * size_factor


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
    if data.get("format") not in READABLE_FORMATS:
        raise MobilityError("%s is not a library file this version can read" % path)
    entries = []
    for e in data["controllers"]:
        sk = e.pop("skeleton")
        ends = e.pop("ends", None)
        entries.append(
            LibraryEntry(
                **{**e, "frames": tuple(e["frames"])},
                skeleton=Skeleton(tuple(sk["bones"]), tuple(sk["rest_lengths_m"])),
                ends=tuple(ends) if ends is not None else None,
            )
        )
    return Library(tuple(entries), data["addon_version"], path.parent)
