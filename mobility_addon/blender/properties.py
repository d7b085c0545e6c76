"""Data stored on the armature object (its bone map and the latest clip analysis) and on the
scene (its controller library)."""

from __future__ import annotations

import math

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from ..core.bonemap import CONTROL_ROLES, REQUIRED_ROLES, ROLES
from .results import RESULT_TAG


def stretch_property(description: str = "Path length added to the cycle (negative compresses)"):
    return FloatProperty(
        name="Stretch",
        description=description,
        unit="LENGTH",
        subtype="DISTANCE",
        soft_min=-2.0,
        soft_max=2.0,
    )


def distance_property(name: str, description: str):
    """A length in the scene's units (shown as metres, feet, ... as the scene says)."""
    return FloatProperty(name=name, description=description, unit="LENGTH", subtype="DISTANCE")


def angle_property(name: str, description: str):
    return FloatProperty(
        name=name,
        description=description,
        subtype="ANGLE",
        unit="ROTATION",
        min=-math.pi,
        max=math.pi,
    )


def turn_property(description: str = "Trajectory turn over the cycle, positive = left"):
    return angle_property("Turn", description)


def orientation_property(
    description: str = "Final body orientation change over the cycle, "
    "positive = left; the path is unchanged",
):
    return angle_property("Orientation", description)


def keep_speed_property():
    return BoolProperty(
        name="Keep Speed",
        description="Scale the frame times with the path length so that the original speed is kept",
        default=False,
    )


def fix_feet_property():
    return BoolProperty(
        name="Fix Feet", description="Keep the planted feet in place with the leg IK", default=True
    )


def lock_plants_property():
    return BoolProperty(
        name="Lock Plants",
        description="Pin the ball of each planted foot during support (the capture's own few "
        "millimetres of roll and slide removed), eased in over landing and out over departing",
        default=False,
    )


def pivot_feet_property():
    return BoolProperty(
        name="Pivot Feet",
        description="Swivel a planted foot on its ball (heel swung, ball held) where the "
        "deformation turns the body over it beyond what the capture does, no faster than the "
        "capture's own foot turns",
        default=True,
    )


def lean_property(
    description: str = "Bank the body into curved paths by the angle a walker needs at that "
    "speed and radius, atan(v^2 / (g r)), about the support foot: 0 keeps the capture, 1 is "
    "the physical lean, 2 twice it",
):
    return FloatProperty(
        name="Lean", description=description, default=0.0, min=0.0, max=2.0, subtype="FACTOR"
    )


def role_label(role: str) -> str:
    words = role.split("_")
    if words[-1] in ("l", "r"):
        words = [{"l": "Left", "r": "Right"}[words[-1]]] + words[:-1]
    return " ".join(w.capitalize() for w in words)


def _role_property(role: str) -> StringProperty:
    need = "required" if role in REQUIRED_ROLES else "optional"
    return StringProperty(
        name=role_label(role),
        description="Bone playing the %s role (%s); empty = guess from names"
        % (role_label(role).lower(), need),
    )


def _control_property(role: str) -> StringProperty:
    if role.startswith("ik_switch"):
        what = 'the custom property switching that leg between IK and FK, as bone["property"] '
        what += "(1 = FK)"
    else:
        what = "the control results key for the %s" % role_label(role).lower()
    return StringProperty(
        name=role_label(role),
        description="On a control rig, %s; empty = Rigify's name when the rig has it" % what,
    )


class MOBILITY_PG_bone_map(bpy.types.PropertyGroup):
    __annotations__ = {
        **{role: _role_property(role) for role in ROLES},
        **{role: _control_property(role) for role in CONTROL_ROLES},
    }

    def as_dict(self) -> dict:
        return {r: getattr(self, r) for r in ROLES if getattr(self, r)}

    def controls_dict(self) -> dict:
        return {r: getattr(self, r) for r in CONTROL_ROLES if getattr(self, r)}

    def assign(self, mapping: dict) -> None:
        for r in ROLES:
            setattr(self, r, mapping.get(r, ""))

    def assign_controls(self, mapping: dict) -> None:
        for r in CONTROL_ROLES:
            setattr(self, r, mapping.get(r, ""))


CARRIER_ITEMS = (
    ("HIPS", "Hips", "The hips bone's keys carry the ground trajectory"),
    ("ROOT_BONE", "Root Bone", "A ground root bone above the hips carries the trajectory"),
    ("OBJECT", "Object", "The armature object's own keys carry the trajectory"),
)


KIND_ITEMS = (
    ("CYCLE", "Cycle", "One full gait cycle of a locomotion take"),
    ("START", "Start Step", "From rest to the start of the first steady gait cycle"),
    ("STOP", "Stop Step", "From the end of the last steady gait cycle to rest"),
    ("STEP", "Step", "A single step from rest to rest"),
)


