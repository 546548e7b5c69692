"""The state every console operation shares, and the rules that need all of it.

The console controller (app.console.controller) is one class assembled from one class per
concept: roles, registration, the calibration wizard's steps, the protocol's steps, the
safety stops and the loop thread's tick. They all act on the state kept here: the store, the
open session and its wizard, the roles, the flags, the event log, and the one lock that
guards them (the controller's lock of docs/architecture.md). Kept here as well: what the
acting client may do now (the protocol's ``allowed_events`` plus the console's own actions),
pausing and resuming, and the step every accepted change ends with (logged, the
registration form's suggestions refreshed, the panels woken).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

from app.console.calibration_wizard import CalibrationWizard
from app.console.live import LiveView
from app.console.roles import Roles
from app.console.state import (
    BETWEEN_SESSIONS, PAUSED_BY_NO_EXPERIMENTER, PROTOCOL_ACTIONS, RECENT_SESSIONS, SETUP, WIZARD_ACTIONS, ControlError,
    LoopFactory, NotExperimenter,
)
from sessions.embedded import build_console_loop
from sessions.events import Event
from sessions.protocol import RUNNING, TERMINAL_STATES, Participant, ProtocolConfig
from sessions.recovery import recover_interrupted
from sessions.session import Session, next_simulated
from sessions.storage import Store

log = logging.getLogger("app.console.controller")  # one logger for the controller, whichever of its modules logs


class ControllerCore:
    """The controller's shared state and lock; the store opened and interrupted sessions recovered."""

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

    # ----- state and what is allowed -------------------------------------------------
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

    def _require(self, client_id: int, action: str) -> None:
        """Only the experimenter acts (the participant's screen answers its survey), and only as allowed now."""
        survey_by_participant = action == "submit_survey" and client_id == self.roles.participant
        if self.roles.experimenter != client_id and not survey_by_participant:
            raise NotExperimenter("only the experimenter's browser can change the session")
        if action not in self._allowed():
            raise ControlError(f"cannot {action.replace('_', ' ')} while the session is {self.state}")

    # ----- pausing, the registration form's suggestions, the event log -------------
    def _pause_without_experimenter(self) -> bool:
        """Pause a running phase because no experimenter is connected; True if it paused now."""
        session = self.session
        if session is None or session.state != RUNNING or self.roles.experimenter is not None:
            return False
        self._pause(PAUSED_BY_NO_EXPERIMENTER)
        return True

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
