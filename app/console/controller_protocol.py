"""The protocol's steps as the experimenter (or the participant's screen) takes them (paper IV-B).

Each is one event of the participant's :class:`sessions.session.Session`, allowed exactly
when the protocol allows it: start, pause, resume and stop a phase, submit its survey, abort
the session, and the experimenter's notes on the session's timeline.
"""

from __future__ import annotations

from app.console.controller_core import ControllerCore
from app.console.state import ControlError, InvalidField, validate_survey
from sessions.protocol import TERMINAL_STATES, ProtocolError
from sessions.sensing import CameraLost


class ProtocolSteps(ControllerCore):
    """Phases, surveys, aborting and notes."""

    def start_phase(self, client_id: int) -> None:
        """Start the next phase: only with camera frames coming in (a phase without frames runs no steps)."""
        with self._lock:
            self._require(client_id, "start_phase")
            session = self._open_session()
            try:
                session.start_phase()
            except CameraLost as error:
                raise ControlError(f"{error}: check the camera") from None
            self.paused_by = None
            self._done(f"phase {session.status().current_phase} started")

    def pause(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "pause")
            self._pause("experimenter")

    def resume(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "resume")
            if self._open_session().camera_lost:
                raise ControlError("the camera is lost; the phase resumes when frames return")
            self._resume("resumed by the experimenter")

    def stop_phase(self, client_id: int) -> None:
        """End the phase before its time (the browser asked for a confirmation first); its survey opens."""
        with self._lock:
            self._require(client_id, "stop_phase")
            session = self._open_session()
            phase = session.status().current_phase
            session.stop_phase(reason="stopped by the experimenter")
            self.paused_by = None
            self._done(f"phase {phase} stopped by the experimenter; survey")

    def submit_survey(self, client_id: int, q1: int | float | str, q2: int | float | str, q3: str) -> None:
        """Store the survey of the phase just ended (IV-B Q1-Q3); the next phase opens."""
        with self._lock:
            self._require(client_id, "submit_survey")
            session = self._open_session()
            answers = validate_survey(q1, q2, q3, simulated=session.participant.simulated)
            phase = session.status().current_phase
            session.submit_survey(answers)
            done = "; session complete" if session.state in TERMINAL_STATES else ""
            by = " on the participant's screen" if client_id == self.roles.participant else ""
            self._done(f"survey of {phase} saved{by}{done}")

    def abort(self, client_id: int) -> None:
        """End the session early (the browser asked for a confirmation first); kept, marked aborted."""
        with self._lock:
            self._require(client_id, "abort")
            self._open_session().abort()
            self.paused_by = None
            self._done("session aborted by the experimenter (kept, marked aborted)")

    def add_note(self, client_id: int, text: str) -> str:
        """Stamp the experimenter's note on the session's timeline; returns how it was kept."""
        with self._lock:
            self._require(client_id, "add_note")
            session = self._open_session()
            try:
                note = session.add_note(text, author=f"experimenter, client {client_id}")
            except ProtocolError as error:
                raise InvalidField("Note", str(error)) from None
            ended = session.status().state in TERMINAL_STATES
            self._done(f"note at {note.time_s:.1f} s: {note.text[:60]}")
            return f"note kept at {note.time_s:.1f} s" + (" (after the end: in the database)" if ended else "")
