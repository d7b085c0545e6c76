"""Analyse the clip of an armature object and store the result on it."""

from __future__ import annotations

import numpy as np

from ..core.analysis import ClipAnalysis, analyze_clip, format_report
from ..core.bonemap import guess_bone_map, resolve_bone_map
from . import rig


def resolve_object_bone_map(obj) -> dict:
    """The object's stored map completed by the guess; raises ClipError naming missing roles."""
    sk = rig.read_skeleton(obj)
    return resolve_bone_map(
        sk, np.array(obj.matrix_world), obj.name, obj.mobility.bone_map.as_dict()
    )


def guess_object_bone_map(obj) -> dict:
    return guess_bone_map(rig.read_skeleton(obj))


def analyze_object(obj, report=None) -> ClipAnalysis:
    """Analyse the armature's action. Everything is checked before anything is stored."""
    rig.require_armature(obj)
    rig.require_action(obj)
    bone_map = resolve_object_bone_map(obj)
    rig.check_inheritance(obj, bone_map.values())
    result = analyze_clip(rig.read_clip(obj), bone_map)
    store_analysis(obj, result)
    if report is not None:
        report({"INFO"}, format_report(result))
    return result


def store_analysis(obj, result: ClipAnalysis) -> None:
    obj.mobility.bone_map.assign(result.bone_map)
    a = obj.mobility.analysis
    s = result.summary
    a.valid = True
    a.clip_name = result.clip_name
    a.carrier = result.carrier
    a.carrier_bone = result.carrier_bone
    a.frame_start, a.frame_end = result.frame_start, result.frame_end
    a.fps = result.fps
    a.path_length = s.path_length
    a.right, a.forward = s.displacement
    a.yaw_change = s.yaw_change
    a.report = format_report(result)
