"""Foot contacts as pose markers on the action (``L_contact``, ``L_release``, ...), so animators
see and move them in the Action Editor; the cycle range as the action's manual frame range."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.contacts import Interval, intervals_from_events

MARKER_NAMES = {side: (side.upper() + "_contact", side.upper() + "_release") for side in "lr"}
ALL_MARKERS = {name for pair in MARKER_NAMES.values() for name in pair}
AUTO_RANGE = "mobility_auto_range"  # the range analysis set, to tell a user's edit from ours


def read_contacts(action: bpy.types.Action, frames: np.ndarray) -> dict[str, list[Interval]] | None:
    """Contact intervals (frame indices) from the action's markers; None without any."""
    if not any(m.name in ALL_MARKERS for m in action.pose_markers):
        return None
    first, n = int(frames[0]), len(frames)
    out = {}
    for side, (contact, release) in MARKER_NAMES.items():
        starts = [m.frame - first for m in action.pose_markers if m.name == contact]
        ends = [m.frame - first for m in action.pose_markers if m.name == release]
        out[side] = intervals_from_events(starts, ends, n)
    return out


def write_contacts(action: bpy.types.Action, intervals, frames: np.ndarray) -> None:
    """Replace the contact markers with the given intervals (frame indices)."""
    for marker in [m for m in action.pose_markers if m.name in ALL_MARKERS]:
        action.pose_markers.remove(marker)
    for side, found in intervals.items():
        contact, release = MARKER_NAMES[side]
        for start, end in found:
            action.pose_markers.new(contact).frame = int(frames[start])
            action.pose_markers.new(release).frame = int(frames[end])


def user_range(action: bpy.types.Action, frames: np.ndarray) -> tuple[int, int] | None:
    """The action's manual frame range as indices, when the user set it (not analysis)."""
    if not action.use_frame_range:
        return None
    chosen = (round(action.frame_start), round(action.frame_end))
    if tuple(action.get(AUTO_RANGE, ())) == chosen:
        return None
    first = int(frames[0])
    return chosen[0] - first, chosen[1] - first


def cycle_range(action: bpy.types.Action, frames: np.ndarray) -> tuple[int, int] | None:
    """The cycle as indices: the action's manual frame range (set by analysis or the user)."""
    if not action.use_frame_range:
        return None
    first = int(frames[0])
    return round(action.frame_start) - first, round(action.frame_end) - first


def write_range(action: bpy.types.Action, start_frame: int, end_frame: int) -> None:
    action.use_frame_range = True
    for _ in range(2):  # each setter clamps against the other's current value
        action.frame_start, action.frame_end = start_frame, end_frame
    action[AUTO_RANGE] = (start_frame, end_frame)
