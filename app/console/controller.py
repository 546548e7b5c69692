"""The console's own rules over a study session: who may change it, and the form values.

Pure state and rules, no viser: the GUI callbacks only hand the acting client's id and the
form values to one of these methods, which validates them and calls the operation of the
participant's :class:`sessions.session.Session`. What the session allows is the protocol's
``allowed_events`` (paper IV-B); the console adds only what happens between sessions
(registering the next participant, choosing the camera and robot) and the calibration
wizard's steps, which run while the protocol's calibration is open.

Roles: exactly one connected client is the experimenter (the first verified client, or
whoever takes the free role); everyone else observes read-only. A phase is paused
automatically when the camera is lost and resumed when frames return, unless the
experimenter paused it by hand. The emergency stop stops the robot at once and ends the
session (kept, marked aborted); a new participant can start once it is released.

Locks (docs/architecture.md): this controller's lock guards the roles, the flags, the event
log and which session is open; it is taken before the session's lock, never after it. The
loop thread calls :meth:`ConsoleController.tick` without it (the session's own lock covers
the tick) and takes it only afterwards, to react.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.console.calibration_wizard import CalibrationWizard
from app.console.live import LiveView
from app.errors import USER_ERRORS
from sessions.embedded import build_console_loop
from sessions.loop import InteractionLoop
from sessions.protocol import (
    CALIBRATION, CONSENT_TIERS, PAUSED, PHASE_INTENTS, RUNNING, SCALE_MAX, SCALE_MIN, SURVEY, TERMINAL_STATES,
    Participant, PhaseSpec, ProtocolConfig, ProtocolError, StudyProtocol, SurveyAnswers, validate_participant_id,
)
from sessions.recovery import recover_interrupted
from sessions.records import BEHAVIOURS, FrameRecord
from sessions.sensing import CameraLost
from sessions.session import Session, next_simulated, open_participant
from sessions.storage import Store
from sessions.views import PsrSnapshot, SessionStatus

log = logging.getLogger(__name__)

SETUP = "setup"
"""The console's state before the first participant is registered (else: the protocol's state)."""
PROTOCOL_ACTIONS = frozenset({"finish_calibration", "start_phase", "pause", "resume", "stop_phase", "submit_survey", "abort"})
"""Console actions that are protocol events: allowed exactly when the protocol allows them."""
WIZARD_ACTIONS = frozenset({"set_marker_colour", "record_gesture"})
"""Calibration wizard steps: allowed while the protocol's calibration is open."""
BETWEEN_SESSIONS = frozenset({"new_participant", "choose_sources"})
"""Allowed when no session is open (before the first, or after one ended)."""

LoopFactory = Callable[[int, str, str, str], InteractionLoop]
"""(seed, first phase's intent, robot, camera) -> the participant's loop (sessions.embedded.build_console_loop)."""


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


@dataclass(frozen=True)
class ControllerStatus:
    """A consistent snapshot of the console for the panels (made under the controller's lock)."""

    state: str  # SETUP or the protocol's state
    experimenter_id: int | None
    participant_screen_id: int | None
    session: SessionStatus | None
    participant_id: str | None
    phase_order: tuple[str, ...]
    current_phase: str | None
    phase_elapsed_s: float  # [s] run in the phase (pauses do not count)
    phase_length_s: float  # [s]
    session_clock_s: float  # [s] the session's clock
    emergency_stopped: bool
    camera_lost: bool
    paused_by: str | None  # "experimenter", "camera", "error"
    allowed: frozenset[str]
    events: tuple[tuple[float, str], ...]
    last_error: str | None
    suggested_survey: tuple[int, int, str] | None  # a simulated participant's own answers
    next_participant_id: str  # the registration form's suggestion ("" for a real person)
    next_phase_order: tuple[str, ...]  # the counterbalanced order for the next ordinal
    robot: str  # the robot shown in the 3D view


@dataclass(frozen=True)
class TickOutcome:
    """What one call of the loop thread did: a frame of the phase ran, or a preview was read."""

    ran: bool
    preview: FrameRecord | None = None


