"""Operators: thin wrappers that read properties, call one function and report."""

from __future__ import annotations

import dataclasses
import logging
import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.bonemap import bone_map_from_json, bone_map_to_json, switch_path
from ..core.errors import MobilityError
from ..core.steering import SteerSettings
from ..core.stream import ChainSettings
from . import (
    analysis,
    coverage,
    deform,
    door,
    follow,
    library,
    plan,
    preview,
    progress,
    properties,
    steer,
    steps,
)

log = logging.getLogger(__name__)


def settings_from(props, settings_type, leave: tuple[str, ...] = ()):
    """A settings dataclass from the same-named properties of an operator: every field but the
    ones in `leave` (which keep their defaults) must be a property, so none is forgotten."""
    names = [f.name for f in dataclasses.fields(settings_type) if f.name not in leave]
    return settings_type(**{name: getattr(props, name) for name in names})


def _armature_poll(cls, context, need_action=False) -> bool:
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        cls.poll_message_set("Select an armature object")
        return False
    assigned = obj.animation_data is not None and obj.animation_data.action is not None
    if need_action and not (assigned or obj.mobility.action):
        cls.poll_message_set("The armature has no action assigned and no clip picked")
        return False
    return True


def _library_poll(cls, context) -> bool:
    if not context.scene.mobility_library.entries:
        cls.poll_message_set("The library is empty")
        return False
    return True


def _named_object(name: str, what: str = "target", required: bool = True):
    """The object called `name`; None for no name when it is not `required` (the function it
    goes to then says what it needs); MobilityError naming `what` when there is no such object."""
    if not name and not required:
        return None
    found = bpy.data.objects.get(name) if name else None
    if found is None:
        raise MobilityError(
            "No %s object named '%s'; pick one in the Mobility panel" % (what, name)
        )
    return found


def _report_failure(op, exc) -> set:
    log.info("%s refused: %s", op.bl_idname, exc)
    op.report({"ERROR"}, str(exc))
    return {"CANCELLED"}


def _start_job(op, context, make) -> set:
    """Run the background job `make()` builds as the operator's modal (its `modal` steps it);
    a MobilityError building it is the operator's error."""
    try:
        op._job = make()
    except MobilityError as exc:
        return _report_failure(op, exc)
    op._job.start(context)
    context.window_manager.modal_handler_add(op)
    return {"RUNNING_MODAL"}


