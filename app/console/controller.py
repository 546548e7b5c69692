"""The console's session controller: who may change the session, and which change is allowed when.

Pure state and rules, no viser: the GUI callbacks only hand the acting client's id and the
form values to one of these methods. A study session follows the paper's protocol (IV-B):
a participant, a calibration, then each phase followed by its survey. The controller keeps
no second copy of that protocol: its state is the backend's (``sessions.session.Session``),
and every allowed change is forwarded to the backend, which does the work (protocol, loop,
storage, recording).

Roles: exactly one connected client is the experimenter (the first verified client, or
whoever takes the free role); everyone else observes read-only. A phase is paused
automatically when the camera is lost and resumed when frames return, unless the
experimenter paused it by hand. The emergency stop stops the robot at once and ends the
session (kept, marked aborted); a new participant can start once it is released.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from app.console.backend import ConsoleBackend, ConsoleState, PsrSnapshot, SessionSetup
from app.console.rules import (  # noqa: F401 (the errors are re-exported for the forms and the tests)
    ALLOWED, PHASE_NAMES, ControlError, InvalidField, NotExperimenter, allowed_actions, validate_participant_id,
    validate_survey,
)
from app.errors import USER_ERRORS
from sessions.protocol import CONSENT_TIERS
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord

@dataclass
class ControllerStatus:
    """A consistent snapshot of the controller for the panels (copied under the lock)."""

    state: ConsoleState
    experimenter_id: int | None
    participant_screen_id: int | None
    participant_id: str | None
    phase_order: tuple[str, ...]
    current_phase: str | None
    phase_elapsed_s: float  # [s] loop time run in the phase (pauses do not count)
    phase_length_s: float  # [s]
    emergency_stopped: bool
    camera_lost: bool
    paused_by: str | None  # "experimenter", "camera", "error"
    allowed: frozenset[str]
    events: tuple[tuple[float, str], ...]
    last_error: str | None
    suggested_survey: tuple[int, int, str] | None  # a simulated participant's own answers


@dataclass
class SessionController:
    """Roles, validation and the protocol's transitions, forwarded to ``backend``."""

    backend: ConsoleBackend
    clock: Callable[[], float] = time.monotonic
    on_change: Callable[[], None] | None = None  # called after every accepted change
    _lock: threading.RLock = field(default_factory=threading.RLock, init=False, repr=False)

    def __post_init__(self) -> None:
        self.experimenter_id: int | None = None
        self.participant_screen_id: int | None = None  # a browser that may answer the survey only
        self.emergency_stopped = False
        self.camera_lost = False
        self.paused_by: str | None = None
        self.last_error: str | None = None
        self._preparing = False  # a participant's loop is being built
        self.phase_serial = 0  # counts phase starts, so watchers can tell a new phase began
        self._events: list[tuple[float, str]] = []
        self._started_at = self.clock()

    @property
    def state(self) -> ConsoleState:
        return self.backend.state()

    # ----- roles -----------------------------------------------------------------
    def claim_experimenter(self, client_id: int) -> bool:
        """Give ``client_id`` the experimenter role if nobody holds it; True if it now holds it."""
        with self._lock:
            if self.experimenter_id is None:
                self.experimenter_id = client_id
                self._log(f"client {client_id} is the experimenter")
                self._changed()
            return self.experimenter_id == client_id

    def release_client(self, client_id: int) -> None:
        """A client left: free the experimenter role if it held it (the session keeps running)."""
        with self._lock:
            if self.experimenter_id == client_id:
                self.experimenter_id = None
                self._log(f"experimenter (client {client_id}) left; the role is free")
                self._changed()
            if self.participant_screen_id == client_id:
                self.participant_screen_id = None
                self._done(f"the participant's screen (client {client_id}) left")

    def is_experimenter(self, client_id: int) -> bool:
        with self._lock:
            return self.experimenter_id == client_id

    def claim_participant_screen(self, client_id: int) -> bool:
        """A second browser for the participant: it may answer the survey, nothing else."""
        with self._lock:
            if self.participant_screen_id is None and client_id != self.experimenter_id:
                self.participant_screen_id = client_id
                self._done(f"client {client_id} is the participant's screen (survey)")
            return self.participant_screen_id == client_id

    def _require(self, client_id: int, action: str) -> None:
        survey_by_participant = action == "submit_survey" and client_id == self.participant_screen_id
        if self.experimenter_id != client_id and not survey_by_participant:
            raise NotExperimenter("only the experimenter's browser can change the session")
        state = self.state
        if state not in ALLOWED[action]:
            raise ControlError(f"cannot {action.replace('_', ' ')} while the session is {state.value}")

    # ----- protocol transitions ---------------------------------------------------
    def choose_sources(self, client_id: int, camera: str, robot: str) -> None:
        """Choose the camera source and robot for the next participant."""
        with self._lock:
            self._require(client_id, "choose_sources")
            try:
                self.backend.choose_sources(camera, robot)
            except USER_ERRORS as error:
                raise InvalidField("Robot", str(error)) from None
            self._done(f"camera {camera}, robot {robot} for the next participant")

    def new_participant(self, client_id: int, participant_id: str, consent: str, phase_order: tuple[str, ...]) -> None:
        """Register a participant and open the calibration (IV-B: a calibration per person).

        The loop is built (seconds: the embedded default calibrates its simulated person)
        without holding the lock, so every browser stays live meanwhile.
        """

        def check() -> SessionSetup:
            self._require(client_id, "new_participant")
            if self.emergency_stopped:
                raise ControlError("release the emergency stop first")
            pid = validate_participant_id(participant_id)
            if consent not in CONSENT_TIERS:
                raise InvalidField("Consent tier", f"choose one of {', '.join(CONSENT_TIERS)}")
            if sorted(phase_order) != sorted(PHASE_NAMES):
                raise InvalidField("Phase order", f"must contain each of {', '.join(PHASE_NAMES)} once")
            return SessionSetup(pid, consent, tuple(phase_order))

        with self._lock:
            setup = check()
            if self._preparing:
                raise ControlError("a participant is being prepared already")
            self._preparing = True
            self._done(f"preparing participant {setup.participant_id}...")
        try:
            try:
                loop = self.backend.build_loop(setup)
            except USER_ERRORS as error:  # e.g. the chosen camera does not open
                raise ControlError(f"the session could not start: {error}") from None
            with self._lock:
                setup = check()  # nothing changed meanwhile (the role, the state, an emergency stop)
                self.backend.new_participant(setup, loop)
                self.last_error = None
                self._done(f"participant {setup.participant_id} ({consent}): {' then '.join(phase_order)}")
        finally:
            self._preparing = False

    def set_marker_colour(self, client_id: int, rgb: tuple[int, ...]) -> str:
        """Calibration step 1 (III-A): the wrist marker's colour; returns the feedback to show."""
        with self._lock:
            self._require(client_id, "set_marker_colour")
            if len(rgb) != 3 or not all(0 <= int(c) <= 255 for c in rgb):
                raise InvalidField("Marker colour", "give red, green and blue from 0 to 255")
            feedback = self.backend.set_marker_colour((int(rgb[0]), int(rgb[1]), int(rgb[2])))
            self._done(f"calibration: marker colour {tuple(int(c) for c in rgb)}")
            return feedback

    def record_gesture(self, client_id: int, gesture: str) -> str:
        """Calibration step 2: record examples of one gesture; returns the per-class feedback."""
        with self._lock:
            self._require(client_id, "record_gesture")
            if gesture not in BEHAVIOURS:
                raise InvalidField("Gesture", f"choose one of {', '.join(BEHAVIOURS)}")
            feedback = self.backend.record_gesture(gesture)
            self._done(f"calibration: recorded {gesture}")
            return feedback

    def finish_calibration(self, client_id: int) -> str:
        with self._lock:
            self._require(client_id, "finish_calibration")
            feedback = self.backend.finish_calibration()
            self._done("calibration done")
            return feedback

    def start_phase(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "start_phase")
            self.backend.start_phase()
            self.phase_serial += 1
            self.paused_by = None
            self._done(f"phase {self.backend.current_phase()} started")

    def pause(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "pause")
            self._pause("experimenter")

    def resume(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "resume")
            if self.camera_lost:
                raise ControlError("the camera is lost; the phase resumes when frames return")
            self._resume("resumed by the experimenter")

    def stop_phase(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "stop_phase")
            phase = self.backend.current_phase()
            self.backend.stop_phase()
            self.paused_by = None
            self._done(f"phase {phase} stopped by the experimenter; survey")

    def submit_survey(self, client_id: int, q1: int | float, q2: int | float, q3: str) -> None:
        """Store the survey of the phase just ended (IV-B Q1-Q3); the next phase opens."""
        with self._lock:
            self._require(client_id, "submit_survey")
            answers = validate_survey(q1, q2, q3)
            phase = self.backend.current_phase()
            self.backend.submit_survey(*answers)
            self._done(f"survey of {phase} saved" + ("; session complete" if self.state is ConsoleState.FINISHED else ""))

    def abort(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "abort")
            self.backend.abort()
            self.paused_by = None
            self._done("session aborted by the experimenter (kept, marked aborted)")

    # ----- safety and the camera ---------------------------------------------------
    def emergency_stop(self, client_id: int) -> None:
        """Stop the robot at once (before taking any lock), then end the session."""
        if self.experimenter_id != client_id:
            raise NotExperimenter("only the experimenter's browser can change the session")
        self.backend.emergency_stop_now()
        with self._lock:
            self.emergency_stopped = True
            self.paused_by = None
            self._done("EMERGENCY STOP: robot stopped, session ended (kept, marked aborted)")

    def release_emergency_stop(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "release_emergency_stop")
            if not self.emergency_stopped:
                raise ControlError("the emergency stop is not engaged")
            self.emergency_stopped = False
            self._done("emergency stop released: a new participant can start")

    def tick(self) -> tuple[FrameRecord | None, StepRecord | None] | None:
        """Called by the loop at the camera rate: one frame of the running phase, else None.

        While the phase is paused for a lost camera, it only checks whether frames came back;
        during the calibration it returns live preview frames (no step).
        """
        with self._lock:
            state = self.state
            if state is ConsoleState.RUNNING:
                result = self.backend.tick()
                if result is None:  # the session ended the phase by itself (its time is up)
                    if self.state is ConsoleState.SURVEY:
                        self._done(f"phase {self.backend.current_phase()} time is up; survey")
                    return None
                frame, _ = result
                if frame is None:
                    self._camera(False)
                elif self.state is ConsoleState.SURVEY:
                    self._done(f"phase {self.backend.current_phase()} time is up; survey")
                return result
            if state is ConsoleState.PAUSED and self.paused_by == "camera" and self.backend.probe_camera():
                self._camera(True)
            if state is ConsoleState.CALIBRATION:
                preview = self.backend.preview_frame()
                return None if preview is None else (preview, None)
            return None

    def _camera(self, frames_arrive: bool) -> None:
        if not frames_arrive and not self.camera_lost:
            self.camera_lost = True
            if self.state is ConsoleState.RUNNING:
                self._pause("camera")
            self._done("camera lost")
        elif frames_arrive and self.camera_lost:
            self.camera_lost = False
            if self.state is ConsoleState.PAUSED and self.paused_by == "camera":
                self._resume("frames returned: phase resumed")
            self._done("camera back")

    def loop_failed(self, message: str) -> None:
        """The loop raised: keep the message and pause a running phase (not repeated 30 times a second)."""
        with self._lock:
            self.last_error = message
            if self.state is ConsoleState.RUNNING:
                self._pause("error")
            self._done(f"error: {message}")

    def note_error(self, message: str) -> None:
        """Keep the last callback error for the status panel (set by the GUI's error guard)."""
        with self._lock:
            self.last_error = message
            self._done(f"error: {message}")

    # ----- reading -----------------------------------------------------------------
    def psr_snapshot(self) -> PsrSnapshot | None:
        """The PSR panel's content, read while the loop cannot change the learner."""
        with self._lock:
            return self.backend.psr_snapshot()

    def status(self) -> ControllerStatus:
        with self._lock:
            state = self.state
            allowed = allowed_actions(state)
            if not self.emergency_stopped:
                allowed = allowed - {"release_emergency_stop"}
            return ControllerStatus(
                state=state,
                experimenter_id=self.experimenter_id,
                participant_screen_id=self.participant_screen_id,
                participant_id=self.backend.participant_id(),
                phase_order=self.backend.phase_order(),
                current_phase=self.backend.current_phase(),
                phase_elapsed_s=self.backend.phase_elapsed_s(),
                phase_length_s=self.backend.phase_length_s(),
                emergency_stopped=self.emergency_stopped,
                camera_lost=self.camera_lost,
                paused_by=self.paused_by if state is ConsoleState.PAUSED else None,
                allowed=allowed,
                events=tuple(self._events[-8:]),
                last_error=self.last_error,
                suggested_survey=self.backend.suggested_survey() if state is ConsoleState.SURVEY else None,
            )

    # ----- internals ---------------------------------------------------------------
    def _pause(self, by: str) -> None:
        self.backend.pause()
        self.paused_by = by
        self._log(f"phase paused ({by})")

    def _resume(self, why: str) -> None:
        self.backend.resume()
        self.paused_by = None
        self._log(why)

    def _done(self, message: str) -> None:
        self._log(message)
        self._changed()

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change()

    def _log(self, message: str) -> None:
        self._events.append((self.clock() - self._started_at, message))
        del self._events[:-50]
