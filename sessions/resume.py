"""Go on with a stored session that stopped between phases (``shadowpsr session resume``).

A session is resumable when it was suspended (no terminal was left to answer a survey) or
killed while it waited between phases (interrupted in a survey or before a phase): nothing
of a phase is lost then. Its protocol is rebuilt by replaying the stored transitions and
survey answers through :class:`~sessions.protocol.StudyProtocol`; the session's clock goes
on from its last stored time, and the recording of the rest is merged into the session's
recording when it closes (sessions.recovery.merge_resumed). A session interrupted in the
middle of a phase is not resumed: a phase of the paper runs start to end with the same
initial conditions (IV-B); its stored steps are kept as they are.
"""

from __future__ import annotations

from sessions.protocol import (
    NOTED_EVENTS, READY, SURVEY, Participant, PhaseSpec, ProtocolConfig, ProtocolError, StudyProtocol, SurveyAnswers,
    Transition,
)
from sessions.storage import SessionRow, Store

RESUMABLE_STATUSES = ("suspended", "interrupted")


def rebuild_protocol(store: Store, row: SessionRow) -> StudyProtocol:
    """The session's protocol as it stood when it stopped; ProtocolError if it cannot go on."""
    if row.status not in RESUMABLE_STATUSES:
        raise ProtocolError(f"session {row.session_id} is {row.status}: only a suspended or interrupted session can be resumed")
    if row.config_error is not None:
        raise ProtocolError(f"session {row.session_id}: its stored configuration cannot be read ({row.config_error})")
    try:
        phases = tuple(PhaseSpec(str(p["name"]), str(p["intent"]), float(p["seconds"])) for p in row.config["phases"])
    except (KeyError, TypeError, ValueError) as error:
        raise ProtocolError(f"session {row.session_id}: its stored phases cannot be read ({error})") from None
    participant = Participant(row.participant_id, row.consent, row.ordinal, simulated=row.simulated)
    protocol = StudyProtocol(participant, ProtocolConfig(phases=phases, counterbalance=False))  # stored in its order
    answers = {s["phase"]: SurveyAnswers(s["q1"], s["q2"], s["q3"], bool(s["simulated"])) for s in store.surveys(row.session_id)}
    for stored in store.transitions(row.session_id):
        transition = Transition(**{k: v for k, v in stored.items() if k != "session_id"})
        _replay(protocol, transition, answers)
    if protocol.state not in (SURVEY, READY):
        phase = protocol.current_phase
        where = f"during phase {phase.name}" if phase is not None else f"while {protocol.state}"
        raise ProtocolError(f"session {row.session_id} stopped {where}: a phase cannot be resumed in the middle "
                            f"(its {store.step_count(row.session_id)} steps are kept)")
    return protocol


def _replay(protocol: StudyProtocol, stored: Transition, answers: dict[str, SurveyAnswers]) -> None:
    """Apply one stored transition (keeping the stored record itself, wall time included)."""
    if stored.event in NOTED_EVENTS:
        protocol.transitions.append(stored)
        return
    time_s = stored.time_s
    if stored.event == "submit_survey":
        if stored.phase not in answers:
            raise ProtocolError(f"the survey of phase {stored.phase} is stored without its answers")
        protocol.submit_survey(answers[stored.phase], time_s)
    elif stored.event == "stop_phase":
        protocol.stop_phase(time_s, reason=stored.detail)
    elif stored.event == "abort":
        protocol.abort(time_s, reason=stored.detail)
    elif stored.event in ("begin_calibration", "finish_calibration", "start_phase", "pause", "resume"):
        getattr(protocol, stored.event)(time_s)
    else:
        raise ProtocolError(f"stored transition {stored.seq} has an unknown event {stored.event!r}")
    protocol.transitions[-1] = stored
