"""The console's vocabulary: its states and actions, the status snapshot the panels read, and
the errors a browser is shown (app.console.controller raises them, app.console.forms shows them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sessions.loop import InteractionLoop
from sessions.protocol import SCALE_MAX, SCALE_MIN, SurveyAnswers
from sessions.records import FrameRecord
from sessions.views import SessionStatus

SETUP = "setup"
"""The console's state before the first participant is registered (else: the protocol's state)."""
PROTOCOL_ACTIONS = frozenset({"finish_calibration", "start_phase", "pause", "resume", "stop_phase", "submit_survey", "abort"})
"""Console actions that are protocol events: allowed exactly when the protocol allows them."""
WIZARD_ACTIONS = frozenset({"set_marker_colour", "record_gesture"})
"""Calibration wizard steps: allowed while the protocol's calibration is open."""
BETWEEN_SESSIONS = frozenset({"new_participant", "choose_sources"})
"""Allowed when no session is open (before the first, or after one ended)."""
PAUSED_BY_NO_EXPERIMENTER = "no experimenter"
RECENT_SESSIONS = 3  # ended sessions listed in the status panel

LoopFactory = Callable[..., InteractionLoop]
"""(seed, first phase's intent, robot, camera) -> the participant's loop (sessions.embedded.build_console_loop);
called with ``paper_exact=True`` as well when the experimenter asks for Algorithm 1 as written."""


class ControlError(Exception):
    """A change the acting client may not make now; the message says why (shown to that client)."""


class NotExperimenter(ControlError):
    """An observer (or the participant's screen) tried to change the session."""


class NotConnected(ControlError):
    """A client that is not a verified screen of this console asked for something."""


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
    phase_number: int  # 1-based position of the current phase in the order (0 before the first)
    phase_elapsed_s: float  # [s] run in the phase (pauses do not count); 0 between phases
    phase_length_s: float  # [s]
    session_clock_s: float  # [s] the session's clock
    steps_in_phase: int
    emergency_stopped: bool
    camera_lost: bool
    paused_by: str | None  # "experimenter", "camera", "error", PAUSED_BY_NO_EXPERIMENTER
    end_detail: str  # why an ended session ended ("" while it runs)
    allowed: frozenset[str]
    events: tuple[tuple[float, str], ...]
    last_error: str | None
    suggested_survey: tuple[int, int, str] | None  # a simulated participant's own answers
    next_participant_id: str  # the registration form's suggestion ("" for a real person)
    next_phase_order: tuple[str, ...]  # the paper order (the registration form chooses the rule)
    recent_sessions: tuple[tuple[str, str], ...]  # (session ID, completed / aborted / interrupted), newest first
    robot: str  # the robot shown in the 3D view
    camera: str = "synthetic"  # the camera source of the next (or open) session
    robot_driver: str = "simulated driver"  # how the robot is driven, in words


@dataclass(frozen=True)
class TickOutcome:
    """What one call of the loop thread did: a frame of the phase ran, or a preview was read."""

    ran: bool
    preview: FrameRecord | None = None


NO_ANSWER = "–"
"""What the survey's rating fields show until the participant chooses: no answer is ever preset."""

SCALE_CHOICES = (NO_ANSWER, *(str(v) for v in range(SCALE_MIN, SCALE_MAX + 1)))
"""The rating fields' options (the paper's 1-6 scale, IV-B)."""


def validate_survey(q1: int | float | str, q2: int | float | str, q3: str, simulated: bool = False) -> SurveyAnswers:
    """Q1, Q2 on the paper's 1-6 scale (IV-B), chosen (never the untouched field), Q3 a non-empty
    description of the strategy."""
    ratings = []
    for name, value in (("Q1", q1), ("Q2", q2)):
        if value is None or value == NO_ANSWER or value == "":
            raise InvalidField(name, f"choose an answer from {SCALE_MIN} to {SCALE_MAX}")
        try:
            number = float(value)
        except ValueError:
            raise InvalidField(name, f"choose a whole number from {SCALE_MIN} to {SCALE_MAX}") from None
        if int(number) != number or not SCALE_MIN <= int(number) <= SCALE_MAX:
            raise InvalidField(name, f"choose a whole number from {SCALE_MIN} to {SCALE_MAX}")
        ratings.append(int(number))
    strategy = q3.strip()
    if not strategy:
        raise InvalidField("Q3", "please describe the strategy in a few words")
    return SurveyAnswers(ratings[0], ratings[1], strategy, simulated=simulated)
