"""The console's session controller: who may change the session, and which change is allowed when.

Pure state and rules, no viser: the GUI callbacks only hand the acting client's id and the
form values to one of these methods. A study session follows the paper's protocol (IV-B):
a participant, a calibration, then each phase followed by its survey. The controller keeps
the console's view of that protocol (``ConsoleState``) and forwards every allowed change to
the session backend, which does the work (loop, storage, recording).

Roles: exactly one connected client is the experimenter (the first verified client, or
whoever takes the free role); everyone else observes read-only. A phase is paused
automatically when the camera is lost and resumed when frames return, unless the
experimenter paused it by hand or the emergency stop is engaged.
"""

from __future__ import annotations

import enum
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from app.console.backend import CONSENT_TIERS, ConsoleBackend, PsrSnapshot, SessionSetup
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord

PARTICIPANT_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")
SURVEY_SCALE = (1, 6)  # paper IV-B: Q1 and Q2 rated 1 (not true) to 6 (very true)
PHASE_NAMES = ("imitate", "non-imitate")


class ConsoleState(enum.Enum):
    """Where the session is in the protocol, as the console shows it."""

    SETUP = "setup"  # no participant yet
    CALIBRATION = "calibration"  # recording the participant's gestures
    READY = "ready"  # the next phase can start
    RUNNING = "running"
    PAUSED = "paused"
    SURVEY = "survey"  # the phase ended; waiting for the answers
    FINISHED = "finished"  # every phase done (or aborted)


class ControlError(Exception):
    """A change the acting client may not make now; the message says why (shown to that client)."""


class NotExperimenter(ControlError):
    """An observer tried to change the session."""


class InvalidField(ControlError):
    """A form field holds a value the session cannot use; ``field_name`` names the field."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(f"{field_name}: {message}")
        self.field_name = field_name
        self.reason = message


# Which action is allowed in which state (the state diagram of the console).
_ALLOWED: dict[str, frozenset[ConsoleState]] = {
    "new_participant": frozenset({ConsoleState.SETUP, ConsoleState.FINISHED}),
    "set_marker_colour": frozenset({ConsoleState.CALIBRATION}),
    "record_gesture": frozenset({ConsoleState.CALIBRATION}),
    "finish_calibration": frozenset({ConsoleState.CALIBRATION}),
    "start_phase": frozenset({ConsoleState.READY}),
    "pause": frozenset({ConsoleState.RUNNING}),
    "resume": frozenset({ConsoleState.PAUSED}),
    "stop_phase": frozenset({ConsoleState.RUNNING, ConsoleState.PAUSED}),
    "submit_survey": frozenset({ConsoleState.SURVEY}),
    "abort": frozenset(
        {ConsoleState.CALIBRATION, ConsoleState.READY, ConsoleState.RUNNING, ConsoleState.PAUSED, ConsoleState.SURVEY}
    ),
    "choose_sources": frozenset({ConsoleState.SETUP, ConsoleState.FINISHED}),
}


def allowed_actions(state: ConsoleState) -> frozenset[str]:
    """The actions the experimenter may take in ``state`` (drives which buttons are enabled)."""
    return frozenset(name for name, states in _ALLOWED.items() if state in states)


def validate_participant_id(value: str) -> str:
    """A pseudonymous ID: letters, digits, '-' and '_' only (no path characters, no spaces)."""
    value = value.strip()
    if not value:
        raise InvalidField("Participant ID", "required (a pseudonym such as P07)")
    if not PARTICIPANT_ID_PATTERN.match(value):
        raise InvalidField(
            "Participant ID", "use 1-32 letters, digits, '-' or '_' (no spaces, slashes or dots)"
        )
    return value


def validate_survey(q1: int | float, q2: int | float, q3: str) -> tuple[int, int, str]:
    """Q1, Q2 on the paper's 1-6 scale, Q3 a non-empty description of the strategy."""
    low, high = SURVEY_SCALE
    answers: list[int] = []
    for name, value in (("Q1", q1), ("Q2", q2)):
        if value is None or int(value) != value or not low <= int(value) <= high:
            raise InvalidField(name, f"choose a whole number from {low} to {high}")
        answers.append(int(value))
    strategy = q3.strip()
    if not strategy:
        raise InvalidField("Q3", "please describe the strategy in a few words")
    return answers[0], answers[1], strategy