class MOBILITY_PG_found(bpy.types.PropertyGroup):
    """One controller the clip holds."""

    kind: EnumProperty(name="Kind", description="What the controller is", items=KIND_ITEMS)
    frame_start: IntProperty(name="Start", description="Its first frame")
    frame_end: IntProperty(name="End", description="Its last frame")


class MOBILITY_PG_analysis(bpy.types.PropertyGroup):
    valid: BoolProperty(name="Analysed", description="An analysis of the clip is stored")
    clip_name: StringProperty(name="Clip", description="Action the analysis was made from")
    carrier: EnumProperty(
        name="Carrier", description="What carries the ground trajectory", items=CARRIER_ITEMS
    )
    carrier_bone: StringProperty(
        name="Carrier Bone", description="Bone whose keys carry the trajectory"
    )
    frame_start: IntProperty(name="First Frame", description="First frame of the clip")
    frame_end: IntProperty(name="Last Frame", description="Last frame of the clip")
    fps: FloatProperty(name="FPS", description="Frames per second of the clip")
    path_length: distance_property("Path Length", "Ground path length of the root")
    forward: distance_property("Forward", "End displacement along the start facing")
    right: distance_property("Right", "End displacement to the start frame's right")
    yaw_change: FloatProperty(
        name="Yaw Change",
        description="End facing minus start facing, positive = left turn",
        subtype="ANGLE",
        unit="ROTATION",
    )
    kind: EnumProperty(
        name="Kind",
        description="What the controller is built from",
        items=KIND_ITEMS,
    )
    controllers: CollectionProperty(
        name="Controllers",
        description="One controller of each kind the clip holds",
        type=MOBILITY_PG_found,
        override={"LIBRARY_OVERRIDABLE", "USE_INSERTION"},  # rebuilt on an override too
    )
    cycle_start: IntProperty(name="Cycle Start", description="First frame of the cycle or step")
    cycle_end: IntProperty(name="Cycle End", description="Last frame of the cycle or step")
    foot_mismatch: distance_property(
        "Feet Mismatch",
        "Worst foot joint distance between the cycle's first and last pose, trajectory removed",
    )
    joint_mismatch: distance_property(
        "Joint Mismatch",
        "Mean joint distance between the cycle's first and last pose, trajectory removed",
    )
    cycle_reason: StringProperty(name="Cycle Choice", description="Why this range was chosen")
    contacts_from_markers: BoolProperty(
        name="Contacts From Markers",
        description="Contacts were read from the action's pose markers rather than detected",
    )
    contacts_l: StringProperty(
        name="Left Contacts", description="Left foot contact-release frame ranges"
    )
    contacts_r: StringProperty(
        name="Right Contacts", description="Right foot contact-release frame ranges"
    )
    strip_l: StringProperty(
        name="Left Phases",
        description="Left foot phase per frame of the "
        "cycle: T transitioning, L landing, S supporting, D departing",
    )
    strip_r: StringProperty(
        name="Right Phases",
        description="Right foot phase per frame of the "
        "cycle: T transitioning, L landing, S supporting, D departing",
    )
    phase_frames_l: IntVectorProperty(
        name="Left Phase Frames",
        description="Frames of the cycle per left-foot phase (T, L, S, D)",
        size=4,
    )
    phase_frames_r: IntVectorProperty(
        name="Right Phase Frames",
        description="Frames of the cycle per right-foot phase (T, L, S, D)",
        size=4,
    )
    leg_length: distance_property(
        "Leg Length", "Hip to ankle on the clip's frames; every threshold is scaled by it"
    )
    contact_height: distance_property(
        "Contact Height Used", "Height above the floor below which a ball of the foot made contact"
    )
    contact_speed: FloatProperty(
        name="Contact Speed Used",
        description="Speed below which a ball of the foot made contact",
        unit="VELOCITY",
    )
    in_place_speed: FloatProperty(
        name="In-Place Slide",
        description="How fast the planted feet of an in-place clip slide back (0: it travels)",
        unit="VELOCITY",
    )
    report: StringProperty(name="Report", description="The analysis as a one-line report")


class MOBILITY_PG_deform(bpy.types.PropertyGroup):
    """The panel's deformation sliders (the operators take the same values as properties)."""

    stretch: stretch_property()
    turn: turn_property()
    orientation: orientation_property()
    keep_speed: keep_speed_property()
    fix_feet: fix_feet_property()
    lock_plants: lock_plants_property()
    pivot_feet: pivot_feet_property()
    lean: lean_property()
    target: PointerProperty(
        name="Target",
        description="Object marking the end placement for "
        "Step to Target (its local +Y is the facing)",
        type=bpy.types.Object,
    )


