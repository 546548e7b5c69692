"""SQLite storage on a real file: round trip, migration from schema 1, refusing newer schemas."""

from __future__ import annotations

import hashlib
import sqlite3
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sessions.protocol import Participant, StudyProtocol, SurveyAnswers
from sessions.records import StepRecord
from sessions.storage import DB_NAME, MIGRATIONS, SCHEMA_VERSION, StorageError, Store, UnknownSessionError


def _step(i: int, phase: str = "imitate") -> StepRecord:
    return StepRecord(
        step=i, time_s=0.125 * (i + 1), phase=phase, robot_behaviour="Nod", person_behaviour=("Talk", "Nod")[i % 2],
        measured_robot_behaviour=None if i == 0 else "Nod", action=i % 2, observation=(i + 1) % 2,
        origin=("exploration", "exploitation")[i % 2], stage="exploration", exploration_probability=1.0 / (i + 1),
        predicted_observation=(0.25, 0.75), naive_observation=None if i == 0 else 1,
        core_test_predictions={"[0 0]": 0.5, "[0 0][1 1]": 0.125 * i}, frame_labels=("Nod", None, "Talk"),
        simulated_participant=True, test="[0 0][1 1]",
    )


def test_round_trip_of_every_table(tmp_path: Path) -> None:
    store = Store(tmp_path)
    participant = Participant("P07", "no-video", ordinal=1)
    store.create_session("S1", participant, {"phases": 2}, str(tmp_path / "S1.rrd"))
    store.add_phase("S1", "imitate", 0, "imitate", 300.0)
    store.add_phase("S1", "non-imitate", 1, "non-imitate", 300.0)
    protocol = StudyProtocol(participant)
    store.add_transition("S1", protocol.begin_calibration(time_s=0.0))
    steps = [_step(i) for i in range(5)] + [_step(i, "non-imitate") for i in range(3)]
    for record in steps:
        store.add_step("S1", record)
    store.add_survey("S1", "imitate", SurveyAnswers(5, 4, "I led, it followed", simulated=True))
    store.mark_phase("S1", "imitate", started_s=0.0, ended_s=300.0, end_reason="elapsed")
    store.set_status("S1", "completed")
    store.close()

    again = Store(tmp_path)  # a new connection reads what was committed to the file
    assert again.steps("S1") == steps
    assert again.steps("S1", phase="non-imitate") == steps[5:]
    row = again.session("S1")
    assert (row.status, row.consent, row.participant_id, row.config) == ("completed", "no-video", "P07", {"phases": 2})
    assert again.surveys("S1")[0]["q3"] == "I led, it followed" and again.surveys("S1")[0]["simulated"] == 1
    assert [t["event"] for t in again.transitions("S1")] == ["begin_calibration"]
    assert again.phases("S1")[0]["end_reason"] == "elapsed"
    assert again._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    with pytest.raises(UnknownSessionError, match="unknown session ID 'nope'"):
        again.session("nope")


def test_steps_are_committed_within_the_interval(tmp_path: Path) -> None:
    store = Store(tmp_path, commit_interval_s=0.0)
    store.create_session("S2", Participant("P1"), {}, None)
    store.add_step("S2", _step(0))
    reader = sqlite3.connect(tmp_path / DB_NAME)  # another connection sees it without close()
    assert reader.execute("SELECT COUNT(*) FROM steps").fetchone()[0] == 1


def test_migration_from_schema_1_keeps_data(tmp_path: Path) -> None:
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.executescript(MIGRATIONS[0] + "; PRAGMA user_version = 1;")
    db.execute("INSERT INTO participants VALUES ('P2', 1, 'full-video', 0, 0.0)")
    db.execute("INSERT INTO sessions VALUES ('OLD', 'P2', 'completed', 0.0, 1.0, 1, 'h', '{}', NULL)")
    db.commit()
    db.close()
    store = Store(tmp_path)
    assert store.schema_version == SCHEMA_VERSION > 1
    assert store.session("OLD").status == "completed" and store.session("OLD").heartbeat_wall is None
    store.create_session("NEW", Participant("P3"), {}, None)
    store.add_step("NEW", _step(1))
    store.commit()
    assert store.steps("NEW")[0].frame_labels == ("Nod", None, "Talk")


def test_newer_schema_is_refused_and_left_untouched(tmp_path: Path) -> None:
    Store(tmp_path).close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.execute("PRAGMA journal_mode=DELETE")
    db.commit()
    db.close()
    before = hashlib.sha256((tmp_path / DB_NAME).read_bytes()).hexdigest()
    listing = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(StorageError, match=f"schema version {SCHEMA_VERSION + 1} is newer"):
        Store(tmp_path)
    assert hashlib.sha256((tmp_path / DB_NAME).read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


def test_unusable_data_dirs_give_one_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    with pytest.raises(StorageError, match="cannot be created"):
        Store(blocker / "data")
    with pytest.raises(StorageError, match="not a directory"):
        Store(blocker)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / DB_NAME).write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StorageError, match="not a shadowpsr database"):
        Store(tmp_path / "junk")


_behaviour = st.sampled_from(["Nod", "Talk", "None"])
_probability = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.builds(
    StepRecord, step=st.just(0), time_s=st.floats(0, 1e4, allow_nan=False), phase=st.just("imitate"),
    robot_behaviour=_behaviour, person_behaviour=_behaviour, measured_robot_behaviour=st.none() | _behaviour,
    action=st.integers(0, 1), observation=st.integers(0, 1), origin=st.sampled_from(["exploration", "exploitation"]),
    stage=st.sampled_from(["exploration", "discovery", "exploitation"]), exploration_probability=_probability,
    predicted_observation=st.tuples(_probability, _probability), naive_observation=st.none() | st.integers(0, 1),
    core_test_predictions=st.dictionaries(st.sampled_from(["[0 0]", "[1 1]", "[0 1][1 0]"]), _probability),
    frame_labels=st.lists(st.none() | _behaviour, max_size=5).map(tuple), simulated_participant=st.booleans(),
    test=st.sampled_from(["", "[0 0][1 1]"])), min_size=1, max_size=6))
def test_any_steps_round_trip(tmp_path_factory: pytest.TempPathFactory, records: list[StepRecord]) -> None:
    store = Store(tmp_path_factory.mktemp("db"))
    store.create_session("S", Participant("P1"), {}, None)
    numbered = [replace(r, step=i) for i, r in enumerate(records)]
    for record in numbered:
        store.add_step("S", record)
    store.close()
    assert Store(store.data_dir).steps("S") == numbered
