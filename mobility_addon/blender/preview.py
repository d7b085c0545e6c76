"""Preview Target (the ``mobility.preview_target`` operator's state machine): while the user moves
the target object, a window timer notices and shows what Step to Target or Plan to Target would
do there (``core.preview``): the feet's touch-downs and the map cell under the target in the
viewport, the report line in the header. Enter bakes it, Esc leaves everything as it was. Data
is looked up by name on every tick: undo replaces the RNA objects."""

from __future__ import annotations

import logging

import bpy
import numpy as np

from ..core.errors import MobilityError
from ..core.png import CLASS_COLOURS
from ..core.preview import PLAN, STEP, cell_under, plan_preview, step_preview
from ..core.rotations import affine_inverse
from . import analysis, heatmap
from .deform import step_to_target, target_placement
from .plan import JoinCheck, plan_steps, plan_to_target
from .progress import ModalJob, clear_modal_ui

POLL = 0.1  # s between looks at the target
BAKE_KEYS = ("RET", "NUMPAD_ENTER")
KEY_HELP = "Preview Target: move the target (G, R); Enter bakes, Esc leaves everything as it was"
log = logging.getLogger(__name__)


class TargetPreviewer:
    """Everything a preview is computed from, built once: the controller, the start frame the
    result lands in, the planner's steps (Plan) and the planar map, if any."""

    def __init__(self, obj, target_obj, mode: str):
        if mode not in (STEP, PLAN):
            raise MobilityError("unknown preview mode %r; use STEP or PLAN" % mode)
        if target_obj is None:
            raise MobilityError("No target: pick a target object (Deform > Target)")
        self.mode = mode
        self.controller = analysis.build_controller(obj).controller
        c = self.controller
        # Step to Target lands where the clip has its cycle; a plan starts where it stands
        self.origin = c.trajectory.matrices()[0] if mode == STEP else c.first_ground
        self.cells = heatmap.planar_cells(c.analysis.clip.name)
        self.sets, self.controllers = (), {}
        self.accept = None
        if mode == PLAN:
            self.sets, built = plan_steps(obj, c)
            followers = [b.controller for b in built]
            names = [s.name for s in self.sets]
            self.controllers = dict(zip(names, followers)) if built else {names[0]: c}
            # the bake's join check, so the plan shown is the plan baked
            self.accept = JoinCheck(c, followers, names)

    def cell(self, target_obj) -> int:
        if self.cells is None:
            return cell_under(None, None, None)
        grid, classes, matrix = self.cells
        local = affine_inverse(matrix) @ np.array([*target_obj.matrix_world.translation, 1.0])
        return cell_under(grid, classes, local[:2])

    def __call__(self, target_obj):
        """The preview (``core.preview.TargetPreview``) for the target where it is now."""
        wanted = target_placement(self.controller, target_obj, self.origin)
        if self.mode == STEP:
            return step_preview(self.controller, wanted, self.cell(target_obj))
        return plan_preview(wanted, self.sets, self.controllers, self.cell(target_obj), self.accept)

    def world(self, points: np.ndarray) -> np.ndarray:
        """Start-frame points (K, 3) in world space, on the floor the clip stands on."""
        return points @ self.origin[:3, :3].T + self.origin[:3, 3]


class PreviewJob(ModalJob):
    """The modal operator's state machine: a window timer looks at the target every POLL
    seconds and recomputes the preview when it moved; Enter bakes Step or Plan to Target, Esc
    ends with nothing changed. Every exit removes the timer, the overlay and the header text."""

    label = "Preview"

    def __init__(self, obj, target_obj, mode: str):
        self.previewer = TargetPreviewer(obj, target_obj, mode)
        self.object_name, self.target_name = obj.name, target_obj.name
        self.timer = self.overlay = None
        self.seen = None  # the target's matrix the preview is of
        self.preview = None

    def start(self, context) -> None:
        """Timer, overlay, header and the first preview; a failure half way removes them."""
        try:
            wm = context.window_manager
            self.timer = wm.event_timer_add(POLL, window=context.window)
            if not bpy.app.background:  # no gpu in the background
                from . import overlay

                self.overlay = overlay.PreviewOverlay(self.geometry)
                self.overlay.add()
            workspace = getattr(context, "workspace", None)
            if workspace is not None:
                workspace.status_text_set(KEY_HELP)
            self._refresh(context, bpy.data.objects[self.target_name])
        except Exception:
            self.cancel(context)
            raise

    def geometry(self):
        """(footprints (K, 3) world, target (3,) world, class colour RGBA or None) to draw."""
        p = self.preview
        if p is None:
            return np.zeros((0, 3)), None, None
        target = self.previewer.world(np.array([[*p.wanted[:2], 0.0]]))[0]
        colour = CLASS_COLOURS[p.cell] if p.colour_known else None
        return self.previewer.world(p.footprints), target, colour

    def _step(self, context, event, report) -> set:
        obj = bpy.data.objects.get(self.object_name)
        target = bpy.data.objects.get(self.target_name)
        if obj is None or target is None:
            self.cancel(context)
            gone = self.object_name if obj is None else self.target_name
            report({"WARNING"}, "'%s' is gone; preview stopped" % gone)
            return {"CANCELLED"}
        if event.type == "TIMER":
            self._refresh(context, target)
            return {"RUNNING_MODAL"}
        if any(getattr(event, m, False) for m in ("ctrl", "alt", "shift", "oskey")):
            return {"PASS_THROUGH"}  # Ctrl+Z, Shift+D ... stay Blender's
        if event.type == "ESC" and event.value == "PRESS":
            self.cancel(context)
            report({"INFO"}, "Preview cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type in BAKE_KEYS and event.value == "PRESS":
            self.cancel(context)
            if self.previewer.mode == STEP:
                done = step_to_target(obj, target)
            else:
                done = plan_to_target(obj, target)
            report({"INFO"}, done.describe())
            return {"FINISHED"}
        return {"PASS_THROUGH"}  # moving the target is Blender's own (G, R, the gizmo)

    def _refresh(self, context, target) -> None:
        seen = tuple(map(tuple, target.matrix_world))
        if seen != self.seen:
            self.seen, self.preview = seen, self.previewer(target)
        area = getattr(context, "area", None)
        if area is not None:
            area.header_text_set(self.preview.message)
        screen = getattr(context, "screen", None)
        for a in screen.areas if screen is not None else ():
            if a.type == "VIEW_3D":
                a.tag_redraw()

    def cancel(self, context) -> None:
        """Esc, a bake, a failure, or Blender ending the operator: no handlers left."""
        clear_modal_ui(context, self.timer, self.overlay)
        self.timer = self.overlay = None
