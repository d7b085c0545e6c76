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
import math
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .deform import ParameterLimits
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
KINDS = ("CYCLE", "START", "STOP", "STEP")
SUPPORTS = (REST, "l", "r")
MAP_KINDS = ("steps", "volume", "orientation", "planar")
# Bounds on what a library file may hold, so that a bad or hostile file is refused before it
# costs anything: the planner's time grows with a controller's rows (100,000: 5 s a plan), and
# a controller's own step grid has 13 x 19 x 7 = 1,729 samples at most.
MAX_ROWS = 10_000  # dark-blue rows kept per controller (more are thinned evenly)
MAX_FILE_BYTES = 64 << 20  # library.json
MAX_PARAMETER_BYTES = 256 << 20  # one .npz, unpacked
MAX_FRAME = 1_048_574  # Blender's last frame
MAX_BONES = 10_000
MAX_LEG = 10_000.0  # m
MAX_FPS = 10_000.0
STRETCH_LEGS = 10.0  # |stretch| at most this many leg lengths (a cycle's path is 1-4)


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
    path: Path = Path("library.json")  # the file, for messages

    def parameters(self, entry: LibraryEntry, kind: str) -> dict[str, np.ndarray]:
        """The dark-blue parameter sets of one of the entry's maps, checked: a regular file
        inside the library's folder (no symlink), bounded, holding finite parameters within
        a controller's limits (MobilityError naming the file, the entry and the map)."""
        where = "%s: controller '%s', 'valid_parameters' %s" % (self.path, entry.clip, kind)
        path = _inside(self.folder, entry.valid_parameters[kind], where)
        if not path.is_file():
            raise MobilityError("%s: %s is missing or not a regular file" % (where, path))
        try:
            with zipfile.ZipFile(path) as z:
                size = sum(i.file_size for i in z.infolist())
            if size > MAX_PARAMETER_BYTES:
                raise MobilityError(
                    "%s: %s unpacks to %d MB, more than the %d MB a controller's parameter "
                    "sets may take" % (where, path.name, size >> 20, MAX_PARAMETER_BYTES >> 20)
                )
            params = load_parameters(path)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise MobilityError(
                "%s: %s is not a parameter file (.npz with %s): %s"
                % (where, path.name, ", ".join(PARAMETERS), " ".join(str(exc).split()))
            ) from None
        _check_parameters(params, entry.leg_length_m, where)
        return params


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
    stretch, turn, orientation = (params[k] for k in PARAMETERS)
    np.savez_compressed(path, stretch_m=stretch, turn_rad=turn, orientation_rad=orientation)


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
    """The library in `path`, the whole file checked before anything is made of it: every
    entry's fields, types and numbers, and every parameter path inside the file's folder. A
    bad file is one MobilityError naming the file, the entry and the field."""
    path = Path(path)
    data = _read_json(path)
    if not isinstance(data, dict):
        raise MobilityError(
            "%s is not a library file: it holds a JSON %s, not an object with 'format' and "
            "'controllers'" % (path, _json_type(data))
        )
    fmt = data.get("format")
    if not _is_int(fmt) or fmt not in READABLE_FORMATS:
        raise MobilityError(
            "%s is not a library file this version can read ('format' is %s; it reads %s)"
            % (path, _shown(fmt), " and ".join(map(str, READABLE_FORMATS)))
        )
    version = data.get("addon_version", "")
    if not isinstance(version, str):
        raise MobilityError("%s: 'addon_version' must be text (got %s)" % (path, _shown(version)))
    controllers = data.get("controllers")
    if not isinstance(controllers, list) or not controllers:
        raise MobilityError(
            "%s: 'controllers' must be a non-empty list of entries (got %s)"
            % (path, _shown(controllers))
        )
    folder = path.parent
    entries = tuple(_entry(e, k + 1, path, folder) for k, e in enumerate(controllers))
    return Library(entries, version, folder, path)


_REQUIRED = ("clip", "source", "action", "kind", "frames", "fps", "leg_length_m", "skeleton")
_OPTIONAL = ("valid_parameters", "object", "ends")