class MOBILITY_PG_cycle(bpy.types.PropertyGroup):
    """One cycle of a per-cycle step list."""

    stretch: stretch_property("Path length added to this cycle")
    turn: turn_property("Trajectory turn over this cycle, positive = left")
    orientation: orientation_property("Final orientation change over this cycle, positive = left")


class MOBILITY_PG_departure(bpy.types.PropertyGroup):
    """Where a followed walk strayed from its curve (arc lengths along the curve)."""

    start: FloatProperty(
        name="From", description="Arc length where the walk leaves the curve", unit="LENGTH"
    )
    end: FloatProperty(
        name="To", description="Arc length where it is back on the curve", unit="LENGTH"
    )
    at: FloatProperty(name="At", description="Arc length where it is farthest", unit="LENGTH")
    distance: FloatProperty(name="Distance", description="How far it strays at most", unit="LENGTH")


def _is_curve(_settings, obj) -> bool:
    return obj.type == "CURVE"


def _is_mesh(_settings, obj) -> bool:
    return obj.type == "MESH"


class MOBILITY_PG_door(bpy.types.PropertyGroup):
    """Open Door: the door, its handle and the goal beyond it."""

    door: PointerProperty(
        name="Door",
        description="Hinged door mesh: its origin on the hinge, its swing its Z rotation",
        type=bpy.types.Object,
        poll=_is_mesh,
    )
    handle: PointerProperty(
        name="Handle",
        description="Object (an Empty) on the door's approach side that the hand takes, a child "
        "of the door",
        type=bpy.types.Object,
    )
    goal: PointerProperty(
        name="Goal",
        description="Object (an Empty) beyond the door where the walk ends",
        type=bpy.types.Object,
    )


class MOBILITY_PG_follow(bpy.types.PropertyGroup):
    """Follow Curve: the curve, and what the last run measured."""

    curve: PointerProperty(
        name="Curve",
        description="Bezier or poly curve drawn on the floor: the walk starts on its first "
        "point, facing along it, on the clip's first frame",
        type=bpy.types.Object,
        poll=_is_curve,
    )
    last_curve: StringProperty(name="Last Curve", description="The curve of the last run")
    sharpest_radius: FloatProperty(
        name="Sharpest Radius",
        description="Smallest turning radius the controller walks in dark blue (0: not measured)",
        unit="LENGTH",
    )
    mean_gap: FloatProperty(
        name="Mean Gap",
        description="The last walk's distance from its curve, on average",
        unit="LENGTH",
    )
    max_gap: FloatProperty(
        name="Worst Gap",
        description="The last walk's distance from its curve, at worst",
        unit="LENGTH",
    )
    departures: CollectionProperty(
        name="Departures",
        description="Where the last walk strayed from its curve",
        type=MOBILITY_PG_departure,
    )


def _is_clip(_settings, action) -> bool:
    """Actions that can be a source clip: object actions that are not our results."""
    if RESULT_TAG in action:
        return False
    slots = getattr(action, "slots", ())
    return not slots or any(s.target_id_type == "OBJECT" for s in slots)


class MOBILITY_PG_settings(bpy.types.PropertyGroup):
    action: PointerProperty(
        name="Clip",
        description="The step clip to analyse and deform (empty: the action assigned to the "
        "armature, or the source of an assigned result)",
        type=bpy.types.Action,
        poll=_is_clip,
    )
    bone_map: PointerProperty(
        name="Bone Map", description="Which bones play which role", type=MOBILITY_PG_bone_map
    )
    contact_height: FloatProperty(
        name="Contact Height",
        description="A ball of the foot makes contact below this height above the floor "
        "(0: from the character's leg length, 0.13 m for a 0.9 m leg)",
        unit="LENGTH",
        subtype="DISTANCE",
        min=0.0,
        soft_max=0.5,
    )
    contact_speed: FloatProperty(
        name="Contact Speed",
        description="A ball of the foot makes contact when slower than this "
        "(0: from the character's leg length, 0.34 m/s for a 0.9 m leg)",
        unit="VELOCITY",
        min=0.0,
        soft_max=2.0,
    )
    root_motion: EnumProperty(
        name="Root Motion",
        description="What carries the travel inferred for an in-place clip in the results",
        items=(
            ("OBJECT", "Object", "The armature object's keys carry the travel"),
            ("HIPS", "Hips", "The hips bone's location keys carry the travel"),
            ("ROOT_BONE", "Root Bone", "The bone above the hips carries the travel"),
        ),
        default="OBJECT",
    )
    write_deform: BoolProperty(
        name="Deform Bones Only",
        description="On a control rig (Rigify, IK legs), write results as plain FK keys on a "
        "copy of its deform skeleton (the armature '<rig> deform', for export) instead of "
        "keying the rig's controls",
        default=False,
    )
    controller: EnumProperty(
        name="Controller",
        description="Which of the controllers the clip holds Analyse builds",
        items=(
            (
                "AUTO",
                "Automatic",
                "A step from rest to rest if the clip holds one, else the best-matching gait cycle",
            ),
            *KIND_ITEMS,
        ),
        default="AUTO",
    )
    analysis: PointerProperty(
        name="Analysis", description="Latest clip analysis", type=MOBILITY_PG_analysis
    )
    deform: PointerProperty(
        name="Deform", description="Deformation settings of the panel", type=MOBILITY_PG_deform
    )
    follow: PointerProperty(
        name="Follow", description="Follow Curve settings and results", type=MOBILITY_PG_follow
    )
    door: PointerProperty(name="Door", description="Open Door settings", type=MOBILITY_PG_door)
    cycles: CollectionProperty(
        name="Cycles",
        description="Per-cycle parameters for Generate Steps",
        type=MOBILITY_PG_cycle,
        override={"LIBRARY_OVERRIDABLE", "USE_INSERTION"},
    )
    cycle_index: IntProperty(name="Active Cycle", description="Selected row of the cycle list")
    step_count: IntProperty(
        name="Cycles",
        description="How many cycles Generate Steps chains with the constant parameters",
        default=4,
        min=1,
        max=200,
    )
    map_cell: FloatProperty(
        name="Cell Size",
        description="Coverage map cell size; 0 derives it from the clip's path length",
        unit="LENGTH",
        subtype="DISTANCE",
        min=0.0,
        soft_max=0.2,
    )
    map_lean: lean_property(
        "Measure the deformations banked into their turns, as Deform and Steps bake them "
        "with this Lean (0: as captured)"
    )
    map_folder: StringProperty(
        name="Export Folder",
        description="Where coverage maps also write their .npz, .json and .png (empty: no files)",
        subtype="DIR_PATH",
    )
    use_cycle_list: BoolProperty(
        name="Per-Cycle List",
        description="Generate Steps from the per-cycle list instead of the constant parameters",
    )


