"""What stops or pauses a study without the experimenter's step: the emergency stop, and the loop thread's tick.

Any connected screen may press the emergency stop: the robot stops at once (before any lock
is taken), then the session ends (kept, marked aborted). The loop thread's tick runs a frame
of the running phase without the controller's lock (the session's own lock covers it) and
takes the lock only afterwards, to react: a phase is paused when no experimenter is
connected or the camera is lost (and resumed when frames return), a phase whose time is up
opens its survey, a full disk or the robot driver's own stop ends it; loop and callback
errors are kept for the status panel.
"""

from __future__ import annotations

from app.console.controller_core import ControllerCore
from app.console.state import ControlError, NotConnected, TickOutcome
from sessions.files import DiskFullError
from sessions.protocol import CALIBRATION, PAUSED, READY, RUNNING, SURVEY
from sessions.sensing import CameraLost


class SafetyWatch(ControllerCore):
    """The emergency stop and its release, the loop's tick, and errors kept for the panels."""

    def emergency_stop(self, client_id: int) -> None:
        """Any connected screen: stop the robot at once (before taking any lock), then end the session.
        Who pressed it is kept with the session."""
        if client_id not in self.roles.viewers and client_id != self.roles.experimenter:
            raise NotConnected("only a connected screen of this console can press the emergency stop")
        by = self.roles.label(client_id)
        session = self.session
        if session is not None:
            session.emergency_stop(by=by)
        with self._lock:
            self.emergency_stopped = True
            self.paused_by = None
            self._done(f"EMERGENCY STOP by {by}: robot stopped, session ended (kept, marked aborted)")

    def release_emergency_stop(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "release_emergency_stop")
            if not self.emergency_stopped:
                raise ControlError("the emergency stop is not engaged")
            self.emergency_stopped = False
            self._done("emergency stop released: a new participant can start")

    def tick(self) -> TickOutcome:
        """Called by the loop thread at the camera rate: one frame of the running phase.

        A running phase without an experimenter connected is paused (never run unwatched); while
        a phase is paused for a lost camera, it only checks whether frames came back; during the
        calibration and before each phase it reads a live preview frame (not recorded)."""
        session = self.session
        if session is None:
            return TickOutcome(False)
        state = session.status().state
        if state == RUNNING and self.roles.experimenter is None:
            with self._lock:
                if self._pause_without_experimenter():
                    self._done("no experimenter connected: phase paused")
            return TickOutcome(False)
        if state == RUNNING:
            try:
                ran = session.tick()
            except CameraLost:
                with self._lock:
                    self._camera_lost()
                return TickOutcome(False)
            except DiskFullError as error:  # the session ended its phase cleanly and is kept (sessions.disk_space)
                with self._lock:
                    self.last_error = str(error)
                    self._done(f"disk full: {error}")
                return TickOutcome(False)
            if session.robot_stopped and not self.emergency_stopped:  # the robot driver stopped the arm itself
                with self._lock:
                    self.emergency_stopped = True
                    self.paused_by = None
                    self._done(f"EMERGENCY STOP by the robot driver: {session.status().end_detail}")
            if session.status().state == SURVEY:
                with self._lock:
                    self._done(f"phase {session.status().current_phase} time is up; survey")
            return TickOutcome(ran)
        if state == PAUSED and self.paused_by == "camera" and session.probe_camera():
            with self._lock:
                if self.paused_by == "camera":
                    self._resume("frames returned: phase resumed")
                self._done("camera back")
        if state in (CALIBRATION, READY):
            return TickOutcome(False, session.camera_preview())
        return TickOutcome(False)

    def _camera_lost(self) -> None:
        session = self.session
        if session is not None and session.state == RUNNING:
            self._pause("camera")
        self._done("camera lost")

    def loop_failed(self, message: str) -> None:
        """The loop raised: keep the message and pause a running phase (not repeated 30 times a second)."""
        with self._lock:
            self.last_error = message
            session = self.session
            if session is not None and session.state == RUNNING:
                self._pause("error")
            self._done(f"error: {message}")

    def note_error(self, message: str) -> None:
        """Keep the last callback error for the status panel (set by the GUI's error guard)."""
        with self._lock:
            self.last_error = message
            self._done(f"error: {message}")
