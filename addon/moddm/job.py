"""The one generation that runs in the background (a worker thread that never touches bpy) and what the panel shows
of it. Its state lives here, not in the Scene, so undo cannot reset the panel while the worker keeps going: undo
cancels the job instead (the result would be keyed onto a scene the user went back from)."""
import threading
import time

import bpy
from bpy.app.handlers import persistent

from .native import ModdmError

_current = None


class GenerationJob:
    """Runs `work(progress)` (native generation) on a worker thread."""

    def __init__(self, work, total_steps):
        self.work = work
        self.done_steps, self.total_steps = 0, total_steps
        self.cancelled, self.cancel_reason = False, ""
        self.result, self.error = None, None
        self.started, self.first_step = time.perf_counter(), None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _progress(self, done, total):
        if self.first_step is None:
            self.first_step = (time.perf_counter(), done)
        self.done_steps, self.total_steps = done, total
        return not self.cancelled

    def _run(self):
        try:
            self.result = self.work(self._progress)
        except ModdmError as error:
            self.error = str(error)

    def cancel(self, reason):
        if not self.cancelled:
            self.cancelled, self.cancel_reason = True, reason

    @property
    def fraction(self):
        return min(1.0, self.done_steps / max(self.total_steps, 1))

    def seconds_left(self):
        """Estimated from the pace since the first step (the model load before it is no guide), or None."""
        if self.first_step is None or self.done_steps <= self.first_step[1]:
            return None
        began, done = self.first_step
        pace = (time.perf_counter() - began) / (self.done_steps - done)
        return pace * (self.total_steps - self.done_steps)

    def status(self, percent=True):
        """One line: what it does, its percentage (percent=False: for a bar that shows it), the time left when
        known."""
        if self.cancelled:
            return "Cancelling"
        if self.first_step is None:
            return "Loading model"
        left = self.seconds_left()
        return "Generating" + (f" {self.fraction:.0%}" if percent else "") + \
            (f", {left:.0f} s left" if left is not None else "")

    def outcome(self):
        """None while the worker runs; then ('cancelled' | 'failed', message) or ('done', result). A job cancelled
        after its worker finished still yields nothing to key."""
        if self.thread.is_alive():
            return None
        if self.cancelled:
            return 'cancelled', f"generation cancelled ({self.cancel_reason}); nothing was keyed"
        if self.error is not None:
            return 'failed', self.error
        return 'done', self.result


def current():
    """The job that runs (or has finished but not been taken by its operator yet), or None."""
    return _current


def refuse_while_running():
    if _current is not None:
        raise ModdmError("a generation is already running: wait for it or press Esc in the 3D view to cancel it")


def start(work, total_steps):
    global _current
    refuse_while_running()
    _current = GenerationJob(work, total_steps)
    _current.thread.start()
    return _current


def finish(job):
    """The job's operator is done with it: the panel goes back to idle and another job may start."""
    global _current
    if _current is job:
        _current = None


@persistent
def _cancel_on_undo(*_args):
    if _current is not None:
        _current.cancel("undo during a generation cancels it")


def register():
    for handlers in (bpy.app.handlers.undo_pre, bpy.app.handlers.redo_pre):
        handlers.append(_cancel_on_undo)


def unregister():
    for handlers in (bpy.app.handlers.undo_pre, bpy.app.handlers.redo_pre):
        if _cancel_on_undo in handlers:
            handlers.remove(_cancel_on_undo)
