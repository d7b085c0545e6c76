"""Analyse the clip of an armature object and store the result on it and its action."""

from __future__ import annotations

import numpy as np

from ..core.analysis import AnalysisSettings, ClipAnalysis, analyze_clip, format_report
from ..core.bonemap import guess_bone_map, resolve_bone_map
from ..core.contacts import SIDE_NAMES
from ..core.phases import DEPARTING, LANDING, PHASE_LETTERS, SUPPORTING, TRANSITIONING
from . import markers, rig


def resolve_object_bone_map(obj) -> dict:
    """The object's stored map completed by the guess; raises ClipError naming missing roles."""
    sk = rig.read_skeleton(obj)
    return resolve_bone_map(
        sk, np.array(obj.matrix_world), obj.name, obj.mobility.bone_map.as_dict()
    )


def guess_object_bone_map(obj) -> dict:
    return guess_bone_map(rig.read_skeleton(obj))


def analyze_object(
    obj, report=None, redetect: bool = False, settings: AnalysisSettings | None = None
) -> ClipAnalysis:
    """Analyse the armature's action. Everything is computed before anything is stored.

    Contacts come from the action's pose markers when there are any (the user's edit wins)
    and a manual frame range the user set is the cycle; ``redetect`` ignores both.
    """
    rig.require_armature(obj)
    action, _ = rig.require_action(obj)
    bone_map = resolve_object_bone_map(obj)
    rig.check_inheritance(obj, bone_map.values())
    clip = rig.read_clip(obj)
    lengths = {b.name: b.length for b in obj.data.bones}
    result = analyze_clip(
        clip,
        bone_map,
        settings or AnalysisSettings(),
        contact_intervals=None if redetect else markers.read_contacts(action, clip.frames),
        cycle_range=None if redetect else markers.user_range(action, clip.frames),
        bone_lengths=lengths,
    )
    store_analysis(obj, action, result)
    if report is not None:
        report({"INFO"}, format_report(result))
    return result


def store_analysis(obj, action, result: ClipAnalysis) -> None:
    obj.mobility.bone_map.assign(result.bone_map)
    if not result.contacts_from_markers:
        markers.write_contacts(action, result.contacts.intervals, result.frames)
    markers.write_range(action, result.frame(result.cycle.start), result.frame(result.cycle.end))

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
    a.report = format_report(result)
