"""Between sessions: the next participant's camera and robot, and registering the participant.

Registering checks the form (the participant ID, the consent tier, the phase order rule, a
second session for an ID only on purpose), builds the participant's loop without holding the
controller's lock (seconds: the embedded default calibrates its simulated person), then
opens the session and its calibration (paper IV-B: a calibration per person).
"""

from __future__ import annotations

from app.console.calibration_wizard import CalibrationWizard
from app.console.controller_core import ControllerCore
from app.console.state import ControlError, InvalidField
from app.errors import USER_ERRORS
from sessions.loop import InteractionLoop
from sessions.protocol import (
    CONSENT_TIERS, ORDER_RULES, PHASE_INTENTS, Participant, PhaseSpec, ProtocolConfig, ProtocolError, StudyProtocol,
    validate_participant_id,
)
from sessions.session import Session, open_participant


def _order_rule(phase_order: tuple[str, ...] | str) -> str | None:
    """The order rule a registration asks for (None: not a valid order): a rule by name, or the
    two phases in the paper's order ("paper") or reversed ("reversed")."""
    if isinstance(phase_order, str):
        return phase_order if phase_order in ORDER_RULES else None
    order = tuple(phase_order)
    return "paper" if order == PHASE_INTENTS else "reversed" if order == PHASE_INTENTS[::-1] else None


class Registration(ControllerCore):
    """The sources for the next participant, and the participant's registration."""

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
