"""Clip analysis: world pose, ground trajectory, carrier and the start-frame summary."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from .clip import Clip, ClipError, forward_kinematics
from .trajectory import (
    GroundTrajectory,
    TrajectorySummary,
    detect_carrier,
    extract_trajectory,
    floor_path,
    summarize,
)

MIN_FRAMES = 4


@dataclass(frozen=True)
class ClipAnalysis:
    clip_name: str
    fps: float
    frame_start: int
    frame_end: int
    carrier: str
    carrier_bone: str  # the bone whose keys carry the trajectory ('' for the object)
    bone_map: dict
    trajectory: GroundTrajectory
    summary: TrajectorySummary

    def to_dict(self) -> dict:
        s = self.summary
        return {
            "clip": self.clip_name,
            "fps": self.fps,
            "frame_start": self.frame_start,
            "frame_end": self.frame_end,
            "frames": s.frames,
            "carrier": self.carrier,
            "carrier_bone": self.carrier_bone,
            "path_length_m": s.path_length,
            "displacement_right_m": s.displacement[0],
            "displacement_forward_m": s.displacement[1],
            "yaw_change_deg": float(np.degrees(s.yaw_change)),
            "start_frame": {
                "x": s.start_xy[0],
                "y": s.start_xy[1],
                "facing_deg": float(np.degrees(s.start_theta)),
            },
            "bone_map": dict(self.bone_map),
            "summary": asdict(s),
        }


def analyze_clip(clip: Clip, bone_map: Mapping[str, str]) -> ClipAnalysis:
    if clip.frame_count < MIN_FRAMES:
        raise ClipError(
            "clip '%s' has %d frames; a step needs at least %d (check the action's "
            "frame range)" % (clip.name, clip.frame_count, MIN_FRAMES)
        )
    sk = clip.skeleton
    world = forward_kinematics(clip)
    hips = sk.index(bone_map["hips"])
    traj = extract_trajectory(
        world, hips, sk.index(bone_map["thigh_l"]), sk.index(bone_map["thigh_r"])
    )
    root = int(sk.parents[hips])
    root_path = floor_path(world[:, root, :3, 3]) if root >= 0 else 0.0
    carrier = detect_carrier(
        floor_path(clip.object_matrix[:, :3, 3]), root_path, floor_path(world[:, hips, :3, 3])
    )
    carrier_bone = {
        "HIPS": bone_map["hips"],
        "ROOT_BONE": sk.names[root] if root >= 0 else "",
        "OBJECT": "",
    }[carrier]
    return ClipAnalysis(
        clip_name=clip.name,
        fps=clip.fps,
        frame_start=int(clip.frames[0]),
        frame_end=int(clip.frames[-1]),
        carrier=carrier,
        carrier_bone=carrier_bone,
        bone_map=dict(bone_map),
        trajectory=traj,
        summary=summarize(traj),
    )


def format_report(a: ClipAnalysis) -> str:
    s = a.summary
    carrier = a.carrier.replace("_", " ").lower() + (
        " (%s)" % a.carrier_bone if a.carrier_bone else ""
    )
    return (
        "%s: frames %d-%d (%d) at %.4g fps, trajectory on the %s; path %.3f m, "
        "displacement %.3f m forward, %.3f m right, yaw change %+.1f deg"
        % (
            a.clip_name,
            a.frame_start,
            a.frame_end,
            s.frames,
            a.fps,
            carrier,
            s.path_length,
            s.displacement[1],
            s.displacement[0],
            np.degrees(s.yaw_change),
        )
    )
