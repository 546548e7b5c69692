"""The study protocol of paper IV-B as a state machine: calibration, two phases, a survey each.

One participant (pseudonymous ID, consent tier) goes through

    created -> calibration -> ready -> running <-> paused -> survey -> ready -> ... -> completed

with ``abort`` allowed from every state that is not terminal. Every transition is kept
with its session time (given by the caller: the session's clock, sessions.clock) and
wall-clock time, and returned to the caller (sessions.session.Session publishes it).

Phase order (``ProtocolConfig.order``, stored with each session): ``"paper"`` (the default)
gives every participant the configured phases in their order, the paper's imitate, then
non-imitate (IV-B); ``"counterbalanced"`` (documented, deterministic): participants with an
odd ordinal (1, 3, 5, ...) get the configured order, those with an even ordinal get it
reversed; ``"reversed"``: every participant gets the configured order reversed.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

from sessions.exceptions import SessionError


class ProtocolError(SessionError):
    """An invalid protocol transition or a bad participant / survey / configuration value."""


# ---- participants ---------------------------------------------------------------------

CONSENT_TIERS: tuple[str, ...] = ("full-video", "landmarks", "no-video")
"""full-video: camera frames kept; landmarks: only hand points; no-video: neither."""

PARTICIPANT_ID_MAX = 32
_PARTICIPANT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
SIMULATED_PREFIX = "sim-"
NEW_SIMULATED = "simulated"
"""Not an ID: asks for a new simulated participant (``sim-NNN``, sessions.session.open_participant)."""


def validate_participant_id(participant_id: str) -> str:
    """A pseudonymous ID: 1-32 of [A-Za-z0-9_.-], starting alphanumeric; no path characters,
    whitespace or control characters, so it is safe in file names and never needs a real name."""
    if not isinstance(participant_id, str):
        raise ProtocolError(f"participant ID must be text, got {type(participant_id).__name__}")
    if not participant_id:
        raise ProtocolError("participant ID is required (a pseudonym such as P07)")
    if participant_id == NEW_SIMULATED:
        raise ProtocolError(f"participant ID {NEW_SIMULATED!r} is reserved (it asks for a new simulated participant)")
    shown = participant_id.encode("unicode_escape").decode("ascii")[:40]
    if not 1 <= len(participant_id) <= PARTICIPANT_ID_MAX:
        raise ProtocolError(f"participant ID {shown!r} must be 1 to {PARTICIPANT_ID_MAX} characters long")
    if participant_id in (".", "..") or not _PARTICIPANT_ID.fullmatch(participant_id):
        raise ProtocolError(
            f"participant ID {shown!r} may only use letters, digits, '_', '.', '-' and must start "
            "with a letter or digit (no spaces, slashes or control characters)"
        )
    return participant_id


@dataclass(frozen=True)
class Participant:
    """Who takes part: a pseudonymous ID, their consent tier, their ordinal in the study."""

    participant_id: str
    consent: str = "full-video"
    ordinal: int = 1  # 1-based position in the study; drives counterbalancing
    simulated: bool = False  # marked in every output when the person is simulated

    def __post_init__(self) -> None:
        validate_participant_id(self.participant_id)
        if self.consent not in CONSENT_TIERS:
            raise ProtocolError(f"consent tier {self.consent!r} unknown; use one of {', '.join(CONSENT_TIERS)}")
        if isinstance(self.ordinal, bool) or not isinstance(self.ordinal, int) or self.ordinal < 1:
            raise ProtocolError(f"participant ordinal must be a positive integer, got {self.ordinal!r}")


# ---- survey ---------------------------------------------------------------------------

SURVEY_QUESTIONS: dict[str, str] = {
    "q1": "The robot could recognize my actions",
    "q2": "The robot could understand my intent",
    "q3": "Briefly describe your strategy for this phase",
}
"""Paper IV-B; q1 and q2 are rated 1 (not true) to 6 (very true), q3 is free text."""
SCALE_MIN, SCALE_MAX = 1, 6
STRATEGY_MAX_CHARS = 4000


def _rating(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ProtocolError(f"survey {name}: expected an integer {SCALE_MIN}-{SCALE_MAX}, got {value!r}")
    try:
        number = float(value)
    except ValueError:
        raise ProtocolError(f"survey {name}: expected an integer {SCALE_MIN}-{SCALE_MAX}, got {value!r}") from None
    if not math.isfinite(number) or number != int(number) or not SCALE_MIN <= number <= SCALE_MAX:
        raise ProtocolError(f"survey {name}: {value!r} is not an integer {SCALE_MIN}-{SCALE_MAX}")
    return int(number)


def validate_rating(name: str, value: object) -> int:
    """One rating (q1 or q2) on the paper's 1-6 scale; ProtocolError names the question otherwise."""
    return _rating(name, value)


