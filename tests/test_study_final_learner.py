"""The robot's own final learner is stored with each phase and Table II of the report is built
from it; sessions stored without it fall back to the refit, and the report says which. The
protocol's order rule and the paper-exact controller are stored with the session and reported."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from psr.table2 import Table2Inputs, extension_table, prefix_counts, table2_inputs
from sessions.embedded import build_behaviour_loop
from sessions.protocol import ProtocolConfig, StudyProtocol, paper_phases
from sessions.report import stored_final_learners, write_report
from sessions.session import Session, open_participant
from sessions.storage import DB_NAME, Store


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_each_phase_keeps_the_robots_final_learner(tmp_path: Path) -> None:
    store = Store(tmp_path)
    person = open_participant(store, "simulated")
    loop = build_behaviour_loop(seed=3)
    session = Session(store, StudyProtocol(person, ProtocolConfig(phases=paper_phases(20.0))), loop)
    kept: dict[str, Table2Inputs] = {}

    def at_phase_end(event: object) -> None:  # the learner as the phase ends, before the next phase replaces it
        if getattr(event, "event", None) == "stop_phase":
            kept[event.phase] = table2_inputs(loop.controller.learner, loop.controller.history_)  # type: ignore[attr-defined]

    session.events.subscribe(at_phase_end)
    assert session.run_protocol(speed="max") == "completed"
    session.close()
    finals, problems = stored_final_learners(store, session.session_id)
    assert problems == {} and set(finals) == {"imitate", "non-imitate"}
    for phase, inputs in finals.items():
        steps = store.steps(session.session_id, phase)
        pairs = [(s.action, s.observation) for s in steps]
        assert inputs.core_tests == kept[phase].core_tests
        np.testing.assert_allclose(inputs.numerators, kept[phase].numerators)
        np.testing.assert_allclose(inputs.denominators, kept[phase].denominators)
        assert (inputs.counts == prefix_counts(pairs)).all() and inputs.counts.sum() == len(steps) == 160
    # the two phases' learners are different learners (a fresh controller per phase, IV-B)
    assert extension_table(finals["imitate"]) != extension_table(finals["non-imitate"]) or \
        not np.allclose(finals["imitate"].denominators, finals["non-imitate"].denominators)
    store.close()


def test_an_aborted_phase_keeps_its_learner_too(tmp_path: Path) -> None:
    store = Store(tmp_path)
    person = open_participant(store, "simulated")
    session = Session(store, StudyProtocol(person, ProtocolConfig(phases=paper_phases(20.0))), build_behaviour_loop(seed=4))
    session.calibrate()
    session.start_phase()
    for _ in range(200):
        session.tick()
    session.emergency_stop()
    session.close()
    finals, _ = stored_final_learners(store, session.session_id)
    assert list(finals) == ["imitate"] and int(finals["imitate"].counts.sum()) == len(store.steps(session.session_id))
    store.close()


def test_report_reads_table2_from_the_final_learner_and_says_where_it_refits(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    status, out, _ = _run(["session", "run", "--headless", "--phase-seconds", "6", "--sensing", "behaviour", "--count", "2",
                           "--consent", "no-video", "--data-dir", str(data)], capsys)
    assert status == 0 and out.count("completed, 96 steps") == 2
    store = Store(data)
    first, second = (row.session_id for row in store.sessions())
    report = write_report(store, tmp_path / "report").read_text()
    table2 = report.split("## Table II")[1].split("##")[0]
    assert table2.count("| final learner |") == 4 and "| refit |" not in table2 and "Refit instead" not in table2

    # the first session as one recorded before the final learner was stored; the second with a damaged record
    db = sqlite3.connect(data / DB_NAME)
    db.execute("UPDATE phases SET final_learner_json=NULL WHERE session_id=?", (first,))
    db.execute("UPDATE phases SET final_learner_json='{\"core_tests\": [\"[0 0]\"]}' WHERE session_id=? AND name='imitate'",
               (second,))
    db.commit()
    db.close()
    report = write_report(store, tmp_path / "report").read_text()
    table2 = report.split("## Table II")[1].split("## Online")[0]
    assert table2.count("| final learner |") == 1 and table2.count("| refit |") == 3
    assert "Refit instead of the robot's final learner (3 phases)" in table2
    assert f"imitate ({first}): recorded before the final learner was stored" in table2
    assert f"imitate ({second}): Table II inputs: malformed record" in table2
    store.close()


def test_order_rule_and_paper_exact_are_stored_and_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    status, out, _ = _run(["session", "run", "--headless", "--phase-seconds", "3", "--sensing", "behaviour", "--order",
                           "reversed", "--paper-exact", "--data-dir", str(data)], capsys)
    assert status == 0 and "phases non-imitate then imitate (reversed order)" in out and "paper-exact Algorithm 1" in out
    status, out, _ = _run(["session", "run", "--headless", "--phase-seconds", "3", "--sensing", "behaviour", "--count", "2",
                           "--data-dir", str(data)], capsys)
    assert status == 0 and out.count("phases imitate then non-imitate (paper order)") == 2  # odd and even ordinals alike
    store = Store(data)
    rows = store.sessions()
    status, out, _ = _run(["sessions", "show", rows[0].session_id, "--data-dir", str(data)], capsys)
    assert status == 0 and "phase order rule reversed, Algorithm 1 paper-exact" in out
    assert [row.config["phase_order_rule"] for row in rows] == ["reversed", "paper", "paper"]
    assert [row.config["paper_exact"] for row in rows] == [True, False, False]
    assert [p["name"] for p in store.phases(rows[0].session_id)] == ["non-imitate", "imitate"]
    sessions = write_report(store, tmp_path / "report").read_text().split("## Sessions")[1].split("##")[0]
    assert f"| {rows[0].session_id} | completed | non-imitate then imitate | reversed | paper-exact |" in sessions
    assert f"| {rows[2].session_id} | completed | imitate then non-imitate | paper | improved |" in sessions
    store.close()


def test_paper_exact_reaches_the_controller_of_every_loop() -> None:
    from app.commands_sessions import _build_loop

    for sensing in ("behaviour",):
        exact, _ = _build_loop(sensing, 1, 0.0, paper_exact=True)
        improved, _ = _build_loop(sensing, 1, 0.0)
        assert exact.controller.paper_exact and exact.controller.min_samples == 0 and not exact.controller.cover_outcomes
        assert not improved.controller.paper_exact and improved.controller.cover_outcomes
        exact.set_phase("non-imitate")  # a fresh controller per phase stays paper-exact
        assert exact.controller.paper_exact