def _is_armature(_entry, obj) -> bool:
    return obj.type == "ARMATURE"


class MOBILITY_PG_library_entry(bpy.types.PropertyGroup):
    """One controller of the scene's library. Its skeleton (custom properties ``bones`` and
    ``rest_lengths_m``) and dark-blue parameter sets (``dark_blue``: stretch m, turn rad,
    orientation rad per row, flattened; a single-cycle deformation's, as the maps hold them)
    are stored on it, so they save with the .blend."""

    armature: PointerProperty(
        name="Armature",
        description="The armature whose clip the controller is built from",
        type=bpy.types.Object,
        poll=_is_armature,
    )
    action: PointerProperty(
        name="Clip", description="The source clip of the controller", type=bpy.types.Action
    )
    kind: EnumProperty(name="Kind", description="What the controller is", items=KIND_ITEMS)
    frame_start: IntProperty(name="Start", description="The controller's first frame")
    frame_end: IntProperty(name="End", description="The controller's last frame")
    first_support: StringProperty(
        name="First Support",
        description="Support at the first frame: REST, or the foot touching down (l, r)",
    )
    last_support: StringProperty(
        name="Last Support",
        description="Support at the last frame: REST, or the foot touching down (l, r)",
    )
    fps: FloatProperty(name="FPS", description="Frames per second of the clip")
    leg_length: distance_property("Leg Length", "Hip to ankle on the clip's frames")
    step_count: IntProperty(
        name="Dark-Blue Steps", description="How many fully valid parameter sets it holds"
    )


class MOBILITY_PG_library(bpy.types.PropertyGroup):
    """The scene's controller library: controllers of one skeleton the planner chains."""

    entries: CollectionProperty(
        name="Controllers",
        description="The library's controllers",
        type=MOBILITY_PG_library_entry,
        override={"LIBRARY_OVERRIDABLE", "USE_INSERTION"},
    )
    active_index: IntProperty(name="Active Controller", description="Selected library row")


classes = (
    MOBILITY_PG_bone_map,
    MOBILITY_PG_found,
    MOBILITY_PG_analysis,
    MOBILITY_PG_deform,
    MOBILITY_PG_cycle,
    MOBILITY_PG_departure,
    MOBILITY_PG_follow,
    MOBILITY_PG_door,
    MOBILITY_PG_settings,
    MOBILITY_PG_library_entry,
    MOBILITY_PG_library,
)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Object.mobility = PointerProperty(
        name="Mobility",
        description="Mobility Controllers data",
        type=MOBILITY_PG_settings,
        override={"LIBRARY_OVERRIDABLE"},
    )
    bpy.types.Scene.mobility_library = PointerProperty(
        name="Mobility Library",
        description="The scene's library of mobility controllers",
        type=MOBILITY_PG_library,
        override={"LIBRARY_OVERRIDABLE"},
    )


def unregister():
    del bpy.types.Scene.mobility_library
    del bpy.types.Object.mobility
    _unregister()
