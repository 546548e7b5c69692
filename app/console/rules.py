"""The rules of the console's controls: which action each protocol state allows, and what
a valid form value is (paper IV-B: pseudonymous IDs, the 1-6 survey scale)."""

from __future__ import annotations

import re

from app.console.backend import ConsoleState
from sessions.protocol import PHASE_INTENTS

PARTICIPANT_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,31}$")  # as sessions.protocol
SURVEY_SCALE = (1, 6)  # paper IV-B: Q1 and Q2 rated 1 (not true) to 6 (very true)
PHASE_NAMES = PHASE_INTENTS  # one phase per intent: "imitate", "non-imitate"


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
ALLOWED: dict[str, frozenset[ConsoleState]] = {
    "new_participant": frozenset({ConsoleState.SETUP, ConsoleState.FINISHED}),
    "release_emergency_stop": frozenset(ConsoleState),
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
    return frozenset(name for name, states in ALLOWED.items() if state in states)


def validate_participant_id(value: str) -> str:
    """A pseudonymous ID: letters, digits, '-' and '_' only (no path characters, no spaces)."""
    value = value.strip()
    if not value:
        raise InvalidField("Participant ID", "required (a pseudonym such as P07)")
    if not PARTICIPANT_ID_PATTERN.match(value):
        raise InvalidField(
            "Participant ID", "use 1-32 letters, digits, '.', '-' or '_', starting with a letter or digit "
            "(no spaces or slashes)"
        )
    if value in (".", "..") or value == "simulated":
        raise InvalidField("Participant ID", f"{value!r} is reserved")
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