class _ClipOperator:
    """An operator on the active armature's clip: it polls for an armature with a clip, runs
    `run(context)`, and reports a MobilityError from it as its error (nothing is changed)."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context, need_action=True)

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            self.run(context)
        except MobilityError as exc:
            return _report_failure(self, exc)
        return {"FINISHED"}


class MOBILITY_OT_analyze_clip(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.analyze_clip"
    bl_label = "Analyse Clip"
    bl_description = (
        "Map the legs, find the ground trajectory and its carrier, and store the "
        "analysis on the armature (the action is not changed)"
    )

    redetect: BoolProperty(
        name="Re-detect",
        description="Ignore the contact markers and the manual frame range on the action: detect "
        "the contacts and search the cycle again, replacing them",
        default=False,
    )

    def run(self, context: bpy.types.Context) -> None:
        analysis.analyze_object(context.active_object, self.report, redetect=self.redetect)


class MOBILITY_OT_guess_bone_map(bpy.types.Operator):
    bl_idname = "mobility.guess_bone_map"
    bl_label = "Guess Bone Map"
    bl_description = "Fill the bone map from the bone names and hierarchy, replacing it"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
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
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        bone_map = context.active_object.mobility.bone_map
        text = bone_map_to_json({**bone_map.as_dict(), **bone_map.controls_dict()})
        try:
            with open(bpy.path.abspath(self.filepath), "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as exc:
            self.report(
                {"ERROR"},
                "Cannot save the bone map to '%s' (%s); pick a folder you can write to"
                % (self.filepath, exc.strerror or exc),
            )
            return {"CANCELLED"}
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
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = context.active_object
        try:
            with open(bpy.path.abspath(self.filepath), encoding="utf-8") as f:
                mapping = bone_map_from_json(f.read())
        except UnicodeDecodeError:
            self.report(
                {"ERROR"},
                "Cannot load bone map: '%s' is not a text file (a preset is JSON, saved by Save "
                "Bone Map Preset)" % self.filepath,
            )
            return {"CANCELLED"}
        except OSError as exc:
            self.report(
                {"ERROR"}, "Cannot load bone map: '%s' (%s)" % (self.filepath, exc.strerror or exc)
            )
            return {"CANCELLED"}
        except MobilityError as exc:
            self.report({"ERROR"}, "Cannot load bone map: " + str(exc))
            return {"CANCELLED"}
        missing = sorted(
            b
            for b in ((switch_path(v) or (v,))[0] for v in mapping.values())
            if b not in obj.data.bones
        )
        if missing:
            self.report(
                {"ERROR"},
                "Preset names bones that '%s' does not have: %s" % (obj.name, ", ".join(missing)),
            )
            return {"CANCELLED"}
        obj.mobility.bone_map.assign(mapping)
        obj.mobility.bone_map.assign_controls(mapping)
        self.report({"INFO"}, "Loaded %d roles from %s" % (len(mapping), self.filepath))
        return {"FINISHED"}


class MOBILITY_OT_deform_clip(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.deform_clip"
    bl_label = "Deform Clip"
    bl_description = (
        "Stretch, turn and re-orient the clip's cycle, keep the feet planted, and "
        "bake the result into a new action (the source action is not changed)"
    )

    stretch: properties.stretch_property()
    turn: properties.turn_property()
    orientation: properties.orientation_property()
    keep_speed: properties.keep_speed_property()
    fix_feet: properties.fix_feet_property()
    lock_plants: properties.lock_plants_property()
    pivot_feet: properties.pivot_feet_property()
    lean: properties.lean_property()

    def run(self, context: bpy.types.Context) -> None:
        settings = settings_from(self, deform.DeformSettings)
        deform.deform_object(context.active_object, settings, self.report)


class MOBILITY_OT_add_root_motion(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.add_root_motion"
    bl_label = "Add Root Motion"
    bl_description = (
        "Bake the travel inferred for an in-place clip into a new action, the clip otherwise "
        "unchanged (the source action is not changed)"
    )

    def run(self, context: bpy.types.Context) -> None:
        deform.add_root_motion(context.active_object, self.report)


class MOBILITY_OT_plan_to_target(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.plan_to_target"
    bl_label = "Plan to Target"
    bl_description = (
        "Chain the fewest fully valid (dark-blue) steps that end on the target object's floor "
        "position facing its +Y axis, over the scene library's controllers when it has any "
        "(else the clip's own), and bake them into a new action"
    )

    target: StringProperty(
        name="Target", description="Object marking the end placement (its local +Y is the facing)"
    )

    def run(self, context: bpy.types.Context) -> None:
        target = _named_object(self.target)
        plan.plan_to_target(context.active_object, target, report=self.report)


class MOBILITY_OT_follow_curve(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.follow_curve"
    bl_label = "Follow Curve"
    bl_description = (
        "Walk along the curve from its first point in fully valid (dark-blue) cycles, each "
        "landing a stride ahead on it, and bake the walk into a new action; where the curve is "
        "sharper than the walk can turn, report where and by how much it strays"
    )

    curve: StringProperty(
        name="Curve", description="Bezier or poly curve object to walk along, from its first point"
    )

    def run(self, context: bpy.types.Context) -> None:
        curve = _named_object(self.curve, "curve", required=False)
        follow.follow_curve(context.active_object, curve, report=self.report)


class MOBILITY_OT_plan_door(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.plan_door"
    bl_label = "Open Door"
    bl_description = (
        "Plan a walk through the door to the goal: random paths through the handle's reach, "
        "walked in dark-blue cycles, kept when the body clears every mesh and a hand takes the "
        "handle; bake the walk with the arm on the handle, and the door's swing in its own action"
    )

    door: StringProperty(name="Door", description="Hinged door mesh (origin on the hinge)")
    handle: StringProperty(name="Handle", description="Object on the door the hand takes")
    goal: StringProperty(name="Goal", description="Object beyond the door where the walk ends")

    def run(self, context: bpy.types.Context) -> None:
        found = [
            _named_object(name, what, required=False)
            for what, name in (
                ("door", self.door),
                ("handle", self.handle),
                ("goal", self.goal),
            )
        ]
        with progress.create_progress(context, "Open Door, paths tried") as shown:
            door.plan_door(context.active_object, *found, report=self.report, progress=shown)


class MOBILITY_OT_step_to_target(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.step_to_target"
    bl_label = "Step to Target"
    bl_description = (
        "Deform the clip so that its end placement lands on the target object's "
        "floor position, facing its +Y axis, and bake it into a new action"
    )

    target: StringProperty(
        name="Target", description="Object marking the end placement (its local +Y is the facing)"
    )
    keep_speed: properties.keep_speed_property()
    go_nearest: BoolProperty(
        name="Go Nearest",
        description="When the target is out of reach, "
        "bake the nearest reachable placement instead of failing",
        default=False,
    )

    def run(self, context: bpy.types.Context) -> None:
        target = _named_object(self.target)
        deform.step_to_target(
            context.active_object, target, self.keep_speed, self.go_nearest, report=self.report
        )


class MOBILITY_OT_generate_steps(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.generate_steps"
    bl_label = "Generate Steps"
    bl_description = (
        "Chain cycles of the clip, each deformed by its own or a constant set of "
        "parameters, with blended joins and planted feet, into one new action"
    )

    count: IntProperty(
        name="Cycles",
        description="How many cycles to chain",
        default=4,
        min=1,
        max=steps.MAX_CYCLES,
    )
    stretch: properties.stretch_property("Path length added to every cycle")
    turn: properties.turn_property("Trajectory turn of every cycle, positive = left")
    orientation: properties.orientation_property(
        "Final orientation change of every cycle, positive = left"
    )
    use_cycle_list: BoolProperty(
        name="Per-Cycle List",
        description="Use the armature's "
        "per-cycle list (Mobility panel) instead of the constant "
        "parameters",
        default=False,
    )
    lock_plants: properties.lock_plants_property()
    lean: properties.lean_property()

    def run(self, context: bpy.types.Context) -> None:
        obj = context.active_object
        if self.use_cycle_list:
            schedule = [(c.stretch, c.turn, c.orientation) for c in obj.mobility.cycles]
            if not schedule:
                raise MobilityError(
                    "The per-cycle list is empty; add cycles in the Mobility panel (Steps) or "
                    "turn Per-Cycle List off"
                )
        else:
            schedule = [(self.stretch, self.turn, self.orientation)] * self.count
        settings = ChainSettings(lock_plants=self.lock_plants, lean=self.lean)
        steps.generate_steps(obj, schedule, settings, report=self.report)


class MOBILITY_OT_cycle_add(bpy.types.Operator):
    bl_idname = "mobility.cycle_add"
    bl_label = "Add Cycle"
    bl_description = "Add a cycle to the per-cycle list, copying the selected one"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        m = context.active_object.mobility
        new = m.cycles.add()
        if 0 <= m.cycle_index < len(m.cycles) - 1:
            old = m.cycles[m.cycle_index]
            new.stretch, new.turn, new.orientation = old.stretch, old.turn, old.orientation
        m.cycle_index = len(m.cycles) - 1
        return {"FINISHED"}


class MOBILITY_OT_cycle_remove(bpy.types.Operator):
    bl_idname = "mobility.cycle_remove"
    bl_label = "Remove Cycle"
    bl_description = "Remove the selected cycle from the per-cycle list"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not _armature_poll(cls, context):
            return False
        if not context.active_object.mobility.cycles:
            cls.poll_message_set("The per-cycle list is empty")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        m = context.active_object.mobility
        m.cycles.remove(m.cycle_index)
        m.cycle_index = min(m.cycle_index, len(m.cycles) - 1)
        return {"FINISHED"}


class MOBILITY_OT_library_add(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.library_add"
    bl_label = "Add to Library"
    bl_description = (
        "Add the active armature's analysed controller to the scene's library (its dark-blue "
        "steps computed now), or update it when the library has it already"
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not super().poll(context):
            return False
        if not context.active_object.mobility.analysis.valid:
            cls.poll_message_set("Analyse the clip first")
            return False
        return True

    def run(self, context: bpy.types.Context) -> None:
        library.add_entry(context.scene, context.active_object, self.report)


class MOBILITY_OT_library_remove(bpy.types.Operator):
    bl_idname = "mobility.library_remove"
    bl_label = "Remove from Library"
    bl_description = "Remove the selected controller from the scene's library"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name="Index", description="Library row to remove (-1: the selected one)",
                       default=-1)  # fmt: skip

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _library_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        lib = context.scene.mobility_library
        try:
            library.remove_entry(
                context.scene, lib.active_index if self.index < 0 else self.index, self.report
            )
        except MobilityError as exc:
            return _report_failure(self, exc)
        return {"FINISHED"}


class MOBILITY_OT_library_export(bpy.types.Operator, ExportHelper):
    bl_idname = "mobility.library_export"
    bl_label = "Export Library"
    bl_description = (
        "Write the scene's library to library.json, with the dark-blue parameter sets of each "
        "controller in a .npz beside it"
    )
    filename_ext = ".json"
    filter_glob: StringProperty(
        name="Filter", description="File filter", default="*.json", options={"HIDDEN"}
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _library_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            library.export_library(context.scene, bpy.path.abspath(self.filepath), self.report)
        except (MobilityError, OSError) as exc:
            return _report_failure(self, exc)
        return {"FINISHED"}


class MOBILITY_OT_library_import(bpy.types.Operator, ImportHelper):
    bl_idname = "mobility.library_import"
    bl_label = "Import Library"
    bl_description = (
        "Replace the scene's library with a library.json; each controller's armature and clip "
        "must be in this file"
    )
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".json"
    filter_glob: StringProperty(
        name="Filter", description="File filter", default="*.json", options={"HIDDEN"}
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not any(o.type == "ARMATURE" for o in bpy.data.objects):
            cls.poll_message_set("The file has no armature for the library's clips")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            library.import_library(context.scene, bpy.path.abspath(self.filepath), self.report)
        except (MobilityError, OSError, ValueError, KeyError) as exc:
            return _report_failure(self, exc)
        return {"FINISHED"}


class MOBILITY_OT_coverage_map(_ClipOperator, bpy.types.Operator):
    bl_idname = "mobility.coverage_map"
    bl_label = "Coverage Map"
    bl_description = (
        "Measure the quality over the whole parameter space and paint a "
        "coverage-quality map on the floor at the clip's start (Esc cancels)"
    )

    kind: EnumProperty(
        name="Kind",
        description="Which map to compute",
        items=(
            ("PLANAR", "Planar", "Stretch and turn, final orientation 0 (paper, Figure 3)"),
            (
                "ORIENTATION",
                "Orientation",
                "Share of valid final orientations per cell, -75 to +75 degrees (paper, Figure 4)",
            ),
            ("VOLUME", "Volume", "Planar layers stacked over the final orientation (Figure 6)"),
        ),
        default="PLANAR",
    )
    cell: FloatProperty(
        name="Cell Size",
        description="Map cell size; 0 derives it from the clip's path length",
        unit="LENGTH",
        subtype="DISTANCE",
        default=0.0,
        min=0.0,
        soft_max=0.2,
    )
    directory: StringProperty(
        name="Export Folder",
        description="Also write the map's .npz, .json and .png here (empty: no files)",
        subtype="DIR_PATH",
    )
    lean: properties.lean_property()

    _job = None

    def run(self, context: bpy.types.Context) -> None:
        with progress.create_progress(context, "Coverage map") as shown:
            coverage.coverage_map(
                context.active_object,
                context.scene,
                self.kind,
                self.directory or None,
                coverage.map_request(self.cell, self.lean),
                progress=shown,
                report=self.report,
            )

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        """In the UI the map is computed off the main thread, so Blender stays responsive
        and Esc cancels; the scene is only touched once it is done."""
        obj = context.active_object
        return _start_job(
            self,
            context,
            lambda: coverage.MapJob(obj, self.kind, self.cell, self.directory, self.lean),
        )

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return self._job.step(context, event, self.report)


class MOBILITY_OT_steer(bpy.types.Operator):
    bl_idname = "mobility.steer"
    bl_label = "Steer"
    bl_description = (
        "Walk the character live in the viewport: arrows turn and change the stride, A/D the "
        "final orientation, Space pauses, Enter bakes what was steered into a new action, "
        "Esc leaves everything as it was"
    )
    bl_options = {"REGISTER", "UNDO"}

    turn_step: FloatProperty(
        name="Turn Step",
        description="Turn per cycle added by each Left or Right press",
        subtype="ANGLE",
        default=math.radians(10.0),
        min=math.radians(0.5),
        max=math.radians(45.0),
    )
    stretch_step: FloatProperty(
        name="Stride Step",
        description="Path length per cycle added by each Up or Down press",
        unit="LENGTH",
        subtype="DISTANCE",
        default=0.1,
        min=0.005,
        soft_max=0.5,
    )
    orientation_step: FloatProperty(
        name="Orientation Step",
        description="Final orientation per cycle added by each A or D press",
        subtype="ANGLE",
        default=math.radians(10.0),
        min=math.radians(0.5),
        max=math.radians(45.0),
    )
    stay_valid: BoolProperty(
        name="Stay Valid",
        description="When the clip has a planar coverage map, refuse keys that would take the "
        "cycle's end out of its dark-blue (fully valid) region",
        default=True,
    )
    lean: properties.lean_property()

    _job = None

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _armature_poll(cls, context, need_action=True)

    def execute(self, context: bpy.types.Context) -> set[str]:
        """Without a window (``blender -b``, a script) there are no key presses to steer with."""
        self.report(
            {"ERROR"},
            "Steering is interactive: start it in the 3D viewport; in a script use "
            "mobility_cli.py steer --keys",
        )
        return {"CANCELLED"}

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        settings = settings_from(self, SteerSettings, leave=("limits",))
        chain = ChainSettings(lean=self.lean)
        obj, scene = context.active_object, context.scene
        return _start_job(self, context, lambda: steer.SteerJob(obj, scene, settings, chain=chain))

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return self._job.step(context, event, self.report)

    def cancel(self, context: bpy.types.Context) -> None:
        self._job.cancel(context)


class MOBILITY_OT_preview_target(bpy.types.Operator):
    bl_idname = "mobility.preview_target"
    bl_label = "Preview Target"
    bl_description = (
        "Show live, as you move the target object, where the feet of Step to Target or Plan "
        "to Target would land, the map cell's colour under the target and the report line; "
        "Enter bakes it, Esc leaves everything as it was"
    )
    bl_options = {"REGISTER", "UNDO"}

    target: StringProperty(
        name="Target", description="Object marking the end placement (its local +Y is the facing)"
    )
    mode: EnumProperty(
        name="Preview",
        description="Which result to preview",
        items=(
            ("STEP", "Step", "Step to Target: one deformed cycle, where the clip has it"),
            ("PLAN", "Plan", "Plan to Target: dark-blue steps from where the character stands"),
        ),
        default="STEP",
    )

    _job = None

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context, need_action=True)

    def execute(self, context):
        """Without a window (``blender -b``, a script) there is no target to move live."""
        self.report(
            {"ERROR"},
            "Preview Target is interactive: start it in the 3D viewport; in a script use "
            "Step to Target or Plan to Target (mobility_cli.py step-to / plan-to)",
        )
        return {"CANCELLED"}

    def invoke(self, context, event):
        obj = context.active_object

        def make():
            return preview.PreviewJob(obj, _named_object(self.target), self.mode)

        return _start_job(self, context, make)

    def modal(self, context, event):
        return self._job.step(context, event, self.report)

    def cancel(self, context):
        self._job.cancel(context)


classes = (
    MOBILITY_OT_analyze_clip,
    MOBILITY_OT_guess_bone_map,
    MOBILITY_OT_save_bone_map,
    MOBILITY_OT_load_bone_map,
    MOBILITY_OT_deform_clip,
    MOBILITY_OT_add_root_motion,
    MOBILITY_OT_plan_to_target,
    MOBILITY_OT_follow_curve,
    MOBILITY_OT_plan_door,
    MOBILITY_OT_step_to_target,
    MOBILITY_OT_generate_steps,
    MOBILITY_OT_cycle_add,
    MOBILITY_OT_cycle_remove,
    MOBILITY_OT_library_add,
    MOBILITY_OT_library_remove,
    MOBILITY_OT_library_export,
    MOBILITY_OT_library_import,
    MOBILITY_OT_coverage_map,
    MOBILITY_OT_steer,
    MOBILITY_OT_preview_target,
)
register, unregister = bpy.utils.register_classes_factory(classes)
