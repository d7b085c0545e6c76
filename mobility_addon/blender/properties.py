"""Data stored on the armature object: its bone map and the latest clip analysis."""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.bonemap import REQUIRED_ROLES, ROLES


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


class MOBILITY_PG_bone_map(bpy.types.PropertyGroup):
    __annotations__ = {role: _role_property(role) for role in ROLES}

    def as_dict(self) -> dict:
        return {r: getattr(self, r) for r in ROLES if getattr(self, r)}

    def assign(self, mapping: dict) -> None:
        for r in ROLES:
            setattr(self, r, mapping.get(r, ""))


CARRIER_ITEMS = (
    ("HIPS", "Hips", "The hips bone's keys carry the ground trajectory"),
    ("ROOT_BONE", "Root Bone", "A ground root bone above the hips carries the trajectory"),
    ("OBJECT", "Object", "The armature object's own keys carry the trajectory"),
)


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
    path_length: FloatProperty(
        name="Path Length",
        description="Ground path length of the root",
        unit="LENGTH",
        subtype="DISTANCE",
    )
    forward: FloatProperty(
        name="Forward",
        description="End displacement along the start facing",
        unit="LENGTH",
        subtype="DISTANCE",
    )
    right: FloatProperty(
        name="Right",
        description="End displacement to the start frame's right",
        unit="LENGTH",
        subtype="DISTANCE",
    )
    yaw_change: FloatProperty(
        name="Yaw Change",
        description="End facing minus start facing, positive = left turn",
        subtype="ANGLE",
        unit="ROTATION",
    )
    report: StringProperty(name="Report", description="The analysis as a one-line report")


class MOBILITY_PG_settings(bpy.types.PropertyGroup):
    bone_map: PointerProperty(
        name="Bone Map", description="Which bones play which role", type=MOBILITY_PG_bone_map
    )
    analysis: PointerProperty(
        name="Analysis", description="Latest clip analysis", type=MOBILITY_PG_analysis
    )


classes = (MOBILITY_PG_bone_map, MOBILITY_PG_analysis, MOBILITY_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Object.mobility = PointerProperty(
        name="Mobility", description="Mobility Controllers data", type=MOBILITY_PG_settings
    )


def unregister():
    del bpy.types.Object.mobility
    _unregister()
