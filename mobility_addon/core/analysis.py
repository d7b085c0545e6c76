"""Clip analysis: world pose, ground trajectory and its carrier, foot contacts and phases, and
the controllers the clip holds and the one (cycle, start, stop or single step) a controller is
built from."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from .clip import Clip, forward_kinematics
from .contacts import (
    SIDE_NAMES,
    ContactSettings,
    FootContacts,
    Interval,
    ball_positions,
    foot_contacts,
    marked_contacts,
)
from .cycles import (
    KINDS,
    CycleChoice,
    CycleSettings,
    closed_loop,
    controllers,
    describe,
    evaluate_range,
    local_pose,
    loops,
    open_loop,
    pick,
)
from .errors import MobilityError
from .inplace import (
    InPlaceSettings,
    foot_travel,
    pace_travel,
    slide_speed,
    travel_matrices,
    with_root_motion,
)
from .phases import PHASE_LETTERS, ClipPhases, PhaseSettings, clip_phases
from .size import REFERENCE_LEG, leg_length, scaled
from .trajectory import (
    CARRIERS,
    GroundTrajectory,
    TrajectorySummary,
    detect_carrier,
    extract_trajectory,
    floor_path,
    summarize,
)
from .words import count

MIN_FRAMES = 4
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AnalysisSettings:
    """Thresholds for a 0.9 m leg, scaled to the character's by ``for_leg``; the two contact
    overrides are in the character's own metres (0: from the leg)."""

    contacts: ContactSettings = field(default_factory=ContactSettings)
    phases: PhaseSettings = field(default_factory=PhaseSettings)
    cycles: CycleSettings = field(default_factory=CycleSettings)
    in_place: InPlaceSettings = field(default_factory=InPlaceSettings)
    contact_height: float = 0.0  # m above the floor a ball makes contact; 0 = from the leg
    contact_speed: float = 0.0  # m/s a ball makes contact below; 0 = from the leg
    root_motion: str = "OBJECT"  # what carries an in-place clip's inferred travel in results
    controller: str = ""  # the kind to build (cycles.KINDS); "": the clip's default

    def for_leg(self, leg: float) -> AnalysisSettings:
        """These settings for a character whose leg is `leg` metres, overrides applied."""
        factor = leg / REFERENCE_LEG
        c = scaled(self.contacts, factor)
        if not (np.isfinite(self.contact_height) and np.isfinite(self.contact_speed)):
            raise MobilityError("the contact height and speed must be finite numbers")
        if self.contact_height > 0:
            ratio = c.exit_height / c.enter_height
            c = replace(
                c, enter_height=self.contact_height, exit_height=ratio * self.contact_height
            )
        if self.contact_speed > 0:
            ratio = c.exit_speed / c.enter_speed
            c = replace(c, enter_speed=self.contact_speed, exit_speed=ratio * self.contact_speed)
        if self.controller and self.controller not in KINDS:
            raise MobilityError(
                "unknown controller kind %r; use one of %s" % (self.controller, ", ".join(KINDS))
            )
        if self.root_motion not in CARRIERS:
            raise MobilityError(
                "unknown root-motion carrier %r; use one of %s"
                % (self.root_motion, ", ".join(CARRIERS))
            )
        return replace(
            self,
            contacts=c,
            cycles=scaled(self.cycles, factor),
            in_place=scaled(self.in_place, factor),
        )


