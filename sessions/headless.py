"""Running a session without a screen: a phase, or the whole IV-B protocol.

What ``shadowpsr session run`` and scripts do with a :class:`sessions.session.Session`
(:meth:`~sessions.session.Session.run_phase` and
:meth:`~sessions.session.Session.run_protocol` call these), through its public operations
only; each operation takes the session's lock itself. ``speed="max"`` runs as fast as the
loop goes and records the same session times a real-time run would.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

from sessions.clock import Pacer, check_speed
from sessions.protocol import RUNNING, SURVEY, ProtocolError, SurveyAnswers

if TYPE_CHECKING:
    from sessions.session import Session

SurveyAnswerer = Callable[[str], SurveyAnswers | Mapping[str, object]]
"""``answer(phase name)``: the survey answers of that phase."""


def run_phase(session: Session, speed: str = "max") -> None:
    """Start the next phase and tick until it ends (``speed`` "realtime" paces to the camera rate)."""
    if speed not in ("max", "realtime"):
        raise ProtocolError(f"speed must be 'max' or 'realtime', got {speed!r}")
    check_speed(speed)
    session.start_phase()
    pacer = Pacer(session.clock.frame_period_s) if speed == "realtime" else None
    while session.protocol.state == RUNNING:
        session.tick()
        if pacer is not None:
            pacer.wait()


def run_protocol(session: Session, speed: str = "max", answer: SurveyAnswerer | None = None,
                 calibration: Callable[[], object] | None = None) -> str:
    """The whole protocol headless: calibration, each phase, its survey (``answer(phase)`` or the
    simulated participant's own). Returns the final state. A resumed session goes on from
    where it stopped (a survey first, if that is where)."""
    protocol = session.protocol
    if protocol.state == "created":
        session.calibrate(calibration)
    while not protocol.is_terminal:
        if protocol.state != SURVEY:
            session.run_phase(speed)
        if protocol.is_terminal:
            break
        phase = protocol.current_phase
        assert phase is not None
        answers = answer(phase.name) if answer is not None else session.simulated_answers()
        if answers is None:
            raise ProtocolError(f"phase {phase.name}: no survey answers (a real participant must answer)")
        session.submit_survey(answers)
    return protocol.state
