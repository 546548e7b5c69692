"""Read models of a session: immutable snapshots a user interface shows, made by the session.

A :class:`SessionStatus` is replaced (never changed) after every change of the session, so
any thread can read the latest one without a lock; a :class:`PsrSnapshot` is computed on
request under the session's lock (it reads the learner the loop is updating).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from psr.controller import Algorithm1Controller
from psr.table2 import extension_table
from psr.sequences import format_test
from sessions.protocol import PAUSED, RUNNING, SURVEY, SurveyAnswers

if TYPE_CHECKING:
    from sessions.loop import InteractionLoop
    from sessions.protocol import StudyProtocol


@dataclass(frozen=True)
class PsrSnapshot:
    """The PSR as a screen shows it (paper IV-A controller, IV-C Table II)."""

    stage: str  # "exploration", "discovery" or "exploitation"
    exploration_probability: float  # alpha of Algorithm 1
    core_test_predictions: dict[str, float] = field(default_factory=dict)  # test -> Pr(test | h)
    table2: tuple[tuple[str, str, float], ...] = ()  # (prefix, most likely test, pseudo-probability)


def psr_snapshot(controller: Algorithm1Controller) -> PsrSnapshot:
    """Stage, alpha, core-test predictions and Table II of the controller's learner now."""
    table = tuple((format_test(row.prefix), format_test(row.best_test), float(row.pseudo_probability))
                  for row in extension_table(controller.learner))
    return PsrSnapshot(stage=str(controller.stage), exploration_probability=float(controller.exploration_probability_),
                       core_test_predictions=dict(controller.core_test_predictions()), table2=table)


@dataclass(frozen=True)
class SessionStatus:
    """Where one session is, as of its last change."""

    session_id: str
    participant_id: str
    simulated: bool  # the person is a simulated participant
    state: str  # the protocol's state (sessions.protocol: created ... completed, aborted)
    allowed_events: tuple[str, ...]  # the protocol events valid now (StudyProtocol.allowed_events)
    phase_order: tuple[str, ...]
    current_phase: str | None
    phase_length_s: float | None  # [s] planned length of the current phase
    phase_elapsed_s: float  # [s] run in the current phase (pauses do not count); 0 between phases
    now_s: float  # [s] the session clock
    steps_in_phase: int  # 0 between phases
    camera_lost: bool
    suggested_answers: SurveyAnswers | None  # a simulated participant's own answers, during the survey
    end_detail: str = ""  # once ended: why ("emergency stop (observer, client 4)", "aborted by the experimenter")
    notes: int = 0  # notes stamped on the session so far


def session_status(session_id: str, protocol: StudyProtocol, loop: InteractionLoop, camera_lost: bool,
                   suggested: SurveyAnswers | None, notes: int) -> SessionStatus:
    """The status of a session now (its ``suggested`` answers shown only while the survey is open)."""
    phase = protocol.current_phase
    between_phases = protocol.state not in (RUNNING, PAUSED, SURVEY)  # no phase clock to show
    last = protocol.transitions[-1] if protocol.transitions else None
    return SessionStatus(
        session_id=session_id, participant_id=protocol.participant.participant_id,
        simulated=loop.simulated_participant, state=protocol.state,
        allowed_events=protocol.allowed_events(),
        phase_order=tuple(p.name for p in protocol.phase_order),
        current_phase=None if phase is None else phase.name,
        phase_length_s=None if phase is None else float(phase.seconds),
        phase_elapsed_s=0.0 if between_phases else loop.clock.phase_elapsed_s, now_s=loop.clock.now_s,
        steps_in_phase=0 if between_phases else loop.step_index,
        camera_lost=camera_lost, suggested_answers=suggested if protocol.state == SURVEY else None,
        end_detail=last.detail if last is not None and protocol.is_terminal else "",
        notes=notes,
    )
