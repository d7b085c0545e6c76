"""Read an armature's source clip and analyse it: the one path every operation starts from.
Analysis is stored on the armature and its action; deform, steps and maps only read it."""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np

from ..core.analysis import AnalysisSettings, ClipAnalysis, analyze_clip, format_report
from ..core.bonemap import guess_bone_map, resolve_bone_map
from ..core.clip import forward_kinematics
from ..core.contacts import SIDE_NAMES
from ..core.controller import Controller
from ..core.errors import MobilityError
from ..core.phases import DEPARTING, LANDING, PHASE_LETTERS, SUPPORTING, TRANSITIONING
from . import compat, controls, keys, markers, results, rig
from .clipdigest import clip_digest

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SourceClip:
    """An armature's analysed source clip: the analysis, and the action and slot it read."""

    analysis: ClipAnalysis
    action: object  # bpy.types.Action, the user's clip (never one of our results)
    slot: object  # its ActionSlot (None for a legacy action on Blender 4.5)
    note: str = ""  # what the user should know about how the clip was read
    controls: object = None  # controls.ControlRig when the armature is a control rig


@dataclass(frozen=True)
class BuiltController:
    """A controller over an armature's source clip, with the action and slot it was read from."""

    controller: Controller
    action: object
    slot: object
    armature: object = None  # the armature object it was read from
    controls: object = None  # controls.ControlRig: results are keyed on the rig's controls


def source_action(obj):
    """(action, slot, note) of the user's clip: the one picked in the panel, else the assigned
    one; when that is one of our results, the source it was made from. `note` says when a slot
    had to be chosen for the user."""
    action, slot = obj.mobility.action, None
    if action is None:
        action, slot = compat.assigned_action(obj)
    if action is None:
        raise MobilityError(
            "'%s' has no action assigned; assign the step clip in the Action Editor or pick "
            "it in the Mobility panel (Analysis > Action)" % obj.name
        )
    source = results.source_of(action)
    if source is not action:
        slot, note = compat.slot_for(source, obj, action.get(results.SOURCE_SLOT, ""))
    elif slot is None:
        slot, note = compat.slot_for(source, obj)
    else:
        note = ""
    if not compat.fcurves(source, slot):
        raise MobilityError(
            "action '%s' has no keys for '%s' (check its slot in the Action Editor)"
            % (source.name, obj.name)
        )
    return source, slot, note


def resolve_object_bone_map(obj, pose: np.ndarray) -> dict:
    """The object's stored map completed by the guess; raises MobilityError naming the problems.
    ``pose``: world bone matrices (F, B, 4, 4) on the clip's frames."""
    return resolve_bone_map(rig.read_skeleton(obj), pose, obj.name, obj.mobility.bone_map.as_dict())


def guess_object_bone_map(obj) -> dict:
    return guess_bone_map(rig.read_skeleton(obj))


def settings_of(obj) -> AnalysisSettings:
    """The analysis settings the user set on the armature (Mobility panel > Analysis)."""
    m = obj.mobility
    return AnalysisSettings(
        contact_height=m.contact_height,
        contact_speed=m.contact_speed,
        root_motion=m.root_motion,
        controller="" if m.controller == "AUTO" else m.controller,
    )


def analyze_armature(
    obj,
    settings: AnalysisSettings | None = None,
    redetect: bool = False,
    stored_cycle: bool = False,
    cycle_frames: tuple[int, int] | None = None,
) -> SourceClip:
    """Read the armature's source clip and analyse it, changing nothing.

    Contacts come from the action's pose markers when there are any (the user's edit wins)
    and a manual frame range the user set is the cycle; ``redetect`` ignores both.
    ``stored_cycle`` takes the action's frame range as the cycle whoever set it, as every
    operation after Analyse does; ``cycle_frames`` (scene frames) takes that range instead.
    """
    rig.require_armature(obj)
    action, slot, note = source_action(obj)
    frames = rig.action_frames(action)
    control_rig = None
    if controls.is_control_rig(obj):  # read what the rig does: its deform skeleton
        user_map = obj.mobility.bone_map.as_dict()
        clip, bone_map, control_rig = controls.read_clip(obj, action, slot, frames, user_map)
        log.info("'%s' read as a %s", obj.name, control_rig.describe())
        told = list(control_rig.notes)
        if controls.stretchy_chains(obj, control_rig):
            told.append(
                "results keyed on the controls: " + controls.stretchy_note(obj, control_rig)
            )
        note = "; ".join(n for n in (note, *told) if n)
    else:
        clip = rig.read_clip(obj, action, slot, frames, keys.unkeyed_values(obj, action))
        bone_map = resolve_object_bone_map(obj, forward_kinematics(clip))
        rig.check_inheritance(obj, bone_map.values())
    if cycle_frames is not None:
        cycle_range = (cycle_frames[0] - int(frames[0]), cycle_frames[1] - int(frames[0]))
    elif redetect:
        cycle_range = None
    else:
        cycle_range = (markers.cycle_range if stored_cycle else markers.user_range)(action, frames)
    result = analyze_clip(
        clip,
        bone_map,
        settings or settings_of(obj),
        contact_intervals=None if redetect else markers.read_contacts(action, frames),
        cycle_range=cycle_range,
        bone_lengths={b.name: b.length for b in obj.data.bones},
    )
    log.info("analysed '%s' of '%s': %s", action.name, obj.name, result.cycle.kind)
    if note:
        log.warning(note)
    return SourceClip(result, action, slot, note, control_rig)