class ConsoleController:
    """Roles, validation and the study's sessions, one participant at a time, in ``data_dir``.

    The store is opened (and sessions killed mid-run are recovered: sessions.recovery) when
    the console starts.
    """

    def __init__(self, data_dir: Path, camera: str = "synthetic", robot: str = "wam4", seed: int = 0,
                 phase_seconds: float = 300.0, loop_factory: LoopFactory = build_console_loop) -> None:
        if not phase_seconds > 0:
            raise ValueError(f"phase_seconds must be positive, got {phase_seconds}")
        self.data_dir = Path(data_dir)
        self.store = Store(self.data_dir)
        self.camera, self.robot, self.seed = camera, robot, int(seed)
        self.phase_seconds = float(phase_seconds)
        self.loop_factory = loop_factory
        self.live = LiveView()
        self.on_change: Callable[[], None] | None = None  # called after every accepted change
        self._lock = threading.RLock()
        self.session: Session | None = None
        self.wizard: CalibrationWizard | None = None
        self.experimenter_id: int | None = None
        self.participant_screen_id: int | None = None  # a browser that may answer the survey only
        self.emergency_stopped = False
        self.paused_by: str | None = None
        self.last_error: str | None = None
        self._preparing = False  # a participant's loop is being built
        self._sessions_built = 0
        self._events: list[tuple[float, str]] = []
        self._next_setup: tuple[str, tuple[str, ...]] = ("", ())
        self.recovered = recover_interrupted(self.store)  # sessions a killed process left running
        for item in self.recovered:
            self._log(f"recovered session {item.session_id} (interrupted, {item.steps_kept} steps kept)")
        self._suggest_next()

    # ----- state -----------------------------------------------------------------
    @property
    def state(self) -> str:
        session = self.session
        return SETUP if session is None else session.status().state

    def _allowed(self) -> frozenset[str]:
        session = self.session
        status = None if session is None else session.status()
        if status is None or status.state in TERMINAL_STATES:
            allowed = set(BETWEEN_SESSIONS)
        else:
            allowed = set(PROTOCOL_ACTIONS & set(status.allowed_events))
            if "finish_calibration" in allowed:
                allowed |= WIZARD_ACTIONS
        if self.emergency_stopped:
            allowed.add("release_emergency_stop")
        return frozenset(allowed)

    def _open_session(self) -> Session:
        if self.session is None:
            raise ControlError("no participant is registered")
        return self.session

    # ----- roles -----------------------------------------------------------------
    def claim_experimenter(self, client_id: int) -> bool:
        """Give ``client_id`` the experimenter role if nobody holds it; True if it now holds it."""
        with self._lock:
            if self.experimenter_id is None:
                self.experimenter_id = client_id
                self._done(f"client {client_id} is the experimenter")
            return self.experimenter_id == client_id

    def release_client(self, client_id: int) -> None:
        """A client left: free the experimenter role if it held it (the session keeps running)."""
        with self._lock:
            if self.experimenter_id == client_id:
                self.experimenter_id = None
                self._done(f"experimenter (client {client_id}) left; the role is free")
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
        if action not in self._allowed():
            raise ControlError(f"cannot {action.replace('_', ' ')} while the session is {self.state}")

    # ----- between sessions -------------------------------------------------------
    def choose_sources(self, client_id: int, camera: str, robot: str) -> None:
        """Choose the camera source and robot for the next participant."""
        from robot.model import RobotModel

        with self._lock:
            self._require(client_id, "choose_sources")
            try:
                RobotModel.load(robot)  # a bad robot fails here, not at the next participant
            except USER_ERRORS as error:
                raise InvalidField("Robot", str(error)) from None
            self.camera, self.robot = camera, robot
            self._done(f"camera {camera}, robot {robot} for the next participant")

    def new_participant(self, client_id: int, participant_id: str, consent: str, phase_order: tuple[str, ...]) -> None:
        """Register a participant and open the calibration (IV-B: a calibration per person).

        The loop is built (seconds: the embedded default calibrates its simulated person)
        without holding the lock, so every browser stays live meanwhile.
        """

        def check() -> str:
            self._require(client_id, "new_participant")
            if self.emergency_stopped:
                raise ControlError("release the emergency stop first")
            try:
                pid = validate_participant_id(participant_id.strip())
            except ProtocolError as error:
                raise InvalidField("Participant ID", str(error)) from None
            if consent not in CONSENT_TIERS:
                raise InvalidField("Consent tier", f"choose one of {', '.join(CONSENT_TIERS)}")
            if sorted(phase_order) != sorted(PHASE_INTENTS):
                raise InvalidField("Phase order", f"must contain each of {', '.join(PHASE_INTENTS)} once")
            return pid

        with self._lock:
            pid = check()
            if self._preparing:
                raise ControlError("a participant is being prepared already")
            self._preparing = True
            self._done(f"preparing participant {pid}...")
            camera, robot, seed = self.camera, self.robot, self.seed + self._sessions_built
            self._sessions_built += 1
        try:
            try:
                loop = self.loop_factory(seed, phase_order[0], robot, camera)
            except USER_ERRORS as error:  # e.g. the chosen camera does not open
                raise ControlError(f"the session could not start: {error}") from None
            with self._lock:
                pid = check()  # nothing changed meanwhile (the role, the state, an emergency stop)
                self._open(pid, consent, phase_order, loop)
                self.last_error = None
                self._done(f"participant {pid} ({consent}): {' then '.join(phase_order)}")
        finally:
            self._preparing = False

    def _open(self, participant_id: str, consent: str, phase_order: tuple[str, ...], loop: InteractionLoop) -> None:
        if self.session is not None:
            self.session.close()
        participant: Participant = open_participant(self.store, participant_id, consent, simulated=loop.simulated_participant)
        phases = tuple(PhaseSpec(name, name, self.phase_seconds) for name in phase_order)
        protocol = StudyProtocol(participant, ProtocolConfig(phases=phases, counterbalance=False))
        session = Session(self.store, protocol, loop,
                          extra_config={"console": True, "camera": self.camera, "robot": self.robot})
        session.events.subscribe(self.live.on_event)
        session.begin_calibration()
        self.session = session
        self.wizard = CalibrationWizard(session)
        self.paused_by = None

    # ----- the calibration wizard (III-A) -------------------------------------------
    def set_marker_colour(self, client_id: int, rgb: tuple[int, ...]) -> str:
        """Calibration step 1: the wrist marker's colour; returns the feedback to show."""
        with self._lock:
            self._require(client_id, "set_marker_colour")
            if len(rgb) != 3 or not all(0 <= int(c) <= 255 for c in rgb):
                raise InvalidField("Marker colour", "give red, green and blue from 0 to 255")
            assert self.wizard is not None  # open with the calibration
            feedback = self._wizard_step(lambda wizard: wizard.set_marker_colour((int(rgb[0]), int(rgb[1]), int(rgb[2]))))
            self._done(f"calibration: marker colour {tuple(int(c) for c in rgb)}")
            return feedback

    def record_gesture(self, client_id: int, gesture: str) -> str:
        """Calibration step 2: record examples of one gesture; returns the per-class feedback."""
        with self._lock:
            self._require(client_id, "record_gesture")
            if gesture not in BEHAVIOURS:
                raise InvalidField("Gesture", f"choose one of {', '.join(BEHAVIOURS)}")
            feedback = self._wizard_step(lambda wizard: wizard.record(gesture))
            self._done(f"calibration: recorded {gesture}")
            return feedback

    def finish_calibration(self, client_id: int) -> str:
        with self._lock:
            self._require(client_id, "finish_calibration")
            session = self._open_session()
            path = self.data_dir / "calibrations" / f"{session.session_id}.json"
            feedback = self._wizard_step(lambda wizard: wizard.finish(path))
            session.finish_calibration()
            self._done("calibration done")
            return feedback

    def _wizard_step(self, step: Callable[[CalibrationWizard], str]) -> str:
        if self.wizard is None:
            raise ControlError("no calibration is open")
        try:
            return step(self.wizard)
        except USER_ERRORS as error:  # the camera stopped, the frames cannot be fitted
            raise ControlError(f"calibration: {error}") from None

    # ----- the protocol -------------------------------------------------------------
    def start_phase(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "start_phase")
            session = self._open_session()
            session.start_phase()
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
        with self._lock:
            self._require(client_id, "stop_phase")
            session = self._open_session()
            phase = session.status().current_phase
            session.stop_phase(reason="stopped by the experimenter")
            self.paused_by = None
            self._done(f"phase {phase} stopped by the experimenter; survey")

    def submit_survey(self, client_id: int, q1: int | float, q2: int | float, q3: str) -> None:
        """Store the survey of the phase just ended (IV-B Q1-Q3); the next phase opens."""
        with self._lock:
            self._require(client_id, "submit_survey")
            session = self._open_session()
            answers = validate_survey(q1, q2, q3, simulated=session.participant.simulated)
            phase = session.status().current_phase
            session.submit_survey(answers)
            done = "; session complete" if session.state in TERMINAL_STATES else ""
            self._done(f"survey of {phase} saved{done}")

    def abort(self, client_id: int) -> None:
        with self._lock:
            self._require(client_id, "abort")
            self._open_session().abort()
            self.paused_by = None
            self._done("session aborted by the experimenter (kept, marked aborted)")

    # ----- safety and the camera ---------------------------------------------------
    def emergency_stop(self, client_id: int) -> None:
        """Stop the robot at once (before taking any lock), then end the session."""
        if self.experimenter_id != client_id:
            raise NotExperimenter("only the experimenter's browser can change the session")
        session = self.session
        if session is not None:
            session.emergency_stop()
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

    def tick(self) -> TickOutcome:
        """Called by the loop thread at the camera rate: one frame of the running phase.

        While the phase is paused for a lost camera, it only checks whether frames came back;
        during the calibration it reads a live preview frame (not recorded)."""
        session = self.session
        if session is None:
            return TickOutcome(False)
        state = session.status().state
        if state == RUNNING:
            try:
                ran = session.tick()
            except CameraLost:
                with self._lock:
                    self._camera_lost()
                return TickOutcome(False)
            if session.status().state == SURVEY:
                with self._lock:
                    self._done(f"phase {session.status().current_phase} time is up; survey")
            return TickOutcome(ran)
        if state == PAUSED and self.paused_by == "camera" and session.probe_camera():
            with self._lock:
                if self.paused_by == "camera":
                    self._resume("frames returned: phase resumed")
                self._done("camera back")
        if state == CALIBRATION:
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

    # ----- reading -----------------------------------------------------------------
    def psr_snapshot(self) -> PsrSnapshot | None:
        """The PSR panel's content (read under the session's lock: the loop cannot change the learner meanwhile)."""
        session = self.session
        return None if session is None else session.psr_snapshot()

    def status(self) -> ControllerStatus:
        with self._lock:
            session = self.session
            s = None if session is None else session.status()
            allowed = self._allowed()
            answers = None if s is None else s.suggested_answers
            next_id, next_order = self._next_setup
            return ControllerStatus(
                state=SETUP if s is None else s.state,
                experimenter_id=self.experimenter_id,
                participant_screen_id=self.participant_screen_id,
                session=s,
                participant_id=None if s is None else s.participant_id,
                phase_order=() if s is None else s.phase_order,
                current_phase=None if s is None else s.current_phase,
                phase_elapsed_s=0.0 if s is None else s.phase_elapsed_s,
                phase_length_s=self.phase_seconds if s is None or s.phase_length_s is None else s.phase_length_s,
                session_clock_s=0.0 if s is None else s.now_s,
                emergency_stopped=self.emergency_stopped,
                camera_lost=False if s is None else s.camera_lost,
                paused_by=self.paused_by if s is not None and s.state == PAUSED else None,
                allowed=allowed,
                events=tuple(self._events[-8:]),
                last_error=self.last_error,
                suggested_survey=None if answers is None else (answers.q1, answers.q2, answers.q3 or "(simulated participant)"),
                next_participant_id=next_id,
                next_phase_order=next_order,
                robot=self.robot,
            )

    def _suggest_next(self) -> None:
        """The registration form's suggestions, kept for the panels (read from the store only
        when registration opens): a ``sim-NNN`` for a simulated person ("" for a real one, the
        experimenter types it) and the counterbalanced order (sessions.protocol's rule) of the
        next participant's ordinal."""
        if "new_participant" not in self._allowed():
            return
        probe = Participant("next", ordinal=self.store.next_ordinal())
        order = tuple(p.name for p in ProtocolConfig().order_for(probe))
        self._next_setup = (next_simulated(self.store)[0] if self.camera == "synthetic" else "", order)

    def close(self) -> None:
        """Close the open session (flushes storage and recording), then the store."""
        try:
            if self.session is not None:
                self.session.close()
        finally:
            self.store.close()

    # ----- internals ---------------------------------------------------------------
    def _pause(self, by: str) -> None:
        self._open_session().pause()
        self.paused_by = by
        self._log(f"phase paused ({by})")

    def _resume(self, why: str) -> None:
        self._open_session().resume()
        self.paused_by = None
        self._log(why)

    def _done(self, message: str) -> None:
        self._log(message)
        self._suggest_next()
        if self.on_change is not None:
            self.on_change()

    def _log(self, message: str) -> None:
        session = self.session
        self._events.append((0.0 if session is None else session.now_s, message))
        del self._events[:-50]


def validate_survey(q1: int | float, q2: int | float, q3: str, simulated: bool = False) -> SurveyAnswers:
    """Q1, Q2 on the paper's 1-6 scale (IV-B), Q3 a non-empty description of the strategy."""
    for name, value in (("Q1", q1), ("Q2", q2)):
        if value is None or int(value) != value or not SCALE_MIN <= int(value) <= SCALE_MAX:
            raise InvalidField(name, f"choose a whole number from {SCALE_MIN} to {SCALE_MAX}")
    strategy = q3.strip()
    if not strategy:
        raise InvalidField("Q3", "please describe the strategy in a few words")
    return SurveyAnswers(int(q1), int(q2), strategy, simulated=simulated)
