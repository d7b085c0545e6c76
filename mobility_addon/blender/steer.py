"""Steer an analysed armature live (the ``mobility.steer`` operator's state machine) and bake
what was steered into ``<action> [steered]``; ``steer_headless`` runs the same session from a
key script. Data is looked up by name on every tick: undo replaces the RNA objects."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Matrix

from ..core.errors import MobilityError
from ..core.quality import IK_TOLERANCE
from ..core.steering import KEY_HELP, PAUSE, PoseBasis, SteeringSession, SteerSettings, ValidRegion
from ..core.stream import ChainSettings
from ..core.words import bake_report_type, count, shortfall_summary
from . import analysis, heatmap, keys
from .progress import ModalJob, clear_modal_ui
from .steps import starts

KIND = "steered"
# Real time one tick may catch up at most: after a slow redraw the character goes on from
# where it was instead of jumping ahead (as Blender's walk navigation clamps its time step).
MAX_TICK = 0.1  # s
EVENT_KEYS = {
    "LEFT_ARROW": "LEFT",
    "RIGHT_ARROW": "RIGHT",
    "UP_ARROW": "UP",
    "DOWN_ARROW": "DOWN",
    "A": "A",
    "D": "D",
    "SPACE": PAUSE,
}
BAKE_KEYS = ("RET", "NUMPAD_ENTER")
_TRANSFORMS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")
log = logging.getLogger(__name__)


def planar_region(controller) -> ValidRegion | None:
    """The dark-blue cells of the clip's planar map in "Mobility Maps", if there is one."""
    found = heatmap.planar_cells(controller.analysis.clip.name)
    return None if found is None else ValidRegion.of(*found[:2])


def _transforms(owner) -> dict:
    return {p: tuple(getattr(owner, p)) for p in _TRANSFORMS}


def _set_transforms(owner, values: dict) -> None:
    for prop, value in values.items():
        setattr(owner, prop, value)


class PoseWriter:
    """Writes a streamed frame onto the armature: every bone's matrix_basis in one call, and
    the object's matrix when it carries the trajectory."""

    def __init__(self, obj, controller):
        sk = controller.clip.skeleton
        self.basis = PoseBasis(sk)
        order = np.array([sk.index(pb.name) for pb in obj.pose.bones])
        # the pose bones' order, when it is not the skeleton's
        self.order = None if np.array_equal(order, np.arange(len(sk.names))) else order
        self.carry_object = controller.analysis.carrier == "OBJECT"

    def __call__(self, obj, pose) -> None:
        basis = self.basis(pose.world, pose.object_matrix)
        if self.order is not None:
            basis = basis[self.order]
        flat = np.ascontiguousarray(basis.swapaxes(-1, -2), dtype=np.float32).ravel()
        obj.pose.bones.foreach_set("matrix_basis", flat)  # column-major, as Blender stores it
        if self.carry_object:
            obj.matrix_world = Matrix(pose.object_matrix.tolist())
        obj.update_tag()


@dataclass(frozen=True)
class SteerResult:
    action: object
    frames: int
    presses: int
    max_shortfall: float
    shortfall_frames: int
    refused: tuple = ()  # (frame, key, why) of the presses refused

    def describe(self) -> str:
        ik = shortfall_summary(self.max_shortfall, self.shortfall_frames)
        text = "Baked '%s': %d frames steered with %s %s; %s" % (
            self.action.name,
            self.frames,
            "%d key press%s" % (self.presses, "" if self.presses == 1 else "es"),
            starts(self.action),
            ik,
        )
        if self.refused:
            frame, key, why = self.refused[0]
            text += "; %s refused (first: %s after frame %d, %s)" % (
                count(len(self.refused), "key"),
                key,
                frame,
                why,
            )
        return text

    def refusal_lines(self) -> list[str]:
        """One line per key refused: which, at which frame, why."""
        return ["refused %s at frame %d: %s" % (key, f, why) for f, key, why in self.refused]


def bake_session(obj, session: SteeringSession, source_name: str | None = None) -> SteerResult:
    """Bake the session's frames into a new action ``<source> [steered]`` on `obj`."""
    source, slot, _ = analysis.source_action(obj)
    if source_name is not None and source.name != source_name:
        raise MobilityError(
            "the clip of '%s' changed while steering (now '%s'); nothing was baked"
            % (obj.name, source.name)
        )
    controller = session.controller
    parts = session.motion()
    t = len(parts["world"])
    motion = keys.Motion(frames=controller.first_frame + np.arange(t, dtype=float), **parts)
    built = analysis.BuiltController(controller, source, slot)
    action = keys.bake(obj, built, motion, KIND, list(range(len(controller.clip.skeleton.names))))
    action["mobility_keys"] = ",".join("%d:%s" % p for p in session.presses)
    shortfall = parts["shortfall"]
    tolerance = IK_TOLERANCE * controller.analysis.size_factor
    result = SteerResult(
        action,
        t,
        len(session.presses),
        float(shortfall.max()),
        int(np.any(shortfall > tolerance, axis=-1).sum()),
        tuple(session.refused),
    )
    log.info("%s; keys %s", result.describe(), action["mobility_keys"])
    return result


