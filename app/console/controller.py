"""The console's own rules over a study session: who may change it, and the form values.

Pure state and rules, no viser: the GUI callbacks only hand the acting client's id and the
form values to one of these methods, which validates them and calls the operation of the
participant's :class:`sessions.session.Session`. What the session allows is the protocol's
``allowed_events`` (paper IV-B); the console adds only what happens between sessions
(registering the next participant, choosing the camera and robot) and the calibration
wizard's steps, which run while the protocol's calibration is open.

Roles (app.console.roles): one experimenter, at most one participant's screen, observers;
every connected screen may press the emergency stop. A running phase pauses when no
experimenter is connected (and resumes only when an experimenter resumes it), and when the
camera is lost (resumed when frames return, unless paused by hand). Taking the experimenter
role during a session is deliberate and logged with the session as a note, as is who
pressed the emergency stop. The emergency stop stops the robot at once and ends the session
(kept, marked aborted); a new participant can start once the experimenter releases it.

Locks (docs/architecture.md): this controller's lock guards the roles, the flags, the event
log and which session is open; it is taken before the session's lock, never after it. The
loop thread calls :meth:`ConsoleController.tick` without it (the session's own lock covers
the tick) and takes it only afterwards, to react.

The controller is one class assembled from one class per concept, all over the state and the
lock of ``controller_core``: ``controller_roles`` (screens joining, leaving, taking roles),
``controller_registration`` (between sessions: sources, the next participant),
``controller_calibration`` (the wizard's steps), ``controller_protocol`` (phases, surveys,
aborting, notes) and ``controller_safety`` (the emergency stop, the loop thread's tick).
What the panels read (the status snapshot, the PSR panel) is here. The errors and the
status type are app.console.state's, and importable from here as well.
"""

from __future__ import annotations

from app.console.controller_calibration import CalibrationSteps
from app.console.controller_protocol import ProtocolSteps
from app.console.controller_registration import Registration
from app.console.controller_roles import RoleControl
from app.console.controller_safety import SafetyWatch
from app.console.state import SETUP, ControlError, ControllerStatus, InvalidField, NotConnected, NotExperimenter
from sessions.protocol import PAUSED
from sessions.views import PsrSnapshot

__all__ = ["SETUP", "ConsoleController", "ControlError", "ControllerStatus", "InvalidField", "NotConnected", "NotExperimenter"]


class ConsoleController(RoleControl, Registration, CalibrationSteps, ProtocolSteps, SafetyWatch):
    """Roles, validation and the study's sessions, one participant at a time, in ``data_dir``.

    The store is opened (and sessions killed mid-run are recovered: sessions.recovery) when
    the console starts.
    """

    # ----- what the panels read ----------------------------------------------------
    def psr_snapshot(self) -> PsrSnapshot | None:
        """The PSR panel's content (read under the session's lock: the loop cannot change the learner meanwhile)."""
        session = self.session
        return None if session is None else session.psr_snapshot()

    def status(self) -> ControllerStatus:
        with self._lock:
            session = self.session
            s = None if session is None else session.status()
            answers = None if s is None else s.suggested_answers
            next_id, next_order = self._next_setup
            phase_number = 0 if s is None or s.current_phase is None else s.phase_order.index(s.current_phase) + 1
            return ControllerStatus(
                state=SETUP if s is None else s.state,
                experimenter_id=self.roles.experimenter,
                participant_screen_id=self.roles.participant,
                session=s,
                participant_id=None if s is None else s.participant_id,
                phase_order=() if s is None else s.phase_order,
                current_phase=None if s is None else s.current_phase,
                phase_number=phase_number,
                phase_elapsed_s=0.0 if s is None else s.phase_elapsed_s,
                phase_length_s=self.phase_seconds if s is None or s.phase_length_s is None else s.phase_length_s,
                session_clock_s=0.0 if s is None else s.now_s,
                steps_in_phase=0 if s is None else s.steps_in_phase,
                emergency_stopped=self.emergency_stopped,
                camera_lost=False if s is None else s.camera_lost,
                paused_by=self.paused_by if s is not None and s.state == PAUSED else None,
                end_detail="" if s is None else s.end_detail,
                allowed=self._allowed(),
                events=tuple(self._events[-8:]),
                last_error=self.last_error,
                suggested_survey=None if answers is None else (answers.q1, answers.q2, answers.q3 or "(simulated participant)"),
                next_participant_id=next_id,
                next_phase_order=next_order,
                recent_sessions=self._recent,
                robot=self.robot,
                camera=self.camera,
                robot_driver=self.robot_driver,
            )

    def close(self) -> None:
        """Close the open session (flushes storage and recording), then the store."""
        with self._lock:
            self._closed = True
        try:
            if self.session is not None:
                self.session.close()
        finally:
            self.store.close()