@dataclass(frozen=True)
class ClipAnalysis:
    clip: Clip
    carrier: str
    carrier_bone: str  # the bone whose keys carry the trajectory ('' for the object)
    bone_map: dict
    trajectory: GroundTrajectory
    summary: TrajectorySummary
    contacts: FootContacts  # over the whole take
    contacts_from_markers: bool
    phases: ClipPhases  # over the whole take
    cycle: CycleChoice
    leg_length: float  # m, hip to ankle on the clip's frames: what thresholds are scaled by
    settings: AnalysisSettings  # as applied, scaled to this character
    in_place_speed: float = 0.0  # m/s the planted feet of an in-place clip slide back; 0: travels
    controllers: tuple[CycleChoice, ...] = ()  # one of each kind the clip holds, KINDS order
    closed_loop: bool = False  # an open loop, closed by repeating its first frame after its last

    @property
    def size_factor(self) -> float:
        """The character's size relative to the 0.9 m leg the default thresholds are for."""
        return self.leg_length / REFERENCE_LEG

    @property
    def frames(self) -> np.ndarray:
        return self.clip.frames

    def frame(self, index: int) -> int:
        return int(self.clip.frames[index])

    def to_dict(self) -> dict:
        s, c = self.summary, self.cycle
        return {
            "clip": self.clip.name,
            "fps": self.clip.fps,
            "frame_start": self.frame(0),
            "frame_end": self.frame(-1),
            "frames": s.frames,
            "carrier": self.carrier,
            "carrier_bone": self.carrier_bone,
            "leg_length_m": self.leg_length,
            "contact_height_m": self.settings.contacts.enter_height,
            "contact_speed_mps": self.settings.contacts.enter_speed,
            "in_place_slide_mps": self.in_place_speed,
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
            "contacts": {
                SIDE_NAMES[side]: [[self.frame(a), self.frame(b)] for a, b in found]
                for side, found in self.contacts.intervals.items()
            },
            "contacts_from_markers": self.contacts_from_markers,
            "floor_z_m": self.contacts.floor,
            "phases": {
                "landing_s": self.phases.timing.landing,
                "ease_in_s": self.phases.timing.ease_in,
                "ease_out_s": self.phases.timing.ease_out,
                "mean_swing_s": self.phases.timing.mean_swing,
                "strip": {
                    SIDE_NAMES[side]: "".join(PHASE_LETTERS[k] for k in codes)
                    for side, codes in self.phases.codes.items()
                },
            },
            "cycle": {
                "kind": c.kind,
                "frame_start": self.frame(c.start),
                "frame_end": self.frame(c.end),
                "foot_mismatch_m": c.foot_mismatch,
                "joint_mismatch_m": c.joint_mismatch,
                "velocity_mismatch_mps": c.velocity_mismatch,
                "reason": c.reason,
            },
            "controllers": [
                {"kind": k.kind, "frame_start": self.frame(k.start), "frame_end": self.frame(k.end)}
                for k in self.controllers
            ],
        }


