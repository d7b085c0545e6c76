"""The "Mobility" tab in the 3D View sidebar."""

from __future__ import annotations

import json

import bpy

from ..core.bonemap import CONTROL_ROLES, ROLES
from .follow import describe_bound, describe_departure
from .library import refused_after
from .properties import KIND_ITEMS
from .results import RESULT_TAG

STRIP_WIDTH = 40  # phase letters per panel line


class MOBILITY_PT_main(bpy.types.Panel):
    bl_idname = "MOBILITY_PT_main"
    bl_label = "Mobility Controllers"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mobility"

    def draw(self, context: bpy.types.Context) -> None:
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            self.layout.label(text="Select an armature with a step clip", icon="INFO")
            return
        action = obj.animation_data.action if obj.animation_data else None
        self.layout.prop(obj.mobility, "action")
        if obj.mobility.action is None:
            source = action.get(RESULT_TAG) if action else None
            self.layout.label(
                text=("%s (a result of %s)" % (action.name, source.name) if source else action.name)
                if action
                else "No action assigned",
                icon="ACTION" if action else "ERROR",
            )
        row = self.layout.row(align=True)
        row.operator("mobility.analyze_clip", icon="VIEWZOOM")
        row.operator("mobility.analyze_clip", text="Re-detect", icon="FILE_REFRESH").redetect = True


class _ArmatureSubPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mobility"
    bl_parent_id = "MOBILITY_PT_main"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = context.active_object
        return obj is not None and obj.type == "ARMATURE"