@dataclass
class ControllerStatus:
    """A consistent snapshot of the controller for the panels (copied under the lock)."""

    state: ConsoleState
    experimenter_id: int | None
    participant_id: str | None
    phase_order: tuple[str, ...]
    phase_index: int
    current_phase: str | None
    phase_elapsed_s: float
    phase_length_s: float
    emergency_stopped: bool
    camera_lost: bool
    paused_by: str | None  # "experimenter", "camera", "emergency stop"
    allowed: frozenset[str]
    events: tuple[tuple[float, str], ...]
    last_error: str | None


@dataclass
class _Clock:
    """Phase clock that only runs while the phase runs (pauses do not count) [s]."""

    accumulated_s: float = 0.0
    started_at: float | None = None

    def start(self, now: float) -> None:
        if self.started_at is None:
            self.started_at = now

    def stop(self, now: float) -> None:
        if self.started_at is not None:
            self.accumulated_s += now - self.started_at
            self.started_at = None

    def elapsed(self, now: float) -> float:
        running = 0.0 if self.started_at is None else now - self.started_at
        return self.accumulated_s + running


@dataclass
class SessionController:
    """The console's protocol state machine and role rules; forwards changes to ``backend``."""

    backend: ConsoleBackend
    phase_length_s: float = 300.0  # [s] paper IV-B: two five-minute phases
    clock: Callable[[], float] = time.monotonic
    on_change: Callable[[], None] | None = None  # called after every accepted change
    _lock: threading.RLock = field(default_factory=threading.RLock, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.phase_length_s > 0:
            raise ValueError(f"phase_length_s must be positive, got {self.phase_length_s}")
        self.state = ConsoleState.SETUP
        self.experimenter_id: int | None = None
        self.setup: SessionSetup | None = None
        self.phase_index = 0
        self.emergency_stopped = False
        self.camera_lost = False
        self.paused_by: str | None = None
        self.last_error: str | None = None
        self.phase_serial = 0  # counts phase starts, so watchers can tell a new phase began
        self._phase_clock = _Clock()
        self._events: list[tuple[float, str]] = []
        self._started_at = self.clock()

    # ----- roles -----------------------------------------------------------------
    def claim_experimenter(self, client_id: int) -> bool:
        """Give ``client_id`` the experimenter role if nobody holds it; True if it now holds it."""
        with self._lock:
            if self.experimenter_id is None:
                self.experimenter_id = client_id
                self._log(f"client {client_id} is the experimenter")
            return self.experimenter_id == client_id

    def release_client(self, client_id: int) -> None:
        """A client left: free the experimenter role if it held it (the session keeps running)."""
        with self._lock:
            if self.experimenter_id == client_id:
                self.experimenter_id = None
                self._log(f"experimenter (client {client_id}) disconnected; role is free")

    def is_experimenter(self, client_id: int) -> bool:
        with self._lock:
            return self.experimenter_id == client_id

    def _require(self, client_id: int, action: str) -> None:
        if self.experimenter_id != client_id:
            raise NotExperimenter("only the experimenter's browser can change the session")
        if self.state not in _ALLOWED[action]:
            raise ControlError(f"cannot {action.replace('_', ' ')} while the session is {self.state.value}")

    # ----- protocol transitions ---------------------------------------------------
    def new_participant(
        self, client_id: int, participant_id: str, consent: str, phase_order: tuple[str, ...]
    ) -> None:
        """Register a participant and open the calibration (IV-B: a calibration per person)."""
        with self._lock:
            self._require(client_id, "new_participant")
            pid = validate_participant_id(participant_id)
            if consent not in CONSENT_TIERS:
                raise InvalidField("Consent tier", f"choose one of {', '.join(CONSENT_TIERS)}")
            if sorted(phase_order) != sorted(PHASE_NAMES):
                raise InvalidField("Phase order", f"must contain each of {', '.join(PHASE_NAMES)} once")
            setup = SessionSetup(participant_id=pid, consent=consent, phase_order=tuple(phase_order))
            self.backend.new_participant(setup)
            self.setup = setup
            self.phase_index = 0
            self._phase_clock = _Clock()
            self._go(ConsoleState.CALIBRATION, f"participant {pid} ({consent}), phases {' then '.join(phase_order)}")

    def set_marker_colour(self, client_id: int, rgb: tuple[int, ...]) -> str:
        """Calibration step 1 (III-A): the wrist marker's colour; returns the feedback to show."""
        with self._lock:
            self._require(client_id, "set_marker_colour")
            if len(rgb) != 3 or not all(0 <= int(c) <= 255 for c in rgb):
                raise InvalidField("Marker colour", "give red, green and blue from 0 to 255")
            feedback = self.backend.set_marker_colour((int(rgb[0]), int(rgb[1]), int(rgb[2])))
            self._log(f"calibration: marker colour {tuple(rgb)}")
            self._changed()
            return feedback

    def record_gesture(self, client_id: int, gesture: str) -> str:
        """Record examples of one gesture for the calibration; returns the per-class feedback."""
        with self._lock:
            self._require(client_id, "record_gesture")
            if gesture not in BEHAVIOURS:
                raise InvalidField("Gesture", f"choose one of {', '.join(BEHAVIOURS)}")
            feedback = self.backend.record_gesture(gesture)
            self._log(f"calibration: recorded {gesture}")
            self._changed()
            return feedback

    def finish_calibration(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "finish_calibration")
            self.backend.finish_calibration()
            self._go(ConsoleState.READY, "calibration done")

    def start_phase(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "start_phase")
            if self.emergency_stopped:
                raise ControlError("release the emergency stop first")
            phase = self.current_phase
            assert phase is not None
            self.backend.start_phase(phase)
            self._phase_clock = _Clock()
            self._phase_clock.start(self.clock())
            self.phase_serial += 1
            self.paused_by = None
            self._go(ConsoleState.RUNNING, f"phase {phase} started")

    def pause(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "pause")
            self._pause("experimenter")

    def resume(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "resume")
            if self.emergency_stopped:
                raise ControlError("release the emergency stop first")
            if self.camera_lost:
                raise ControlError("the camera is lost; the phase resumes when frames return")
            self._resume("resumed by the experimenter")

    def stop_phase(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "stop_phase")
            self._end_phase("stopped by the experimenter")

    def submit_survey(self, client_id: int, q1: int | float, q2: int | float, q3: str) -> None:
        """Store the survey of the phase just ended (IV-B Q1-Q3), then open the next phase."""
        with self._lock:
            self._require(client_id, "submit_survey")
            answers = validate_survey(q1, q2, q3)
            phase = self.current_phase
            assert phase is not None and self.setup is not None
            self.backend.submit_survey(phase, *answers)
            self.phase_index += 1
            if self.phase_index >= len(self.setup.phase_order):
                self.backend.finish()
                self._go(ConsoleState.FINISHED, f"survey of {phase} saved; session finished")
            else:
                self._go(ConsoleState.READY, f"survey of {phase} saved")

    def abort(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "abort")
            self.backend.abort()
            self._phase_clock.stop(self.clock())
            self._go(ConsoleState.FINISHED, "session aborted by the experimenter")

    def choose_sources(self, client_id: int, camera: str, robot: str) -> None:
        """Choose the camera source and robot for the next participant."""
        with self._lock:
            self._require(client_id, "choose_sources")
            self.backend.choose_sources(camera, robot)
            self._log(f"camera {camera}, robot {robot}")
            self._changed()

    # ----- safety and the camera ---------------------------------------------------
    def emergency_stop(self, client_id: int) -> None:
        """Stop the robot at once and pause any running phase (any client state)."""
        with self._lock:
            if self.experimenter_id != client_id:
                raise NotExperimenter("only the experimenter's browser can change the session")
            self.backend.emergency_stop()
            self.emergency_stopped = True
            if self.state is ConsoleState.RUNNING:
                self._pause("emergency stop")
            self._log("EMERGENCY STOP: robot stopped")
            self._changed()

    def release_emergency_stop(self, client_id: int) -> None:
        with self._lock:
            if self.experimenter_id != client_id:
                raise NotExperimenter("only the experimenter's browser can change the session")
            if not self.emergency_stopped:
                raise ControlError("the emergency stop is not engaged")
            self.backend.release_emergency_stop()
            self.emergency_stopped = False
            self._log("emergency stop released (phase stays paused until resumed)")
            self._changed()

    def camera_status(self, frames_arrive: bool) -> None:
        """Called by the loop: pause on a lost camera, resume when frames return."""
        with self._lock:
            if not frames_arrive and not self.camera_lost:
                self.camera_lost = True
                self._log("camera lost")
                if self.state is ConsoleState.RUNNING:
                    self._pause("camera")
                self._changed()
            elif frames_arrive and self.camera_lost:
                self.camera_lost = False
                self._log("camera back")
                if self.state is ConsoleState.PAUSED and self.paused_by == "camera":
                    self._resume("resumed: frames returned")
                self._changed()

    def tick(self) -> tuple[FrameRecord | None, StepRecord | None] | None:
        """Called by the loop at the camera rate: one frame of the running phase, else None."""
        with self._lock:
            if self.state is not ConsoleState.RUNNING and not (
                self.state is ConsoleState.PAUSED and self.paused_by == "camera"
            ):
                return None
            return self.backend.tick()

    def check_phase_clock(self) -> None:
        """Called by the loop: end the phase when its length has run out."""
        with self._lock:
            if self.state is ConsoleState.RUNNING and self.phase_elapsed_s() >= self.phase_length_s:
                self._end_phase("phase time is up")

    # ----- reading -----------------------------------------------------------------
    @property
    def current_phase(self) -> str | None:
        if self.setup is None or self.phase_index >= len(self.setup.phase_order):
            return None
        return self.setup.phase_order[self.phase_index]

    def phase_elapsed_s(self) -> float:
        return self._phase_clock.elapsed(self.clock())

    def status(self) -> ControllerStatus:
        with self._lock:
            return ControllerStatus(
                state=self.state,
                experimenter_id=self.experimenter_id,
                participant_id=None if self.setup is None else self.setup.participant_id,
                phase_order=() if self.setup is None else self.setup.phase_order,
                phase_index=self.phase_index,
                current_phase=self.current_phase,
                phase_elapsed_s=self.phase_elapsed_s(),
                phase_length_s=self.phase_length_s,
                emergency_stopped=self.emergency_stopped,
                camera_lost=self.camera_lost,
                paused_by=self.paused_by,
                allowed=allowed_actions(self.state),
                events=tuple(self._events[-8:]),
                last_error=self.last_error,
            )

    def psr_snapshot(self) -> PsrSnapshot | None:
        """The PSR panel's content, read while the loop cannot change the learner."""
        with self._lock:
            return self.backend.psr_snapshot()

    def loop_failed(self, message: str) -> None:
        """The loop raised: keep the message and pause a running phase so it is not repeated 30 times a second."""
        with self._lock:
            self.last_error = message
            self._log(f"error: {message}")
            if self.state is ConsoleState.RUNNING:
                self._pause("error")
            self._changed()

    def note_error(self, message: str) -> None:
        """Keep the last callback error for the status panel (set by the GUI's error guard)."""
        with self._lock:
            self.last_error = message
            self._log(f"error: {message}")
            self._changed()

    # ----- internals ---------------------------------------------------------------
    def _pause(self, by: str) -> None:
        self.backend.pause()
        self._phase_clock.stop(self.clock())
        self.paused_by = by
        self._go(ConsoleState.PAUSED, f"phase paused ({by})")

    def _resume(self, why: str) -> None:
        self.backend.resume()
        self._phase_clock.start(self.clock())
        self.paused_by = None
        self._go(ConsoleState.RUNNING, why)

    def _end_phase(self, why: str) -> None:
        self._phase_clock.stop(self.clock())
        self.backend.stop_phase()
        self.paused_by = None
        self._go(ConsoleState.SURVEY, f"phase {self.current_phase} ended: {why}")

    def _go(self, state: ConsoleState, message: str) -> None:
        self.state = state
        self._log(message)
        self._changed()

    def _log(self, message: str) -> None:
        self._events.append((self.clock() - self._started_at, message))
        del self._events[:-50]

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change()
