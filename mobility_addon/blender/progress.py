"""Progress of long operations: Blender's progress indicator and status-bar text, and work run
off the main thread for modal operators (Esc cancels).

``create_progress(context, label)`` wraps ``window_manager.progress_begin/update/end`` and the
status text around a block; the object it yields is the core's ``progress(done, total)``
callback. It touches bpy only from the main thread and works in background mode (no
workspace there, so no status text). ``BackgroundJob`` is the state machine a modal operator
delegates to: ``start`` in ``invoke``, ``step(event)`` in ``modal`` until it is no longer
running, then ``result`` or ``error``.
"""

from __future__ import annotations

import logging
import threading
from contextlib import contextmanager

import bpy

from ..core.errors import MobilityError

log = logging.getLogger(__name__)

RUNNING = "RUNNING"  # keep the modal handler (RUNNING_MODAL)
PASS = "PASS"  # not our event (PASS_THROUGH)
DONE = "DONE"
CANCELLED = "CANCELLED"
FAILED = "FAILED"


class CancelledError(Exception):
    """Raised inside the work at its next progress call once the user asked to cancel."""


class Progress:
    """The window manager's progress indicator and the status text of one long operation."""

    def __init__(self, context: bpy.types.Context, label: str, cancellable: bool = False):
        self.label = label
        self.cancellable = cancellable
        self.done, self.total = 0, 1
        self.cancel_requested = False
        self._wm = context.window_manager
        self._workspace = getattr(context, "workspace", None)  # None in background mode

    def begin(self) -> None:
        self._wm.progress_begin(0, 100)
        self.show()

    def __call__(self, done: int, total: int) -> None:
        """The core's progress callback, from any thread."""
        self.done, self.total = int(done), max(int(total), 1)
        if self.cancel_requested:
            raise CancelledError
        if threading.current_thread() is threading.main_thread():
            self.show()

    def show(self) -> None:
        """Update Blender's indicator and status text (main thread only)."""
        self._wm.progress_update(100 * self.done // self.total)
        if self._workspace is not None:
            hint = " (Esc to cancel)" if self.cancellable else ""
            self._workspace.status_text_set(
                "%s: %d of %d samples%s" % (self.label, self.done, self.total, hint)
            )

    def end(self) -> None:
        self._wm.progress_end()
        if self._workspace is not None:
            self._workspace.status_text_set(None)


@contextmanager
def create_progress(context: bpy.types.Context, label: str):
    """Progress shown around a block; ended however the block ends."""
    progress = Progress(context, label)
    progress.begin()
    try:
        yield progress
    finally:
        progress.end()


class BackgroundJob:
    """`work(progress)` on a worker thread; the modal operator feeds it its events.

    Esc cancels: the work stops at its next progress call and the job ends CANCELLED, even if
    the work had just finished, so a cancel never changes the scene. Any other exception in
    the work ends it FAILED with ``error`` set.
    """

    def __init__(self, work, label: str, interval: float = 0.1):
        self._work = work
        self.label = label
        self.interval = interval
        self.result = None
        self.error: BaseException | None = None
        self.progress: Progress | None = None
        self._thread: threading.Thread | None = None
        self._timer = None
        self._wm = None

    def start(self, context: bpy.types.Context) -> None:
        self._wm = context.window_manager
        self.progress = Progress(context, self.label, cancellable=True)
        self.progress.begin()
        self._timer = self._wm.event_timer_add(self.interval, window=context.window)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.result = self._work(self.progress)
        except CancelledError:
            pass
        except Exception as exc:  # any failure must reach the user as an error, not a cancel
            self.error = exc

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def step(self, event) -> str:
        """RUNNING, PASS, or the outcome DONE, CANCELLED or FAILED (the job is then ended)."""
        progress = self.progress
        if event.type == "ESC":
            progress.cancel_requested = True
        if event.type != "TIMER" and not progress.cancel_requested:
            return PASS
        progress.show()
        if self.running:
            return RUNNING
        self._wm.event_timer_remove(self._timer)
        progress.end()
        if self.error is not None:
            return FAILED
        if progress.cancel_requested or self.result is None:
            return CANCELLED
        return DONE


def clear_modal_ui(context: bpy.types.Context, timer, overlay) -> None:
    """What a modal operator added to the UI taken away again: its window timer, its viewport
    overlay (either may be None), the header text and the status text."""
    if timer is not None:
        context.window_manager.event_timer_remove(timer)
    if overlay is not None:
        overlay.remove()
    area = getattr(context, "area", None)
    if area is not None:
        area.header_text_set(None)
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(None)


class ModalJob:
    """A modal operator's state machine (steering, Preview Target): `step` takes one event
    through the subclass's `_step`; a failure removes the handlers (`cancel`) and is reported
    as one line, so the viewport is never left with a dead overlay."""

    label = "The job"  # as the failure's report names it

    def step(self, context: bpy.types.Context, event, report) -> set:
        """One modal event; returns the operator's result set."""
        try:
            return self._step(context, event, report)
        except Exception as exc:  # every failure still removes the handlers
            self.cancel(context)
            if isinstance(exc, MobilityError):
                report({"ERROR"}, str(exc))
            else:
                log.exception("%s failed", self.label)
                report({"ERROR"}, "%s failed: %s: %s" % (self.label, type(exc).__name__, exc))
            return {"CANCELLED"}

    def _step(self, context: bpy.types.Context, event, report) -> set:
        raise NotImplementedError

    def cancel(self, context: bpy.types.Context) -> None:
        raise NotImplementedError