def _entry(e, number: int, path: Path, folder: Path) -> LibraryEntry:
    """One checked entry of a library file (see load_library)."""
    named = isinstance(e, dict) and isinstance(e.get("clip"), str)
    where = "%s: controller %d%s" % (path, number, " ('%s')" % e["clip"] if named else "")
    if not isinstance(e, dict):
        raise MobilityError("%s is a JSON %s, not an object" % (where, _json_type(e)))

    def bad(name: str, wants: str):
        raise MobilityError(
            "%s, '%s': %s (got %s)" % (where, name, wants, _shown(e.get(name, "nothing")))
        )

    unknown = sorted(set(e) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise MobilityError(
            "%s: '%s' is not a field of a library entry (they are %s)"
            % (where, unknown[0], ", ".join(_REQUIRED + _OPTIONAL))
        )
    for name in _REQUIRED:
        if name not in e:
            raise MobilityError("%s lacks '%s'" % (where, name))
    for name in ("clip", "source"):
        if not isinstance(e[name], str) or (name == "clip" and not e[name]):
            bad(name, "wants text")
    for name in ("action", "object"):
        if e.get(name) is not None and not (isinstance(e[name], str) and e[name]):
            bad(name, "wants a name or null")
    if e["kind"] not in KINDS:
        bad("kind", "wants one of %s" % ", ".join(KINDS))
    frames = e["frames"]
    if not (
        isinstance(frames, list)
        and len(frames) == 2
        and all(_is_int(f) and abs(f) <= MAX_FRAME for f in frames)
        and frames[0] < frames[1]
    ):
        bad("frames", "wants [first, last]: two whole frame numbers, the first before the last")
    if not _number_in(e["fps"], 0.0, MAX_FPS):
        bad("fps", "wants frames per second, a number above 0 and at most %g" % MAX_FPS)
    if not _number_in(e["leg_length_m"], 0.0, MAX_LEG):
        bad("leg_length_m", "wants the leg's length in metres, above 0 and at most %g" % MAX_LEG)
    skeleton = _skeleton(e["skeleton"], where)
    maps = e.get("valid_parameters", {})
    if not isinstance(maps, dict) or not all(
        k in MAP_KINDS and isinstance(v, str) for k, v in maps.items()
    ):
        bad("valid_parameters", "wants {map kind: .npz path}, kinds %s" % ", ".join(MAP_KINDS))
    for kind, rel in maps.items():
        _inside(folder, rel, "%s, 'valid_parameters' %s" % (where, kind))
    ends = e.get("ends")
    if ends is not None and not (
        isinstance(ends, list) and len(ends) == 2 and all(x in SUPPORTS for x in ends)
    ):
        bad("ends", "wants null or the support at the first and last frame, each of %s"
            % ", ".join(SUPPORTS))  # fmt: skip
    return LibraryEntry(
        clip=e["clip"],
        source=e["source"],
        action=e["action"],
        kind=e["kind"],
        frames=(int(frames[0]), int(frames[1])),
        fps=float(e["fps"]),
        leg_length_m=float(e["leg_length_m"]),
        skeleton=skeleton,
        valid_parameters=dict(maps),
        object=e.get("object"),
        ends=tuple(ends) if ends is not None else None,
    )


def _skeleton(sk, where: str) -> Skeleton:
    if not isinstance(sk, dict) or sorted(sk) != ["bones", "rest_lengths_m"]:
        raise MobilityError(
            "%s, 'skeleton': wants {'bones': [names], 'rest_lengths_m': [metres]} (got %s)"
            % (where, _shown(sk))
        )
    bones, lengths = sk["bones"], sk["rest_lengths_m"]
    if not (
        isinstance(bones, list)
        and 0 < len(bones) <= MAX_BONES
        and all(isinstance(b, str) and b for b in bones)
        and len(set(bones)) == len(bones)
    ):
        raise MobilityError(
            "%s, 'skeleton' 'bones': wants 1 to %d different bone names (got %s)"
            % (where, MAX_BONES, _shown(bones))
        )
    if not (
        isinstance(lengths, list)
        and len(lengths) == len(bones)
        and all(_number_in(x, 0.0, MAX_LEG, low_ok=True) for x in lengths)
    ):
        raise MobilityError(
            "%s, 'skeleton' 'rest_lengths_m': wants one length per bone (%d), each a number "
            "from 0 to %g m (got %s)" % (where, len(bones), MAX_LEG, _shown(lengths))
        )
    return Skeleton(tuple(bones), tuple(float(x) for x in lengths))


def _check_parameters(params: dict[str, np.ndarray], leg: float, where: str) -> None:
    """MobilityError unless the arrays are equal-length 1-D numbers, finite and within a
    controller's limits (stretch within STRETCH_LEGS leg lengths), with at least one row."""
    arrays = [params[k] for k in PARAMETERS]
    if (
        not all(a.ndim == 1 and a.dtype.kind in "fiu" for a in arrays)
        or len({len(a) for a in arrays}) != 1
    ):
        raise MobilityError(
            "%s: %s must be 1-D number arrays of one length (got shapes %s)"
            % (where, ", ".join(PARAMETERS), ", ".join(str(a.shape) for a in arrays))
        )
    if not len(arrays[0]):
        raise MobilityError("%s: no dark-blue parameter sets (0 rows)" % where)
    limits = ParameterLimits()
    for name, values, most, unit in (
        ("stretch_m", arrays[0], STRETCH_LEGS * leg, "m"),
        ("turn_rad", arrays[1], limits.turn, "rad"),
        ("orientation_rad", arrays[2], limits.orientation, "rad"),
    ):
        finite = np.isfinite(values)
        if not finite.all():
            raise MobilityError(
                "%s: %s holds %d values that are not finite numbers (row %d)"
                % (where, name, int((~finite).sum()), int(np.argmin(finite)))
            )
        worst = int(np.argmax(np.abs(values)))
        if abs(values[worst]) > most * (1 + 1e-6):
            raise MobilityError(
                "%s: %s %.4g %s (row %d) is beyond a controller's %.4g %s"
                % (where, name, values[worst], unit, worst, most, unit)
            )


def thinned(params: dict[str, np.ndarray], most: int = MAX_ROWS) -> dict[str, np.ndarray]:
    """At most `most` rows of parameter sets, evenly spaced over the file's order (the planner's
    time grows with the rows)."""
    rows = len(params[PARAMETERS[0]])
    if rows <= most:
        return params
    keep = np.linspace(0, rows - 1, most).round().astype(int)
    return {k: v[keep] for k, v in params.items()}


def _inside(folder: Path, rel: str, where: str) -> Path:
    """`folder / rel` when it stays inside `folder` through no symlink, else MobilityError."""
    path = folder / rel
    if not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise MobilityError(
            "%s: '%s' is not a path inside the library's folder %s" % (where, rel, folder)
        )
    for part in (path, *path.parents):
        if part == folder:
            break
        if part.is_symlink():
            raise MobilityError(
                "%s: '%s' goes through a symbolic link; a library reads only files inside its "
                "own folder" % (where, rel)
            )
    return path


def _read_json(path: Path):
    if not path.is_file():
        raise MobilityError(
            "%s: %s" % (path, "a folder, not a library.json" if path.is_dir() else
                        "no such file" if not path.exists() else "not a regular file")
        )  # fmt: skip
    if path.stat().st_size > MAX_FILE_BYTES:
        raise MobilityError(
            "%s is %d MB, more than a library.json may be (%d MB)"
            % (path, path.stat().st_size >> 20, MAX_FILE_BYTES >> 20)
        )
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise MobilityError(
            "%s is not a library.json: it is not UTF-8 text (a .blend or another binary file?)"
            % path
        ) from None
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise MobilityError("%s is not valid JSON: %s" % (path, exc)) from None


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _number_in(x, low: float, high: float, low_ok: bool = False) -> bool:
    """A finite JSON number in (low, high] (or [low, high] with `low_ok`)."""
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
        return False
    return (low <= x if low_ok else low < x) and x <= high


def _json_type(x) -> str:
    return {list: "list", dict: "object", str: "string", bool: "true/false"}.get(
        type(x), "null" if x is None else "number"
    )


def _shown(x) -> str:
    """A value for a message, at most 60 characters."""
    text = json.dumps(x) if not isinstance(x, float) or math.isfinite(x) else repr(x)
    return text if len(text) <= 60 else text[:57] + "..."
