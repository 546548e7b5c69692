"""The IV-B protocol state machine: every valid transition, every invalid one, validation."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sessions.exceptions import SessionError
from sessions.protocol import (
    ABORTED, CALIBRATION, COMPLETED, CREATED, PAUSED, READY, RUNNING, SURVEY, Participant, PhaseSpec, StudyProtocol,
    ProtocolConfig, ProtocolError, SurveyAnswers, validate_participant_id,
)

EVENTS = ("begin_calibration", "finish_calibration", "start_phase", "pause", "resume", "stop_phase",
          "submit_survey", "abort")


def _fire(protocol: StudyProtocol, event: str, time_s: float = 0.0) -> None:
    if event == "submit_survey":
        protocol.submit_survey(SurveyAnswers(3, 4, "strategy"), time_s=time_s)
    else:
        getattr(protocol, event)(time_s=time_s)


def _walk_to(state: str) -> StudyProtocol:
    protocol = StudyProtocol(Participant("P01"))
    path = {CREATED: [], CALIBRATION: ["begin_calibration"],
            READY: ["begin_calibration", "finish_calibration"],
            RUNNING: ["begin_calibration", "finish_calibration", "start_phase"],
            PAUSED: ["begin_calibration", "finish_calibration", "start_phase", "pause"],
            SURVEY: ["begin_calibration", "finish_calibration", "start_phase", "stop_phase"]}[state]
    for event in path:
        _fire(protocol, event)
    assert protocol.state == state
    return protocol


def test_full_protocol_records_every_transition_with_its_time() -> None:
    protocol = StudyProtocol(Participant("P01", "landmarks", ordinal=1))
    events = ["begin_calibration", "finish_calibration", "start_phase", "pause", "resume", "stop_phase",
              "submit_survey", "start_phase", "stop_phase", "submit_survey"]
    for i, event in enumerate(events):
        _fire(protocol, event, time_s=float(i))
    assert protocol.state == COMPLETED and protocol.is_terminal
    assert [t.event for t in protocol.transitions] == events
    assert [t.time_s for t in protocol.transitions] == [float(i) for i in range(len(events))]
    assert [t.seq for t in protocol.transitions] == list(range(len(events)))
    assert all(b.from_state == a.to_state for a, b in zip(protocol.transitions, protocol.transitions[1:]))
    assert set(protocol.answers) == {"imitate", "non-imitate"}
    assert protocol.transitions[2].phase == "imitate" and protocol.transitions[7].phase == "non-imitate"


@pytest.mark.parametrize("state", [CREATED, CALIBRATION, READY, RUNNING, PAUSED, SURVEY])
def test_invalid_events_raise_and_change_nothing(state: str) -> None:
    allowed = set(_walk_to(state).allowed_events())
    for event in EVENTS:
        protocol = _walk_to(state)
        before = len(protocol.transitions)
        if event in allowed:
            _fire(protocol, event)
            assert len(protocol.transitions) == before + 1
        else:
            with pytest.raises(ProtocolError, match=f"while the protocol is {state}"):
                _fire(protocol, event)
            assert protocol.state == state and len(protocol.transitions) == before


@pytest.mark.parametrize("state", [COMPLETED, ABORTED])
def test_terminal_states_allow_nothing(state: str) -> None:
    protocol = _walk_to(CREATED)
    if state == ABORTED:
        protocol.abort(0.0)
    else:
        for event in ["begin_calibration", "finish_calibration", "start_phase", "stop_phase", "submit_survey",
                      "start_phase", "stop_phase", "submit_survey"]:
            _fire(protocol, event)
    assert protocol.state == state and protocol.allowed_events() == ()
    for event in EVENTS:
        with pytest.raises(ProtocolError, match="has ended"):
            _fire(protocol, event)
    assert issubclass(ProtocolError, SessionError)


def test_the_paper_order_by_default_counterbalancing_and_reversal_on_request() -> None:
    def names(ordinal: int, config: ProtocolConfig | None = None) -> list[str]:
        return [p.name for p in StudyProtocol(Participant("A", ordinal=ordinal), config).phase_order]

    assert names(3) == names(4) == ["imitate", "non-imitate"]  # IV-B: imitation first for every subject
    balanced = ProtocolConfig(order="counterbalanced")
    assert names(3, balanced) == ["imitate", "non-imitate"] and names(4, balanced) == ["non-imitate", "imitate"]
    assert names(3, ProtocolConfig(order="reversed")) == names(4, ProtocolConfig(order="reversed")) == ["non-imitate", "imitate"]
    assert ProtocolConfig(counterbalance=True).order == "counterbalanced" and balanced.counterbalance is True
    assert ProtocolConfig(counterbalance=False).order == "paper" and ProtocolConfig().counterbalance is False
    with pytest.raises(ProtocolError, match="phase order 'random' unknown"):
        ProtocolConfig(order="random")
    with pytest.raises(ProtocolError, match="contradicts"):
        ProtocolConfig(order="reversed", counterbalance=True)


def test_phase_lengths_and_order_are_configurable() -> None:
    config = ProtocolConfig(phases=(PhaseSpec("non-imitate", "non-imitate", 12.0), PhaseSpec("imitate", "imitate", 7.5)),
                            counterbalance=False)
    protocol = StudyProtocol(Participant("X9"), config)
    assert [(p.name, p.seconds) for p in protocol.phase_order] == [("non-imitate", 12.0), ("imitate", 7.5)]
    with pytest.raises(ProtocolError, match="positive number"):
        PhaseSpec("imitate", "imitate", 0.0)
    with pytest.raises(ProtocolError, match="repeat"):
        ProtocolConfig(phases=(PhaseSpec("a", "imitate"), PhaseSpec("a", "imitate")))


@pytest.mark.parametrize("bad", ["", "../x", "a/b", "a b", "x\n", "tab\there", "a\x00", ".hidden", "x" * 33, "Ünï"])
def test_bad_participant_ids_are_refused(bad: str) -> None:
    with pytest.raises(ProtocolError, match="participant ID"):
        validate_participant_id(bad)


@given(st.from_regex(r"\A[A-Za-z0-9][A-Za-z0-9_.-]{0,31}\Z"))
def test_safe_participant_ids_are_accepted(participant_id: str) -> None:
    assert Participant(participant_id).participant_id == participant_id


@pytest.mark.parametrize("q1, q2", [(0, 3), (7, 3), (3, 0), (3, 6.5), (True, 3), ("seven", 3), (float("nan"), 2)])
def test_out_of_range_survey_answers_are_refused(q1: object, q2: object) -> None:
    with pytest.raises(ProtocolError, match="survey q"):
        SurveyAnswers(q1, q2, "x")


def test_survey_accepts_the_scale_and_integral_text() -> None:
    assert SurveyAnswers(1, 6).q1 == 1
    assert SurveyAnswers("4", 5.0).q1 == 4 and SurveyAnswers("4", 5.0).q2 == 5
    with pytest.raises(ProtocolError, match="consent"):
        Participant("P1", consent="everything")


@given(st.lists(st.sampled_from(EVENTS), max_size=30))
def test_any_event_sequence_keeps_the_machine_consistent(events: list[str]) -> None:
    protocol = StudyProtocol(Participant("P02", ordinal=2))
    for i, event in enumerate(events):
        allowed, state, count = protocol.allowed_events(), protocol.state, len(protocol.transitions)
        if event in allowed:
            _fire(protocol, event, time_s=float(i))
            assert len(protocol.transitions) == count + 1 and protocol.transitions[-1].from_state == state
        else:
            with pytest.raises(ProtocolError):
                _fire(protocol, event, time_s=float(i))
            assert protocol.state == state and len(protocol.transitions) == count
    surveys = [t for t in protocol.transitions if t.event == "submit_survey"]
    assert len(protocol.answers) == len(surveys) <= 2
    assert [t.phase for t in surveys] == [p.name for p in protocol.phase_order][: len(surveys)]
