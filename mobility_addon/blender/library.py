"""The scene's controller library: controllers (an armature's clip and controller kind, with its
dark-blue parameter sets) of one skeleton, which the planner chains and bakes onto one armature,
each after the controllers whose join holds its planted foot (``core.library.join_refused``, the
joins measured once per pair and kept on the library). Entries are added from an analysed
armature, removed, exported to ``library.json`` (+ ``.npz``) in core/library.py's format and
imported from it."""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..core import library
from ..core.cycles import KIND_NAMES
from ..core.errors import MobilityError
from ..core.planner import StepSet
from ..core.size import REFERENCE_LEG
from ..core.stepsets import single_cycle_parameters, step_set
from ..core.stream import StreamingController, join_slide
from ..core.version import addon_version
from ..core.words import count
from .analysis import BuiltController, build_controller, source_action

log = logging.getLogger(__name__)
STEPS_MAP = "steps"  # the step planner's grid over the controller's limits (plan.step_set)
MAP_PREFERENCE = (STEPS_MAP, "volume", "orientation", "planar")  # what an import takes
JOINS = "join_slides"  # on an entry: JSON, the entries after it -> the slide of their join (m)


def skeleton_of(obj) -> library.Skeleton:
    """Bone names and rest lengths: head to the parent's head in world metres (0 for a root),
    what every format keeps (an importer makes up the tails)."""
    mw = obj.matrix_world
    return library.Skeleton(
        tuple(b.name for b in obj.data.bones),
        tuple(
            float((mw @ b.head_local - mw @ b.parent.head_local).length) if b.parent else 0.0
            for b in obj.data.bones
        ),
    )


def entry_label(lib, entry) -> str:
    """'ACCAD_Walk cycle': the clip and the controller kind, with the support at its ends when
    the library has that clip's kind on the other foot too ('ACCAD_Walk cycle, l to l')."""
    label = "%s %s" % (entry.action.name if entry.action else "?", KIND_NAMES[entry.kind])
    if any(e.name == label for e in lib.entries if e != entry):
        label += ", %s to %s" % (entry.first_support, entry.last_support)
    return label


def entry_skeleton(entry) -> library.Skeleton:
    return library.Skeleton(tuple(entry["bones"]), tuple(entry["rest_lengths_m"]))


def entry_parameters(entry) -> np.ndarray:
    """(S, 3) the entry's dark-blue parameter sets (single-cycle deformation's)."""
    return np.array(entry["dark_blue"], dtype=float).reshape(-1, 3)


def entry_ends(entry) -> tuple[str | None, str | None]:
    return entry.first_support or None, entry.last_support or None


def _find(lib, action, kind: str, ends: tuple[str, str]):
    """The library's entry for that clip's controller of `kind` with that support at its ends
    (the same clip's cycle from the other foot is another controller)."""
    return next(
        (
            e
            for e in lib.entries
            if e.action == action and e.kind == kind and (e.first_support, e.last_support) == ends
        ),
        None,
    )


def _check_skeleton(lib, obj, skeleton: library.Skeleton, skip=None) -> None:
    """MobilityError when `skeleton` cannot join the library's controllers (they share one)."""
    other = next((e for e in lib.entries if e != skip), None)
    why = other is not None and library.skeleton_mismatch(entry_skeleton(other), skeleton)
    if why:
        raise MobilityError(
            "'%s' cannot be chained with the library's controllers (of '%s'): %s; a library "
            "holds controllers of one skeleton"
            % (obj.name, other.armature.name if other.armature else other.name, why)
        )


def _fill(lib, entry, record: library.LibraryEntry, armature, action, params: np.ndarray) -> None:
    """Store a controller (as a library.json record has it) on a scene library entry."""
    entry.armature, entry.action, entry.kind = armature, action, record.kind
    entry.frame_start, entry.frame_end = record.frames
    first, last = record.ends or library.kind_ends(record.kind)
    entry.first_support, entry.last_support = first or "", last or ""
    entry.fps, entry.leg_length = record.fps, record.leg_length_m
    entry["bones"] = list(record.skeleton.bones)
    entry["rest_lengths_m"] = list(record.skeleton.rest_lengths_m)
    entry["dark_blue"] = np.asarray(params, dtype=float).ravel().tolist()
    entry.step_count = len(params)
    entry.name = entry_label(lib, entry)