class MOBILITY_PT_bone_map(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_bone_map"
    bl_label = "Bone Map"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        obj = context.active_object
        layout = self.layout
        row = layout.row(align=True)
        row.operator("mobility.guess_bone_map", text="Guess", icon="BONE_DATA")
        row.operator("mobility.load_bone_map", text="Load", icon="IMPORT")
        row.operator("mobility.save_bone_map", text="Save", icon="EXPORT")
        col = layout.column(align=True)
        for role in ROLES:
            col.prop_search(obj.mobility.bone_map, role, obj.data, "bones")
        layout.label(text="Control rig (empty: Rigify's names)")
        col = layout.column(align=True)
        for role in CONTROL_ROLES:
            if role.startswith("ik_switch"):
                col.prop(obj.mobility.bone_map, role)
            else:
                col.prop_search(obj.mobility.bone_map, role, obj.data, "bones")


class MOBILITY_PT_analysis(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_analysis"
    bl_label = "Analysis"

    def draw(self, context: bpy.types.Context) -> None:
        m = context.active_object.mobility
        a = m.analysis
        layout = self.layout
        col = layout.column(align=True)
        col.prop(m, "contact_height")
        col.prop(m, "contact_speed")
        col.prop(m, "root_motion")
        col.prop(m, "controller")
        col.prop(m, "write_deform")
        if not a.valid:
            layout.label(text="Not analysed yet")
            return
        if a.in_place_speed:
            layout.label(
                text="Walks in place: feet slide back at %.2f m/s; travel inferred"
                % a.in_place_speed,
                icon="INFO",
            )
            layout.operator("mobility.add_root_motion", icon="ANIM")
        layout.label(
            text="Leg %.3g m: contacts below %.3g m and %.3g m/s"
            % (a.leg_length, a.contact_height, a.contact_speed)
        )
        col = layout.column(align=True)
        col.label(text="Clip: " + a.clip_name)
        col.prop(a, "carrier", text="Carrier")
        if a.carrier_bone:
            col.label(text="Carrier bone: " + a.carrier_bone)
        col.label(text="Frames %d-%d at %.4g fps" % (a.frame_start, a.frame_end, a.fps))
        for prop in ("path_length", "forward", "right", "yaw_change"):
            row = col.row()
            row.enabled = False
            row.prop(a, prop)

        box = layout.box()
        box.label(
            text="%s, frames %d-%d" % (a.kind.capitalize(), a.cycle_start, a.cycle_end),
            icon="FILE_REFRESH" if a.kind == "CYCLE" else "TRACKING",
        )
        box.label(
            text="End mismatch: feet %.1f cm, joints %.1f cm"
            % (100 * a.foot_mismatch, 100 * a.joint_mismatch)
        )
        names = {k: n for k, n, _ in KIND_ITEMS}
        for found in a.controllers:
            box.label(
                text="Holds: %s, frames %d-%d"
                % (names[found.kind], found.frame_start, found.frame_end),
                icon="CHECKMARK" if found.kind == a.kind else "BLANK1",
            )
        box = layout.box()
        box.label(
            text="Contacts (%s)" % ("markers" if a.contacts_from_markers else "detected"),
            icon="MARKER_HLT",
        )
        for side, label in (("l", "Left"), ("r", "Right")):
            box.label(text="%s: %s" % (label, getattr(a, "contacts_" + side)))
            t, lnd, sup, dep = getattr(a, "phase_frames_" + side)
            box.label(text="  T %d  L %d  S %d  D %d frames" % (t, lnd, sup, dep))
        box = layout.box()
        box.label(text="Phases over the cycle (T L S D)")
        col = box.column(align=True)
        for side, label in (("l", "L"), ("r", "R")):
            strip = getattr(a, "strip_" + side)
            for i in range(0, len(strip), STRIP_WIDTH):
                col.label(text="%s %s" % (label if i == 0 else " ", strip[i : i + STRIP_WIDTH]))


class MOBILITY_PT_deform(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_deform"
    bl_label = "Deform"

    def draw(self, context: bpy.types.Context) -> None:
        d = context.active_object.mobility.deform
        layout = self.layout
        col = layout.column(align=True)
        for prop in ("stretch", "turn", "orientation", "lean"):
            col.prop(d, prop, slider=True)
        row = layout.row(align=True)
        row.prop(d, "keep_speed", toggle=True)
        row.prop(d, "fix_feet", toggle=True)
        row.prop(d, "lock_plants", toggle=True)
        row.prop(d, "pivot_feet", toggle=True)
        op = layout.operator("mobility.deform_clip", icon="MOD_CURVE")
        deform_props = ("stretch", "turn", "orientation", "keep_speed", "fix_feet", "lock_plants")
        deform_props += ("pivot_feet",)
        for prop in (*deform_props, "lean"):
            setattr(op, prop, getattr(d, prop))
        layout.separator()
        layout.prop(d, "target")
        row = layout.row()
        row.enabled = d.target is not None
        op = row.operator("mobility.step_to_target", icon="PIVOT_CURSOR")
        op.target = d.target.name if d.target else ""
        op.keep_speed = d.keep_speed
        op = row.operator("mobility.plan_to_target", icon="TRACKING_FORWARDS")
        op.target = d.target.name if d.target else ""
        row = layout.row(align=True)
        row.enabled = d.target is not None
        for mode, text in (("STEP", "Preview Step"), ("PLAN", "Preview Plan")):
            op = row.operator("mobility.preview_target", text=text, icon="HIDE_OFF")
            op.target, op.mode = (d.target.name if d.target else ""), mode


class MOBILITY_PT_follow(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_follow"
    bl_label = "Follow Curve"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        f = context.active_object.mobility.follow
        layout = self.layout
        layout.prop(f, "curve")
        row = layout.row()
        row.enabled = f.curve is not None
        op = row.operator("mobility.follow_curve", icon="CURVE_PATH")
        op.curve = f.curve.name if f.curve else ""
        if not f.sharpest_radius:
            layout.label(text="Follow a curve to measure how sharply this walk turns", icon="INFO")
            return
        layout.label(text=describe_bound(f.sharpest_radius), icon="INFO")
        box = layout.box()
        box.label(
            text="Last walk along '%s': %.1f cm off on average, %.1f cm at worst"
            % (f.last_curve, 100 * f.mean_gap, 100 * f.max_gap)
        )
        if not f.departures:
            box.label(text="No departures from the curve", icon="CHECKMARK")
        for d in f.departures:
            text = describe_departure(d)  # the stored departure has the same fields
            box.label(text=text[0].upper() + text[1:], icon="ERROR")


REJECTIONS_SHOWN = 4  # the commonest causes of a door plan's rejected tries


class MOBILITY_PT_door(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_door"
    bl_label = "Open Door"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        d = context.active_object.mobility.door
        layout = self.layout
        for name in ("door", "handle", "goal"):
            layout.prop(d, name)
        row = layout.row()
        row.enabled = all((d.door, d.handle, d.goal))
        op = row.operator("mobility.plan_door", icon="MOD_BUILD")
        op.door, op.handle, op.goal = (o.name if o else "" for o in (d.door, d.handle, d.goal))
        shown = context.active_object.animation_data
        info = shown.action.get("mobility_door") if shown and shown.action else None
        if info is None or "tries" not in info:  # (a result baked before plans were kept)
            return
        box = layout.box()  # the door plan on show
        box.label(
            text="Found on try %d (%d walked) in %.0f ms, checked in %.0f ms"
            % (info["tries"], info["walked"], info["planning_ms"], info["check_ms"])
        )
        box.label(
            text="The %s hand holds '%s' from frame %d to %d"
            % ("left" if info["hand"] == "l" else "right", info["handle"], *info["held"])
        )
        for cause, n in json.loads(info["rejections"])[:REJECTIONS_SHOWN]:
            box.label(text="%d %s" % (n, cause), icon="X")


class MOBILITY_UL_cycles(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0):
        row = layout.row(align=True)
        row.label(text="%d" % (index + 1))
        for prop in ("stretch", "turn", "orientation"):
            row.prop(item, prop, text="", emboss=False)


class MOBILITY_PT_steps(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_steps"
    bl_label = "Steps"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        m = context.active_object.mobility
        d = m.deform
        layout = self.layout
        layout.prop(m, "use_cycle_list")
        if m.use_cycle_list:
            row = layout.row()
            row.template_list("MOBILITY_UL_cycles", "", m, "cycles", m, "cycle_index", rows=4)
            col = row.column(align=True)
            col.operator("mobility.cycle_add", text="", icon="ADD")
            col.operator("mobility.cycle_remove", text="", icon="REMOVE")
        else:
            layout.prop(m, "step_count")
            layout.label(text="Each cycle uses the Deform sliders")
        op = layout.operator("mobility.generate_steps", icon="MOD_ARRAY")
        op.use_cycle_list = m.use_cycle_list
        op.count = m.step_count
        op.stretch, op.turn, op.orientation = d.stretch, d.turn, d.orientation
        op.lock_plants, op.lean = d.lock_plants, d.lean
        op = layout.operator("mobility.steer", icon="PLAY")
        op.lean = d.lean


class MOBILITY_PT_coverage(_ArmatureSubPanel, bpy.types.Panel):
    bl_idname = "MOBILITY_PT_coverage"
    bl_label = "Coverage Maps"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        m = context.active_object.mobility
        layout = self.layout
        layout.prop(m, "map_cell")
        layout.prop(m, "map_lean", slider=True)
        layout.prop(m, "map_folder")
        row = layout.row(align=True)
        for kind, icon in (
            ("PLANAR", "MESH_GRID"),
            ("ORIENTATION", "ORIENTATION_GIMBAL"),
            ("VOLUME", "MESH_CUBE"),
        ):
            op = row.operator("mobility.coverage_map", text=kind.capitalize(), icon=icon)
            op.kind, op.cell, op.directory = kind, m.map_cell, m.map_folder
            op.lean = m.map_lean
        layout.label(text="Dark blue: fully valid; blues: IK or continuity errors;", icon="INFO")
        layout.label(text="green to red: 1 to 4+ frames with leg collisions")


class MOBILITY_UL_library(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0):
        row = layout.row(align=True)
        row.label(text=item.name, icon="ARMATURE_DATA")
        row.label(text="%s > %s, %d" % (item.first_support, item.last_support, item.step_count))


class MOBILITY_PT_library(bpy.types.Panel):
    bl_idname = "MOBILITY_PT_library"
    bl_label = "Library"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mobility"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        lib = context.scene.mobility_library
        layout = self.layout
        row = layout.row()
        row.template_list("MOBILITY_UL_library", "", lib, "entries", lib, "active_index", rows=4)
        col = row.column(align=True)
        col.operator("mobility.library_add", text="", icon="ADD")
        col.operator("mobility.library_remove", text="", icon="REMOVE")
        if 0 <= lib.active_index < len(lib.entries):
            entry = lib.entries[lib.active_index]
            box = layout.box()
            box.label(
                text="%s, frames %d-%d" % (entry.armature.name if entry.armature else "?",
                                           entry.frame_start, entry.frame_end)
            )  # fmt: skip
            box.label(
                text="Support: %s first, %s last (follows what ends on its first)"
                % (entry.first_support, entry.last_support)
            )
            box.label(text="%d dark-blue steps" % entry.step_count)
            refused = refused_after(lib, entry)
            if refused:
                box.label(text="Not followed by (a planted foot would slide):", icon="ERROR")
                for name, slide in refused.items():
                    box.label(text="  %s: %.0f mm" % (name, 1000 * slide))
        row = layout.row(align=True)
        row.operator("mobility.library_import", text="Import", icon="IMPORT")
        row.operator("mobility.library_export", text="Export", icon="EXPORT")
        layout.label(text="Plan to Target plans over the library when it has controllers")


classes = (
    MOBILITY_PT_main,
    MOBILITY_PT_bone_map,
    MOBILITY_PT_analysis,
    MOBILITY_PT_deform,
    MOBILITY_PT_follow,
    MOBILITY_PT_door,
    MOBILITY_UL_cycles,
    MOBILITY_PT_steps,
    MOBILITY_PT_coverage,
    MOBILITY_UL_library,
    MOBILITY_PT_library,
)
register, unregister = bpy.utils.register_classes_factory(classes)
