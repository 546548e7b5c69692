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
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

from app.console.calibration_wizard import CalibrationWizard
from app.console.live import LiveView
from app.console.roles import EXPERIMENTER, PARTICIPANT, Roles
from app.console.state import (
    BETWEEN_SESSIONS, PAUSED_BY_NO_EXPERIMENTER, PROTOCOL_ACTIONS, RECENT_SESSIONS, SETUP, WIZARD_ACTIONS, ControlError,
    ControllerStatus, InvalidField, LoopFactory, NotConnected, NotExperimenter, TickOutcome, validate_survey,
)
from app.errors import USER_ERRORS
from sessions.embedded import build_console_loop
from sessions.events import Event
from sessions.files import DiskFullError
from sessions.loop import InteractionLoop
from sessions.protocol import (
    CALIBRATION, CONSENT_TIERS, ORDER_RULES, PAUSED, PHASE_INTENTS, READY, RUNNING, SURVEY, TERMINAL_STATES,
    Participant, PhaseSpec, ProtocolConfig, ProtocolError, StudyProtocol, validate_participant_id,
)
from sessions.recovery import recover_interrupted
from sessions.records import BEHAVIOURS
from sessions.sensing import CameraLost
from sessions.session import Session, next_simulated, open_participant
from sessions.storage import Store
from sessions.views import PsrSnapshot

log = logging.getLogger(__name__)

def _order_rule(phase_order: tuple[str, ...] | str) -> str | None:
    """The order rule a registration asks for (None: not a valid order): a rule by name, or the
    two phases in the paper's order ("paper") or reversed ("reversed")."""
    if isinstance(phase_order, str):
        return phase_order if phase_order in ORDER_RULES else None
    order = tuple(phase_order)
    return "paper" if order == PHASE_INTENTS else "reversed" if order == PHASE_INTENTS[::-1] else None