def add_entry(scene, obj, report=None):
    """Add the armature's analysed controller (its dark-blue steps computed now), or update its
    entry when the library has it already. Nothing changes when it is refused."""
    if not obj.mobility.analysis.valid:
        raise MobilityError("'%s' is not analysed yet: press Analyse Clip first" % obj.name)
    lib = scene.mobility_library
    built = build_controller(obj)
    a = built.controller.analysis
    kind = a.cycle.kind
    ends = library.support_ends(kind, a.contacts, a.cycle.start, a.cycle.end)
    existing = _find(lib, built.action, kind, ends)
    skeleton = skeleton_of(obj)
    _check_skeleton(lib, obj, skeleton, skip=existing)
    steps = step_set(built.controller)
    if not len(steps.params):
        raise MobilityError(
            "'%s' %s has no fully valid (dark-blue) deformation to plan with"
            % (built.action.name, KIND_NAMES[kind])
        )
    record = library.LibraryEntry(
        clip=built.action.name,
        source="",
        action=built.action.name,
        kind=kind,
        frames=(a.frame(a.cycle.start), a.frame(a.cycle.end)),
        fps=a.clip.fps,
        leg_length_m=a.leg_length,
        skeleton=skeleton,
        ends=ends,
    )
    entry = existing or lib.entries.add()
    _fill(lib, entry, record, obj, built.action, single_cycle_parameters(steps, built.controller))
    _forget_joins(lib, entry.name)
    lib.active_index = list(lib.entries).index(entry)
    message = "%s '%s': %s, %s to %s" % (
        "Updated" if existing else "Added",
        entry.name,
        count(entry.step_count, "dark-blue step"),
        entry.first_support,
        entry.last_support,
    )
    log.info(message)
    if report is not None:
        report({"INFO"}, message)
    return entry


def measured_joins(entry) -> dict[str, float]:
    """The entries measured after `entry` (by name), each with how far a planted ball slides
    across their join (m, ``measure_joins``)."""
    return json.loads(entry.get(JOINS, "{}"))


def _forget_joins(lib, name: str) -> None:
    """Drop the measured joins to and from entry `name` (its clip or frames may have changed)."""
    for entry in lib.entries:
        if entry.name == name:
            entry.pop(JOINS, None)
        elif name in measured_joins(entry):
            entry[JOINS] = json.dumps({k: v for k, v in measured_joins(entry).items() if k != name})


def measure_joins(lib, built) -> None:
    """How far a planted ball slides across the join (m, ``stream.join_slide``) of every
    ordered pair of entries the support at their ends allows, kept on the entries (saved with
    the .blend) and measured once per pair (adding an entry again measures its joins anew);
    `built`: the entries' controllers."""
    streamer = None
    for i, a in enumerate(lib.entries):
        known = measured_joins(a)
        missing = [
            (j, b.name) for j, b in enumerate(lib.entries)
            if b.name not in known and library.follows(entry_ends(a)[1], entry_ends(b)[0])
        ]  # fmt: skip
        if not missing:
            continue
        if streamer is None:
            controllers = [x.controller for x in built]
            streamer = StreamingController(controllers[0], followers=controllers[1:])
        for j, name in missing:
            known[name] = join_slide(streamer, i, j)
        a[JOINS] = json.dumps(known)


def refused_after(lib, entry) -> dict[str, float]:
    """The entries that may not follow `entry`, each with the slide of its planted ball across
    their join (m), as far as the library has measured its joins (``measure_joins``)."""
    size_factor = entry.leg_length / REFERENCE_LEG
    names = {e.name for e in lib.entries}
    return {
        name: slide
        for name, slide in measured_joins(entry).items()
        if name in names and library.join_refused(slide, size_factor)
    }


def remove_entry(scene, index: int, report=None) -> None:
    lib = scene.mobility_library
    if not 0 <= index < len(lib.entries):
        raise MobilityError("the library has no controller %d to remove" % index)
    name = lib.entries[index].name
    _forget_joins(lib, name)
    lib.entries.remove(index)
    lib.active_index = min(index, len(lib.entries) - 1)
    if report is not None:
        report({"INFO"}, "Removed '%s' from the library" % name)


@dataclass(frozen=True)
class LibrarySteps:
    """The library's controllers as the planner and the streamer take them."""

    built: tuple[BuiltController, ...]
    sets: tuple[StepSet, ...]  # one per entry, in the same order


def library_steps(scene, obj) -> LibrarySteps:
    """The library's controllers for planning on armature `obj`: refused with the reason when
    the armature's skeleton does not match theirs or an entry's clip is gone."""
    lib = scene.mobility_library
    _check_skeleton(lib, obj, skeleton_of(obj))
    built = []
    for entry in lib.entries:
        if entry.armature is None or entry.action is None:
            raise MobilityError(
                "library controller '%s' has lost its armature or clip; remove it" % entry.name
            )
        action, _, _ = source_action(entry.armature)
        if action != entry.action:
            raise MobilityError(
                "library controller '%s' is of clip '%s', but '%s' now plays '%s'; assign the "
                "clip again or add the controller anew"
                % (entry.name, entry.action.name, entry.armature.name, action.name)
            )
        built.append(
            build_controller(entry.armature, entry.kind, (entry.frame_start, entry.frame_end))
        )
    measure_joins(lib, built)
    sets = [
        step_set(b.controller, dark_blue=entry_parameters(entry), name=entry.name,
                 ends=entry_ends(entry), refused=frozenset(refused_after(lib, entry)))
        for entry, b in zip(lib.entries, built)
    ]  # fmt: skip
    return LibrarySteps(tuple(built), tuple(sets))