def analyze_clip(
    clip: Clip,
    bone_map: Mapping[str, str],
    settings: AnalysisSettings = AnalysisSettings(),
    contact_intervals: Mapping[str, tuple[Interval, ...]] | None = None,
    cycle_range: tuple[int, int] | None = None,
    bone_lengths: Mapping[str, float] | None = None,
) -> ClipAnalysis:
    """Analyse a whole take. ``contact_intervals`` (frame indices, e.g. from the user's pose
    markers) replace detection; ``cycle_range`` (indices) replaces the cycle search unless
    ``settings.controller`` wants a kind the range is not."""
    if clip.frame_count < MIN_FRAMES:
        raise MobilityError(
            "clip '%s' has %s; a step needs at least %d (check the action's keys)"
            % (clip.name, count(clip.frame_count, "frame"), MIN_FRAMES)
        )
    sk = clip.skeleton
    world = forward_kinematics(clip)
    legs = (sk.index(bone_map[r]) for r in ("hips", "thigh_l", "thigh_r"))
    closed = open_loop(local_pose(world, sk, bone_map, extract_trajectory(world, *legs), clip.fps))
    if closed:  # a game engine's loop: closed here, so it is one loop as Blender keys them
        clip = closed_loop(clip)
        world = forward_kinematics(clip)
    leg = leg_length(world, sk, bone_map)
    settings = settings.for_leg(leg)
    hips = sk.index(bone_map["hips"])
    root = int(sk.parents[hips])

    def find_contacts(world, cyclic):
        if contact_intervals is not None:
            return marked_contacts(
                world, sk, bone_map, clip.fps, contact_intervals, settings.contacts, cyclic,
                bone_lengths,
            )  # fmt: skip
        return foot_contacts(
            world, sk, bone_map, clip.fps, settings.contacts, cyclic, bone_lengths=bone_lengths
        )

    balls = ball_positions(world, sk, bone_map, bone_lengths)
    slide = slide_speed(world[:, hips, :3, 3], balls, clip.fps, settings.in_place)
    if slide:
        carrier_bone = {"OBJECT": "", "HIPS": bone_map["hips"]}.get(settings.root_motion)
        if carrier_bone is None:
            if root < 0:
                raise MobilityError(
                    "the hips '%s' have no parent bone to carry the root motion; pick the "
                    "armature object or the hips" % bone_map["hips"]
                )
            carrier_bone = sk.names[root]
        travel = travel_matrices(pace_travel(balls, clip.fps))
        masks = None
        for _ in range(3):  # contacts from the travel, the travel from the contacts, settled
            planted = find_contacts(travel[:, None] @ world, False)
            found = {s: planted.mask(s) for s in planted.intervals}
            if masks is not None and all((found[s] == masks[s]).all() for s in found):
                break
            masks = found
            travel = travel_matrices(foot_travel(balls, masks))
        clip = with_root_motion(clip, travel, carrier_bone)
        world = forward_kinematics(clip)
        log.info("%s walks in place (feet slide at %.2f m/s); travel inferred", clip.name, slide)

    traj = extract_trajectory(
        world, hips, sk.index(bone_map["thigh_l"]), sk.index(bone_map["thigh_r"])
    )
    root_path = floor_path(world[:, root, :3, 3]) if root >= 0 else 0.0
    carrier = detect_carrier(
        floor_path(clip.object_matrix[:, :3, 3]),
        root_path,
        floor_path(world[:, hips, :3, 3]),
        still=1e-3 * leg / REFERENCE_LEG,
    )
    carrier_bone = {
        "HIPS": bone_map["hips"],
        "ROOT_BONE": sk.names[root] if root >= 0 else "",
        "OBJECT": "",
    }[carrier]
    pose = local_pose(world, sk, bone_map, traj, clip.fps, clip.frames, settings.cycles)
    contacts = find_contacts(world, loops(pose, settings.cycles))
    found = controllers(contacts, pose, settings.cycles)
    wanted = settings.controller or None
    cycle = None
    if cycle_range is not None:
        cycle = evaluate_range(contacts, pose, *cycle_range, settings=settings.cycles)
    if cycle is None or wanted not in (None, cycle.kind):
        cycle = pick(found, contacts, pose, wanted)
    log.debug(
        "%s: carrier %s, contacts %s (%s), %s %d-%d: %s",
        clip.name,
        carrier,
        dict(contacts.intervals),
        "markers" if contact_intervals is not None else "detected",
        cycle.kind,
        cycle.start,
        cycle.end,
        cycle.reason,
    )
    return ClipAnalysis(
        clip=clip,
        carrier=carrier,
        carrier_bone=carrier_bone,
        bone_map=dict(bone_map),
        trajectory=traj,
        summary=summarize(traj),
        contacts=contacts,
        contacts_from_markers=contact_intervals is not None,
        phases=clip_phases(contacts, settings.phases),
        cycle=cycle,
        leg_length=leg,
        settings=settings,
        in_place_speed=slide,
        controllers=tuple(found),
        closed_loop=closed,
    )


def format_report(a: ClipAnalysis) -> str:
    s, c = a.summary, a.cycle
    carrier = a.carrier.replace("_", " ").lower() + (
        " (%s)" % a.carrier_bone if a.carrier_bone else ""
    )
    contacts = "; ".join(
        "%s %s"
        % (SIDE_NAMES[side], ", ".join("%d-%d" % (a.frame(x), a.frame(y)) for x, y in found))
        for side, found in a.contacts.intervals.items()
    )
    in_place = (
        "Walks in place: the planted feet slide back at %.2f m/s; the travel is inferred from "
        "the feet and results carry it. " % a.in_place_speed
        if a.in_place_speed
        else ""
    )
    if a.closed_loop:
        in_place += (
            "Loops without repeating its first frame: closed across its ends (frame %d is "
            "frame %d again). " % (a.frame(-1), a.frame(0))
        )
    return in_place + (
        "%s: frames %d-%d (%d) at %.4g fps, trajectory on the %s; path %.3g m, "
        "displacement %.3g m forward, %.3g m right, yaw change %+.1f deg; leg %.3g m, contacts "
        "below %.3g m and %.3g m/s. Contacts (%s): %s. %s. Holds: %s."
        % (
            a.clip.name,
            a.frame(0),
            a.frame(-1),
            s.frames,
            a.clip.fps,
            carrier,
            s.path_length,
            s.displacement[1],
            s.displacement[0],
            np.degrees(s.yaw_change),
            a.leg_length,
            a.settings.contacts.enter_height,
            a.settings.contacts.enter_speed,
            "markers" if a.contacts_from_markers else "detected",
            contacts,
            c.reason.rstrip(". ") or "Cycle frames %d-%d" % (a.frame(c.start), a.frame(c.end)),
            describe(list(a.controllers), a.clip.frames) or "no controller found",
        )
    )