@dataclass(frozen=True)
class SurveyAnswers:
    """The answers after one phase (validated on construction)."""

    q1: int  # "The robot could recognize my actions", 1-6
    q2: int  # "The robot could understand my intent", 1-6
    q3: str = ""  # strategy, free text
    simulated: bool = False

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], simulated: bool = False) -> SurveyAnswers:
        """Answers from a form or a prompt: keys q1, q2 and optionally q3, simulated."""
        q3 = values.get("q3", "")
        if not isinstance(q3, str):
            raise ProtocolError(f"survey q3: expected text, got {type(q3).__name__}")
        return cls(q1=_rating("q1", values.get("q1")), q2=_rating("q2", values.get("q2")), q3=q3,
                   simulated=bool(values.get("simulated", simulated)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "q1", _rating("q1", self.q1))
        object.__setattr__(self, "q2", _rating("q2", self.q2))
        if not isinstance(self.q3, str):
            raise ProtocolError(f"survey q3: expected text, got {type(self.q3).__name__}")
        if len(self.q3) > STRATEGY_MAX_CHARS:
            raise ProtocolError(f"survey q3: {len(self.q3)} characters, at most {STRATEGY_MAX_CHARS}")


# ---- configuration --------------------------------------------------------------------

PHASE_INTENTS: tuple[str, ...] = ("imitate", "non-imitate")


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: its name, the goal given to the participant, and its length."""

    name: str
    intent: str
    seconds: float = 300.0  # [s] the paper's five minutes

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[a-z][a-z0-9-]{0,31}", self.name):
            raise ProtocolError(f"phase name {self.name!r}: use 1-32 lower-case letters, digits or '-'")
        if self.intent not in PHASE_INTENTS:
            raise ProtocolError(f"phase {self.name}: intent {self.intent!r} unknown; use {', '.join(PHASE_INTENTS)}")
        if not (isinstance(self.seconds, int | float) and math.isfinite(self.seconds) and self.seconds > 0):
            raise ProtocolError(f"phase {self.name}: length must be a positive number of seconds, got {self.seconds!r}")


def paper_phases(seconds: float = 300.0) -> tuple[PhaseSpec, ...]:
    """The paper's two phases in its order: make the robot imitate you, then not."""
    return (PhaseSpec("imitate", "imitate", seconds), PhaseSpec("non-imitate", "non-imitate", seconds))


ORDER_RULES: tuple[str, ...] = ("paper", "counterbalanced", "reversed")
"""How a participant's phase order follows from the configured one (module docstring)."""


@dataclass(frozen=True)
class ProtocolConfig:
    """Phases in their base order and the rule (``order``, one of ORDER_RULES) that gives each
    participant theirs. ``counterbalance`` is the older switch: True is ``order="counterbalanced"``,
    False the base order for everyone; after construction it says whether the order is
    counterbalanced."""

    phases: tuple[PhaseSpec, ...] = field(default_factory=paper_phases)
    order: str = "paper"
    counterbalance: bool | None = None

    def __post_init__(self) -> None:
        if len(self.phases) == 0:
            raise ProtocolError("protocol needs at least one phase")
        names = [p.name for p in self.phases]
        if len(set(names)) != len(names):
            raise ProtocolError(f"protocol phase names repeat: {names}")
        if self.order not in ORDER_RULES:
            raise ProtocolError(f"phase order {self.order!r} unknown; use one of {', '.join(ORDER_RULES)}")
        if self.counterbalance is not None:
            wanted = "counterbalanced" if self.counterbalance else "paper"
            if self.order not in ("paper", wanted):
                raise ProtocolError(f"phase order {self.order!r} contradicts counterbalance={self.counterbalance}")
            object.__setattr__(self, "order", wanted)
        object.__setattr__(self, "counterbalance", self.order == "counterbalanced")

    def order_for(self, participant: Participant) -> tuple[PhaseSpec, ...]:
        """The participant's phases by the rule: "paper" the configured order, "reversed" it
        reversed, "counterbalanced" reversed for an even ordinal only."""
        if self.order == "reversed" or (self.order == "counterbalanced" and participant.ordinal % 2 == 0):
            return tuple(reversed(self.phases))
        return self.phases


# ---- the state machine ----------------------------------------------------------------

CREATED, CALIBRATION, READY, RUNNING, PAUSED, SURVEY = "created", "calibration", "ready", "running", "paused", "survey"
COMPLETED, ABORTED = "completed", "aborted"
TERMINAL_STATES = (COMPLETED, ABORTED)
NOTED_EVENTS = ("suspended", "resumed", "interrupted")
"""Entries of a session's transitions that leave the protocol's state as it was."""


@dataclass(frozen=True)
class Transition:
    """One protocol transition, in order."""

    seq: int  # 0, 1, 2, ...
    event: str  # e.g. "start_phase", "pause", "abort"
    from_state: str
    to_state: str
    phase: str | None  # the phase it concerns, if any
    time_s: float  # [s] session clock
    wall_time: float  # [s] UNIX time
    detail: str = ""


class StudyProtocol:
    """The IV-B protocol for one participant; invalid transitions raise :class:`ProtocolError`.

    Each event takes the session time ``time_s`` [s] it happens at and returns the
    :class:`Transition` made."""

    def __init__(self, participant: Participant, config: ProtocolConfig | None = None) -> None:
        if not isinstance(participant, Participant):
            raise ProtocolError("StudyProtocol needs a Participant")
        self.participant = participant
        self.config = config or ProtocolConfig()
        self.phase_order: tuple[PhaseSpec, ...] = self.config.order_for(participant)
        self.state = CREATED
        self.phase_index = 0  # index into phase_order of the current / next phase
        self.transitions: list[Transition] = []
        self.answers: dict[str, SurveyAnswers] = {}

    # -- queries
    @property
    def current_phase(self) -> PhaseSpec | None:
        """The phase being run, paused, surveyed, or about to start; None before/after."""
        if self.state in (CREATED, CALIBRATION) or self.state in TERMINAL_STATES:
            return None
        return self.phase_order[self.phase_index]

    @property
    def is_terminal(self) -> bool:
        return self.state in TERMINAL_STATES

    def allowed_events(self) -> tuple[str, ...]:
        """The events valid in the current state (for buttons in the console)."""
        table = {
            CREATED: ("begin_calibration",),
            CALIBRATION: ("finish_calibration",),
            READY: ("start_phase",),
            RUNNING: ("pause", "stop_phase"),
            PAUSED: ("resume", "stop_phase"),
            SURVEY: ("submit_survey",),
        }
        events = table.get(self.state, ())
        return events + (("abort",) if not self.is_terminal else ())

    # -- events
    def begin_calibration(self, time_s: float) -> Transition:
        return self._go("begin_calibration", CALIBRATION, time_s)

    def finish_calibration(self, time_s: float) -> Transition:
        return self._go("finish_calibration", READY, time_s)

    def start_phase(self, time_s: float) -> Transition:
        return self._go("start_phase", RUNNING, time_s)

    def pause(self, time_s: float) -> Transition:
        return self._go("pause", PAUSED, time_s)

    def resume(self, time_s: float) -> Transition:
        return self._go("resume", RUNNING, time_s)

    def stop_phase(self, time_s: float, reason: str = "stopped") -> Transition:
        """End the current phase (``reason`` "elapsed" when its time is up) and open its survey."""
        return self._go("stop_phase", SURVEY, time_s, detail=reason)

    def submit_survey(self, answers: SurveyAnswers, time_s: float) -> Transition:
        """Keep the answers of the current phase; go to the next phase or complete."""
        if not isinstance(answers, SurveyAnswers):
            raise ProtocolError("submit_survey needs SurveyAnswers")
        self._check("submit_survey")
        phase = self.phase_order[self.phase_index]
        last = self.phase_index == len(self.phase_order) - 1
        self.answers[phase.name] = answers
        transition = self._go("submit_survey", COMPLETED if last else READY, time_s, phase=phase.name)
        if not last:
            self.phase_index += 1
        return transition

    def abort(self, time_s: float, reason: str = "aborted by the experimenter") -> Transition:
        return self._go("abort", ABORTED, time_s, detail=reason)

    def note(self, event: str, time_s: float, detail: str = "") -> Transition:
        """Record something that happened to the session without changing the protocol's state
        (``suspended``, ``resumed``, ``interrupted``): kept in order with the transitions."""
        if event in NOTED_EVENTS:
            current = self.current_phase
            transition = Transition(seq=len(self.transitions), event=event, from_state=self.state, to_state=self.state,
                                    phase=None if current is None else current.name, time_s=float(time_s),
                                    wall_time=time.time(), detail=detail)
            self.transitions.append(transition)
            return transition
        raise ProtocolError(f"{event!r} is not a session note; use one of {', '.join(NOTED_EVENTS)}")

    # -- internals
    def _check(self, event: str) -> None:
        if event not in self.allowed_events():
            allowed = ", ".join(self.allowed_events()) or "nothing (the protocol has ended)"
            raise ProtocolError(f"cannot {event.replace('_', ' ')} while the protocol is {self.state}; allowed: {allowed}")

    def _go(self, event: str, to_state: str, time_s: float, detail: str = "", phase: str | None = None) -> Transition:
        self._check(event)
        if phase is None:
            current = self.current_phase  # the phase of the state being left
            phase = current.name if current is not None else None
        transition = Transition(
            seq=len(self.transitions),
            event=event,
            from_state=self.state,
            to_state=to_state,
            phase=phase,
            time_s=float(time_s),
            wall_time=time.time(),
            detail=detail,
        )
        self.state = to_state
        self.transitions.append(transition)
        return transition