def _file_stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "controller"


def library_entries(scene) -> list[library.LibraryEntry]:
    """The scene's library as library.json entries (the parameter files named by the entry)."""
    source = Path(bpy.data.filepath).name if bpy.data.filepath else ""
    out, stems = [], set()
    for entry in scene.mobility_library.entries:
        stem = _file_stem(entry.name)
        while stem in stems:
            stem += "_"
        stems.add(stem)
        out.append(
            library.LibraryEntry(
                clip=entry.action.name,
                source=source,
                action=entry.action.name,
                kind=entry.kind,
                frames=(entry.frame_start, entry.frame_end),
                fps=entry.fps,
                leg_length_m=entry.leg_length,
                skeleton=entry_skeleton(entry),
                valid_parameters={STEPS_MAP: "%s/%s_valid.npz" % (stem, STEPS_MAP)},
                object=entry.armature.name if entry.armature else None,
                ends=(entry.first_support, entry.last_support),
            )
        )
    return out


def export_library(scene, path, report=None) -> Path:
    """library.json at `path` and, beside it, one folder per controller with its .npz."""
    path = Path(path)
    lib = scene.mobility_library
    if not len(lib.entries):
        raise MobilityError("the library is empty: add controllers first (Library > Add)")
    for entry in lib.entries:
        if entry.armature is None or entry.action is None:
            raise MobilityError(
                "library controller '%s' has lost its %s (deleted); remove it (Library > -) or "
                "add its clip again, then export"
                % (entry.name, "clip" if entry.action is None else "armature")
            )
    entries = library_entries(scene)
    for entry, record in zip(lib.entries, entries):
        npz = path.parent / record.valid_parameters[STEPS_MAP]
        npz.parent.mkdir(parents=True, exist_ok=True)
        params = entry_parameters(entry)
        library.save_parameters(npz, dict(zip(library.PARAMETERS, params.T)))
    library.save_library(path, entries, addon_version())
    if report is not None:
        report({"INFO"}, "Exported %s to %s" % (count(len(entries), "controller"), path))
    return path


def _armature_for(record: library.LibraryEntry):
    """The armature of the open file a library.json entry is about: its object by name, else
    the armature whose source clip is the entry's action."""
    obj = bpy.data.objects.get(record.object or "")
    if obj is not None and obj.type == "ARMATURE":
        return obj
    for obj in bpy.data.objects:
        if obj.type != "ARMATURE":
            continue
        try:
            action, _, _ = source_action(obj)
        except MobilityError:
            continue
        if action.name == (record.action or record.clip):
            return obj
    return None


def import_library(scene, path, report=None) -> int:
    """Replace the scene's library with the one in `path`: each entry's armature and clip are
    found in the open file (by name). Nothing changes when an entry cannot be resolved."""
    lib_file = library.load_library(path)
    resolved, thinned = [], []
    for record in lib_file.entries:
        obj = _armature_for(record)
        action = bpy.data.actions.get(record.action or record.clip)
        if obj is None or action is None:
            raise MobilityError(
                "library controller %s %s: no armature with its clip '%s' in this file; "
                "append or import the clip first"
                % (record.clip, KIND_NAMES.get(record.kind, record.kind), record.action)
            )
        kind = next((k for k in MAP_PREFERENCE if k in record.valid_parameters), None)
        if kind is None:
            raise MobilityError(
                "library controller %s %s has no dark-blue parameter sets"
                % (record.clip, record.kind)
            )
        params = lib_file.parameters(record, kind)
        rows = len(params[library.PARAMETERS[0]])
        if rows > library.MAX_ROWS:
            thinned.append("%s %s: %d" % (record.clip, KIND_NAMES[record.kind], rows))
            params = library.thinned(params)
        resolved.append((record, obj, action, np.stack([params[k] for k in library.PARAMETERS], 1)))
    for record, *_ in resolved:
        why = library.skeleton_mismatch(resolved[0][0].skeleton, record.skeleton)
        if why:
            raise MobilityError("library controller %s cannot be chained: %s" % (record.clip, why))
    lib = scene.mobility_library
    lib.entries.clear()
    for record, obj, action, params in resolved:
        _fill(lib, lib.entries.add(), record, obj, action, params)
    lib.active_index = 0
    message = "Imported %s from %s" % (count(len(resolved), "controller"), path)
    if thinned:  # the planner's time grows with the rows
        message += "; dark-blue rows thinned evenly to %d a controller (%s rows)" % (
            library.MAX_ROWS,
            ", ".join(thinned),
        )
    log.info(message)
    if report is not None:
        report({"WARNING" if thinned else "INFO"}, message)
    return len(resolved)