class ConsoleController:
    """Roles, validation and the study's sessions, one participant at a time, in ``data_dir``.

    The store is opened (and sessions killed mid-run are recovered: sessions.recovery) when
    the console starts.
    """

    def __init__(self, data_dir: Path, camera: str = "synthetic", robot: str = "wam4", seed: int = 0,
                 phase_seconds: float = 300.0, loop_factory: LoopFactory = build_console_loop,
                 robot_driver: str | None = None, event_subscribers: tuple[Callable[[Event], None], ...] = ()) -> None:
        """``robot_driver``: a hardware driver's description (the loop factory drives it; the robot
        can then not be changed from the console); ``event_subscribers`` get every session's events
        (e.g. the ROS 2 study publisher)."""
        if not phase_seconds > 0:
            raise ValueError(f"phase_seconds must be positive, got {phase_seconds}")
        self.data_dir = Path(data_dir)
        self.store = Store(self.data_dir)
        self.camera, self.robot, self.seed = camera, robot, int(seed)
        self.robot_driver = robot_driver or "simulated driver"
        self._robot_fixed = robot_driver is not None
        self._event_subscribers = tuple(event_subscribers)
        self.phase_seconds = float(phase_seconds)
        self.loop_factory = loop_factory
        self.live = LiveView()
        self.on_change: Callable[[], None] | None = None  # called after every accepted change
        self._lock = threading.RLock()
        self.session: Session | None = None
        self.wizard: CalibrationWizard | None = None
        self.roles = Roles()
        self.emergency_stopped = False
        self.paused_by: str | None = None
        self.last_error: str | None = None
        self._preparing = False  # a participant's loop is being built
        self._sessions_built = 0
        self._events: list[tuple[float, str]] = []
        self._next_setup: tuple[str, tuple[str, ...]] = ("", ())
        self._recent: tuple[tuple[str, str], ...] = ()
        self._closed = False
        self.recovered = recover_interrupted(self.store)  # sessions a killed process left running
        for item in self.recovered:
            self._log(f"recovered session {item.session_id} (interrupted, {item.steps_kept} steps kept)")
        self._suggest_next()

    # ----- state -----------------------------------------------------------------
    @property
    def state(self) -> str:
        session = self.session
        return SETUP if session is None else session.status().state

    @property
    def experimenter_id(self) -> int | None:
        return self.roles.experimenter

    @property
    def participant_screen_id(self) -> int | None:
        return self.roles.participant

    def _session_open(self) -> bool:
        """A participant's session is open and has not ended."""
        session = self.session
        return session is not None and session.status().state not in TERMINAL_STATES

    def _allowed(self) -> frozenset[str]:
        session = self.session
        status = None if session is None else session.status()
        if status is None or status.state in TERMINAL_STATES:
            allowed = set(BETWEEN_SESSIONS)
        else:
            allowed = set(PROTOCOL_ACTIONS & set(status.allowed_events))
            if "finish_calibration" in allowed:
                allowed |= WIZARD_ACTIONS
        if session is not None:
            allowed.add("add_note")
        if self.emergency_stopped:
            allowed.add("release_emergency_stop")
        return frozenset(allowed)

    def _open_session(self) -> Session:
        if self.session is None:
            raise ControlError("no participant is registered")
        return self.session

    # ----- roles -----------------------------------------------------------------
    def viewer_joined(self, client_id: int) -> None:
        """A browser gave the access token (or needed none): it sees the session and may stop the robot."""
        with self._lock:
            self.roles.viewers.add(client_id)

    def claim_experimenter(self, client_id: int) -> bool:
        """The role without asking, for a screen that connects while it is free and no session is
        open (the first browser at start); True if ``client_id`` holds it now. During a session
        the free role is only taken deliberately (:meth:`take_experimenter_role`)."""
        with self._lock:
            self.roles.viewers.add(client_id)
            if self.roles.experimenter is None and not self._session_open() and client_id != self.roles.participant:
                self.roles.experimenter = client_id
                self._done(f"client {client_id} is the experimenter")
            return self.roles.experimenter == client_id

    def take_experimenter_role(self, client_id: int) -> None:
        """Take the free experimenter role on purpose (the browser asked for a confirmation first);
        logged with the session. A paused phase stays paused until the new experimenter resumes it."""
        with self._lock:
            if client_id not in self.roles.viewers:
                raise NotConnected("this screen is not connected to the console")
            if self.roles.experimenter == client_id:
                return
            if self.roles.experimenter is not None:
                raise ControlError(f"the experimenter role is held by client {self.roles.experimenter}")
            if client_id == self.roles.participant:
                raise ControlError("the participant's screen cannot take the experimenter role")
            self.roles.experimenter = client_id
            self._role_note(f"client {client_id} took the experimenter role (confirmed)")
            self._done(f"client {client_id} took the experimenter role")

    def release_client(self, client_id: int) -> None:
        """A client left. If it was the experimenter, the role is free and a running phase pauses."""
        with self._lock:
            if self._closed:  # the console is stopping: its browsers go with it
                return
            role = self.roles.leave(client_id)
            if role == EXPERIMENTER:
                paused = self._pause_without_experimenter()
                self._role_note(f"the experimenter (client {client_id}) disconnected"
                                + ("; the phase was paused" if paused else ""))
                self._done(f"experimenter (client {client_id}) left; the role is free" + ("; phase paused" if paused else ""))
            elif role == PARTICIPANT:
                self._role_note(f"the participant's screen (client {client_id}) disconnected")
                self._done(f"the participant's screen (client {client_id}) left")

    def is_experimenter(self, client_id: int) -> bool:
        with self._lock:
            return self.roles.experimenter == client_id

    def claim_participant_screen(self, client_id: int) -> bool:
        """A screen for the participant: it shows only the survey or a neutral wait, answers the survey."""
        with self._lock:
            if self.roles.participant is None and client_id != self.roles.experimenter:
                self.roles.viewers.add(client_id)
                self.roles.participant = client_id
                self._role_note(f"client {client_id} is the participant's screen")
                self._done(f"client {client_id} is the participant's screen (survey)")
            return self.roles.participant == client_id

    def _require(self, client_id: int, action: str) -> None:
        survey_by_participant = action == "submit_survey" and client_id == self.roles.participant
        if self.roles.experimenter != client_id and not survey_by_participant:
            raise NotExperimenter("only the experimenter's browser can change the session")
        if action not in self._allowed():
            raise ControlError(f"cannot {action.replace('_', ' ')} while the session is {self.state}")

    def _role_note(self, text: str) -> None:
        """Keep a role change with the open session (a note of kind "role")."""
        session = self.session
        if session is None:
            return
        try:
            session.add_note(text, author="console", kind="role")
        except ProtocolError:  # the session was closed meanwhile: the console's log has it
            pass

    # ----- between sessions -------------------------------------------------------
    def choose_sources(self, client_id: int, camera: str, robot: str) -> None:
        """Choose the camera source and robot for the next participant."""
        from robot.model import RobotModel

        with self._lock:
            self._require(client_id, "choose_sources")
            if self._robot_fixed and robot != self.robot:
                raise InvalidField("Robot", f"the {self.robot_driver} drives {self.robot}: restart the console with "
                                   "another --robot to change it")
            try:
                RobotModel.load(robot)  # a bad robot fails here, not at the next participant
            except USER_ERRORS as error:
                raise InvalidField("Robot", str(error)) from None
            self.camera, self.robot = camera, robot
            self._done(f"camera {camera}, robot {robot} for the next participant")

    def new_participant(self, client_id: int, participant_id: str, consent: str, phase_order: tuple[str, ...] | str,
                        another_session: bool = False, paper_exact: bool = False) -> None:
        """Register a participant and open the calibration (IV-B: a calibration per person).

        ``phase_order``: a rule of sessions.protocol.ORDER_RULES ("paper", "counterbalanced",
        "reversed"), or the two phases in order (stored as the rule that gives it). ``paper_exact``:
        Algorithm 1 as written (the loop factory is asked for it). An ID that already has a
        session is refused unless ``another_session`` says so (a second session for the same
        person is a choice, never a leftover of the form). The loop is built (seconds: the
        embedded default calibrates its simulated person) without holding the lock, so every
        browser stays live meanwhile.
        """
        rule = _order_rule(phase_order)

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
            if rule is None:
                raise InvalidField("Phase order", f"must contain each of {', '.join(PHASE_INTENTS)} once, "
                                   f"or be one of {', '.join(ORDER_RULES)}")
            earlier = [row.status for row in self.store.sessions() if row.participant_id == pid]
            if earlier and not another_session:
                raise InvalidField("Participant ID", f"{pid} already has {len(earlier)} session(s) ({', '.join(earlier)}): "
                                   "give a new ID, or tick 'Another session for this ID'")
            return pid

        with self._lock:
            pid = check()
            if self._preparing:
                raise ControlError("a participant is being prepared already")
            self._preparing = True
            self._done(f"preparing participant {pid}...")
            camera, robot, seed = self.camera, self.robot, self.seed + self._sessions_built
            self._sessions_built += 1
            config = ProtocolConfig(phases=tuple(PhaseSpec(n, n, self.phase_seconds) for n in PHASE_INTENTS), order=str(rule))
            ordinal = self.store.participant_ordinal(pid) or self.store.next_ordinal()
            first = config.order_for(Participant("next", ordinal=ordinal))[0].intent
        try:
            try:
                loop = self.loop_factory(seed, first, robot, camera, **({"paper_exact": True} if paper_exact else {}))
            except USER_ERRORS as error:  # e.g. the chosen camera does not open
                raise ControlError(f"the session could not start: {error}") from None
            with self._lock:
                pid = check()  # nothing changed meanwhile (the role, the state, an emergency stop)
                order = self._open(pid, consent, config, loop, paper_exact)
                self.last_error = None
                self._done(f"participant {pid} ({consent}): {' then '.join(order)} ({rule} order"
                           f"{', paper-exact Algorithm 1' if paper_exact else ''})")
        finally:
            self._preparing = False

    def _open(self, participant_id: str, consent: str, config: ProtocolConfig, loop: InteractionLoop,
              paper_exact: bool) -> tuple[str, ...]:
        if self.session is not None:
            self.session.close()
        participant: Participant = open_participant(self.store, participant_id, consent, simulated=loop.simulated_participant)
        protocol = StudyProtocol(participant, config)
        session = Session(self.store, protocol, loop,
                          extra_config={"console": True, "camera": self.camera, "robot": self.robot,
                                        "robot_driver": self.robot_driver, "paper_exact": paper_exact})
        session.events.subscribe(self.live.on_event)
        for subscriber in self._event_subscribers:
            session.events.subscribe(subscriber)
        session.begin_calibration()
        self.session = session
        self.wizard = CalibrationWizard(session)
        self.paused_by = None
        self.live.reset_phase(clear_frame=True)
        if self.roles.experimenter is not None:
            session.add_note(f"the experimenter is client {self.roles.experimenter}", author="console", kind="role")
        return tuple(p.name for p in protocol.phase_order)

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
        """Calibration steps 2-4: record examples of one gesture; returns the per-class feedback."""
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
            if self.wizard is not None and self.wizard.holding_back:  # the new one is worse: the calibration stays open
                self._done("calibration: the new calibration is worse than the one in use; not installed")
                return feedback
            session.finish_calibration()
            self._done("calibration done")
            return feedback

    def calibration_warnings(self) -> tuple[str, ...]:
        """What the calibration wizard warns about now (shown in the wizard's warning slot)."""
        wizard = self.wizard
        return () if wizard is None else tuple(wizard.warnings)

    def _wizard_step(self, step: Callable[[CalibrationWizard], str]) -> str:
        if self.wizard is None:
            raise ControlError("no calibration is open")
        try:
            return step(self.wizard)
        except USER_ERRORS as error:  # the camera stopped, the frames cannot be fitted
            raise ControlError(f"calibration: {error}") from None

    # ----- the protocol -------------------------------------------------------------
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

    # ----- safety and the camera ---------------------------------------------------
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

    def _pause_without_experimenter(self) -> bool:
        """Pause a running phase because no experimenter is connected; True if it paused now."""
        session = self.session
        if session is None or session.state != RUNNING or self.roles.experimenter is not None:
            return False
        self._pause(PAUSED_BY_NO_EXPERIMENTER)
        return True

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

    def _suggest_next(self) -> None:
        """The registration form's suggestions and the list of recent sessions, kept for the panels
        (read from the store only when registration opens): a fresh ``sim-NNN`` for a simulated
        person ("" for a real one: the experimenter types a new ID) and the paper's order
        (sessions.protocol's rule) of the next participant's ordinal."""
        if "new_participant" not in self._allowed():
            return
        probe = Participant("next", ordinal=self.store.next_ordinal())
        order = tuple(p.name for p in ProtocolConfig().order_for(probe))
        self._next_setup = (next_simulated(self.store)[0] if self.camera == "synthetic" else "", order)
        ended = [row for row in self.store.sessions() if row.status != "running"]
        self._recent = tuple((row.session_id, row.status) for row in reversed(ended[-RECENT_SESSIONS:]))

    def close(self) -> None:
        """Close the open session (flushes storage and recording), then the store."""
        with self._lock:
            self._closed = True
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
        log.info("console: %s", message)
