"""Operators: thin wrappers that read properties, call one function and report."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.bonemap import bone_map_from_json, bone_map_to_json
from ..core.clip import ClipError
from . import analysis


def _armature_poll(cls, context, need_action=False) -> bool:
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        cls.poll_message_set("Select an armature object")
        return False
    if need_action and (obj.animation_data is None or obj.animation_data.action is None):
        cls.poll_message_set("The armature has no action assigned")
        return False
    return True


class MOBILITY_OT_analyze_clip(bpy.types.Operator):
    bl_idname = "mobility.analyze_clip"
    bl_label = "Analyse Clip"
    bl_description = (
        "Map the legs, find the ground trajectory and its carrier, and store the "
        "analysis on the armature (the action is not changed)"
    )
    bl_options = {"REGISTER", "UNDO"}

    redetect: BoolProperty(
        name="Re-detect",
        description="Ignore the contact markers and the manual frame range on the action: detect "
        "the contacts and search the cycle again, replacing them",
        default=False,
    )

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context, need_action=True)

    def execute(self, context):
        try:
            analysis.analyze_object(context.active_object, self.report, redetect=self.redetect)
        except ClipError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class MOBILITY_OT_guess_bone_map(bpy.types.Operator):
    bl_idname = "mobility.guess_bone_map"
    bl_label = "Guess Bone Map"
    bl_description = "Fill the bone map from the bone names and hierarchy, replacing it"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context)

    def execute(self, context):
        obj = context.active_object
        guess = analysis.guess_object_bone_map(obj)
        obj.mobility.bone_map.assign(guess)
        self.report({"INFO"}, "Guessed %d roles" % len(guess))
        return {"FINISHED"}


class MOBILITY_OT_save_bone_map(bpy.types.Operator, ExportHelper):
    bl_idname = "mobility.save_bone_map"
    bl_label = "Save Bone Map Preset"
    bl_description = "Write the armature's bone map to a JSON preset file"
    filename_ext = ".json"
    filter_glob: StringProperty(
        name="Filter", description="File filter", default="*.json", options={"HIDDEN"}
    )

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context)

    def execute(self, context):
        with open(self.filepath, "w", encoding="utf-8") as f:
            f.write(bone_map_to_json(context.active_object.mobility.bone_map.as_dict()))
        self.report({"INFO"}, "Saved bone map to " + self.filepath)
        return {"FINISHED"}


class MOBILITY_OT_load_bone_map(bpy.types.Operator, ImportHelper):
    bl_idname = "mobility.load_bone_map"
    bl_label = "Load Bone Map Preset"
    bl_description = "Replace the armature's bone map with one read from a JSON preset file"
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".json"
    filter_glob: StringProperty(
        name="Filter", description="File filter", default="*.json", options={"HIDDEN"}
    )

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context)

    def execute(self, context):
        obj = context.active_object
        try:
            with open(self.filepath, encoding="utf-8") as f:
                mapping = bone_map_from_json(f.read())
        except (OSError, ClipError) as exc:
            self.report({"ERROR"}, "Cannot load bone map: " + str(exc))
            return {"CANCELLED"}
        missing = sorted(b for b in mapping.values() if b not in obj.data.bones)
        if missing:
            self.report(
                {"ERROR"},
                "Preset names bones that '%s' does not have: %s" % (obj.name, ", ".join(missing)),
            )
            return {"CANCELLED"}
        obj.mobility.bone_map.assign(mapping)
        self.report({"INFO"}, "Loaded %d roles from %s" % (len(mapping), self.filepath))
        return {"FINISHED"}


classes = (
    MOBILITY_OT_analyze_clip,
    MOBILITY_OT_guess_bone_map,
    MOBILITY_OT_save_bone_map,
    MOBILITY_OT_load_bone_map,
)
register, unregister = bpy.utils.register_classes_factory(classes)