# The controllers of the last few clips, by a digest of what each is read from
# (``clipdigest``): a second Deform, Step to Target or map on the same clip, settings and bone
# map only deforms. Only numpy data is kept, never Blender data (an undo frees that).
_BUILT: OrderedDict[bytes, Controller] = OrderedDict()
BUILT_KEPT = 8


def build_controller(obj, kind: str = "", frames: tuple[int, int] | None = None) -> BuiltController:
    """The controller of the armature's source clip, read without changing anything: the one
    analysed, or the `kind` over `frames` (scene frames; a library entry's). Kept by a digest
    of the clip's keys, markers, rig and settings, and read again when any of them changes."""
    rig.require_armature(obj)
    action, slot, _ = source_action(obj)
    settings = settings_of(obj) if frames is None else replace(settings_of(obj), controller=kind)
    described = (settings, sorted(obj.mobility.bone_map.as_dict().items()), kind, frames)
    key = clip_digest(obj, action, slot, keys.unkeyed_values(obj, action), described)
    if key in _BUILT:
        _BUILT.move_to_end(key)
        return BuiltController(_BUILT[key], action, slot, obj)
    if frames is None:
        source = analyze_armature(obj, stored_cycle=True)
    else:
        source = analyze_armature(obj, settings, cycle_frames=frames)
    controller = Controller(source.analysis)
    if source.controls is None:  # a control rig's read is kept by ``controls`` itself
        _BUILT[key] = controller
        while len(_BUILT) > BUILT_KEPT:
            _BUILT.popitem(last=False)
    return BuiltController(controller, source.action, source.slot, obj, source.controls)


def forget_controllers() -> None:
    """Drop the kept controllers (a benchmark's cold start)."""
    _BUILT.clear()


def analyze_object(
    obj, report=None, redetect: bool = False, settings: AnalysisSettings | None = None
) -> ClipAnalysis:
    """Analyse the armature's source clip and store the result on the armature and the action.
    Everything is computed before anything is stored."""
    source = analyze_armature(obj, settings, redetect)
    rig.require_editable(source.action, "action")  # it gets the contact markers and range
    store_analysis(obj, source.action, source.analysis, redetect)
    if report is not None:
        if source.note:
            report({"WARNING"}, source.note)
        report({"INFO"}, format_report(source.analysis))
    return source.analysis


def store_analysis(obj, action, result: ClipAnalysis, redetect: bool = False) -> None:
    obj.mobility.bone_map.assign(result.bone_map)
    if not result.contacts_from_markers:
        markers.write_contacts(action, result.contacts.intervals, result.frames)
    chosen = result.cycle.start, result.cycle.end
    if redetect or markers.user_range(action, result.frames) != chosen:  # else the user's stays
        markers.write_range(action, result.frame(chosen[0]), result.frame(chosen[1]))

    a = obj.mobility.analysis
    s, c = result.summary, result.cycle
    a.valid = True
    a.clip_name = result.clip.name
    a.carrier = result.carrier
    a.carrier_bone = result.carrier_bone
    a.frame_start, a.frame_end = result.frame(0), result.frame(-1)
    a.fps = result.clip.fps
    a.path_length = s.path_length
    a.right, a.forward = s.displacement
    a.yaw_change = s.yaw_change
    a.kind = c.kind
    a.controllers.clear()
    for found in result.controllers:
        item = a.controllers.add()
        item.kind = found.kind
        item.frame_start, item.frame_end = result.frame(found.start), result.frame(found.end)
    a.cycle_start, a.cycle_end = result.frame(c.start), result.frame(c.end)
    a.foot_mismatch, a.joint_mismatch = c.foot_mismatch, c.joint_mismatch
    a.cycle_reason = c.reason
    a.contacts_from_markers = result.contacts_from_markers
    for side in SIDE_NAMES:
        found = result.contacts.intervals[side]
        setattr(
            a,
            "contacts_" + side,
            ", ".join("%d-%d" % (result.frame(x), result.frame(y)) for x, y in found),
        )
        codes = result.phases.codes[side][c.start : c.end + 1]
        setattr(a, "strip_" + side, "".join(PHASE_LETTERS[k] for k in codes))
        setattr(
            a,
            "phase_frames_" + side,
            [int(np.sum(codes == p)) for p in (TRANSITIONING, LANDING, SUPPORTING, DEPARTING)],
        )
    a.leg_length = result.leg_length
    a.contact_height = result.settings.contacts.enter_height
    a.contact_speed = result.settings.contacts.enter_speed
    a.in_place_speed = result.in_place_speed
    a.report = format_report(result)