def new_session(obj, settings: SteerSettings, chain: ChainSettings = ChainSettings()):
    """A steering session of the armature's controller, from where the character stands on
    the clip's first frame; `chain` holds the streamer's settings (the lean into turns, say)."""
    controller = analysis.build_controller(obj).controller
    region = planar_region(controller)
    return SteeringSession(controller, settings, region, chain, controller.first_ground)


def steer_headless(
    obj, events, frames: int, settings=SteerSettings(), report=None, chain=ChainSettings()
):
    """What steering with `events` [(frame, key)] for `frames` frames bakes (see the CLI)."""
    session = new_session(obj, settings, chain).run(events, frames)
    result = bake_session(obj, session)
    if report is not None:
        report(bake_report_type(result.shortfall_frames), result.describe())
    return result


class SteerJob(ModalJob):
    """The modal operator's state machine: a window timer at the scene's frame rate advances
    the session by the whole frames of real time elapsed (clamped) and writes the pose; keys
    steer; Enter bakes, Esc restores the pose as it was. Every exit removes the timer, the
    overlay and the header text."""

    label = "Steering"

    def __init__(
        self, obj, scene, settings: SteerSettings, clock=time.perf_counter, chain=ChainSettings()
    ):
        self.session = new_session(obj, settings, chain)
        self.object_name = obj.name
        self.source_name = analysis.source_action(obj)[0].name
        self.fps = scene.render.fps / scene.render.fps_base
        self.clock = clock
        self.write = PoseWriter(obj, self.session.controller)
        self.saved = (
            _transforms(obj),
            {pb.name: _transforms(pb) for pb in obj.pose.bones},
        )
        self.timer = self.overlay = None
        self.last = 0.0
        self.owed = 0.0  # frames of real time not yet produced

    def start(self, context) -> None:
        """Timer, overlay, status text and frame 0; a failure half way removes them again."""
        try:
            wm = context.window_manager
            self.timer = wm.event_timer_add(1.0 / self.fps, window=context.window)
            if not bpy.app.background:  # no gpu in the background
                from . import overlay

                self.overlay = overlay.SteerOverlay(self.session.overlay)
                self.overlay.add()
            workspace = getattr(context, "workspace", None)
            if workspace is not None:
                workspace.status_text_set(KEY_HELP)
            self.last = self.clock()
            self._produce(context, bpy.data.objects[self.object_name], 1)
        except Exception:
            self.cancel(context)
            raise

    def _step(self, context, event, report) -> set:
        obj = bpy.data.objects.get(self.object_name)
        if obj is None or obj.type != "ARMATURE":
            self._close(context)
            report({"WARNING"}, "'%s' is gone; steering stopped" % self.object_name)
            return {"CANCELLED"}
        kind = event.type
        if kind == "TIMER":
            now = self.clock()
            elapsed, self.last = min(now - self.last, MAX_TICK), now
            if not self.session.paused:
                self.owed += elapsed * self.fps
                count = int(self.owed + 1e-6)  # 1/fps ticks, up to rounding
                self.owed -= count
                if count:
                    self._produce(context, obj, count)
            return {"RUNNING_MODAL"}
        if any(getattr(event, m, False) for m in ("ctrl", "alt", "shift", "oskey")):
            return {"PASS_THROUGH"}  # Ctrl+Z, Shift+A ... stay Blender's
        if kind == "ESC" and event.value == "PRESS":
            self.cancel(context)
            report({"INFO"}, "Steering cancelled; nothing was changed")
            return {"CANCELLED"}
        if kind in BAKE_KEYS and event.value == "PRESS":
            self._restore(obj)  # the bake records unkeyed channels as the user left them
            result = bake_session(obj, self.session, self.source_name)
            self._close(context)
            report(bake_report_type(result.shortfall_frames), result.describe())
            return {"FINISHED"}
        if kind in EVENT_KEYS:
            if event.value == "PRESS":  # a held key repeats its press
                self.session.press(EVENT_KEYS[kind])
                self._show(context)
            return {"RUNNING_MODAL"}
        return {"PASS_THROUGH"}

    def _produce(self, context, obj, count: int) -> None:
        new = self.session.advance(count)
        if new:
            self.write(obj, new[-1])
        self._show(context)

    def _show(self, context) -> None:
        area = getattr(context, "area", None)
        if area is not None:
            area.header_text_set(self.session.status())
        screen = getattr(context, "screen", None)
        for a in screen.areas if screen is not None else ():
            if a.type == "VIEW_3D":
                a.tag_redraw()

    def _restore(self, obj) -> None:
        own, bones = self.saved
        _set_transforms(obj, own)
        for name, values in bones.items():
            pb = obj.pose.bones.get(name)
            if pb is not None:
                _set_transforms(pb, values)
        obj.update_tag()

    def _close(self, context) -> None:
        clear_modal_ui(context, self.timer, self.overlay)
        self.timer = self.overlay = None

    def cancel(self, context) -> None:
        """Esc, a failure, or Blender ending the operator: the pose as it was, no handlers."""
        obj = bpy.data.objects.get(self.object_name)
        if obj is not None:
            self._restore(obj)
        self._close(context)
