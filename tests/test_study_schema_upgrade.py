"""Databases written by earlier schemas reach today's, by either road, on real SQLite files.

Two earlier layouts reached version 4 and beyond differently: one took slot 4 for the notes
table (schema 4), the other kept slot 4 empty and added slot 5 (recordings by their path in
the data folder, ``recording_needs_repair``). The files are built here exactly as those
versions wrote them (frozen SQL, not today's migrations), filled, and then opened by today's
Store and commands.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from app.cli import main
from sessions.events import Note
from sessions.storage import DB_NAME, MIGRATIONS, SCHEMA_VERSION, Store

# What slot 4 held in the layout with notes (frozen as written then).
NOTES_V4 = """
    CREATE TABLE notes (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        seq INTEGER NOT NULL,
        time_s REAL NOT NULL,
        wall_time REAL NOT NULL,
        kind TEXT NOT NULL,
        author TEXT NOT NULL,
        text TEXT NOT NULL,
        PRIMARY KEY (session_id, seq)
    );
"""
# What slots 4 and 5 held in the layout without notes (frozen as written then).
EMPTY_V4 = "SELECT 1;"
PATHS_V5 = """
    ALTER TABLE sessions ADD COLUMN recording_needs_repair INTEGER NOT NULL DEFAULT 0;
    UPDATE sessions SET recording_path = 'recordings/' || session_id || '.rrd'
    WHERE substr(recording_path, -length('/recordings/' || session_id || '.rrd')) = '/recordings/' || session_id || '.rrd';
"""


def _old_database(data: Path, later: list[str]) -> None:
    """Schema 1-3 as they are, then ``later`` as the old version ran them, with one session in it."""
    data.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(data / DB_NAME)
    for version, script in enumerate([*MIGRATIONS[:3], *later], start=1):
        db.executescript(script)
        db.execute(f"PRAGMA user_version = {version}")
    recording = data / "recordings" / "S-old.rrd"  # stored by its absolute path before version 5
    stored = "recordings/S-old.rrd" if len(later) >= 2 else str(recording)
    db.execute("INSERT INTO participants VALUES ('P01', 1, 'full-video', 0, 0.0)")
    db.execute("INSERT INTO sessions (session_id, participant_id, status, started_wall, ended_wall, pid, hostname,"
               " config_json, recording_path) VALUES ('S-old', 'P01', 'completed', 0.0, 9.0, 1, 'h', '{}', ?)", (stored,))
    db.execute("INSERT INTO phases (session_id, name, ordinal, intent, planned_seconds, started_s, ended_s, end_reason)"
               " VALUES ('S-old', 'imitate', 0, 'imitate', 300.0, 0.0, 3.0, 'stopped')")
    if later[0] == NOTES_V4:
        db.execute("INSERT INTO notes VALUES ('S-old', 0, 1.5, 0.0, 'note', 'experimenter', 'camera bumped')")
    db.commit()
    db.close()


def _columns(db_path: Path) -> dict[str, list[tuple[object, ...]]]:
    """Every table's columns (name, type, not null, default, primary key), to compare layouts."""
    db = sqlite3.connect(db_path)
    try:
        tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")]
        return {t: [tuple(c[1:]) for c in db.execute(f"PRAGMA table_info({t})")] for t in tables}
    finally:
        db.close()


@pytest.mark.parametrize("later", [[NOTES_V4], [EMPTY_V4, PATHS_V5]], ids=["4 with notes", "4 empty + 5"])
def test_an_older_database_reaches_todays_schema_and_keeps_its_data(tmp_path: Path, later: list[str]) -> None:
    data = tmp_path / "data"
    _old_database(data, later)
    fresh = tmp_path / "fresh"
    Store(fresh).close()

    store = Store(data)
    assert store.schema_version == SCHEMA_VERSION
    assert store.integrity_check() == "ok"
    row = store.session("S-old")
    assert row.status == "completed" and row.recording_needs_repair is False
    assert row.recording_path == str(data.resolve() / "recordings" / "S-old.rrd")  # inside the folder it was copied to
    stored_path = store._db.execute("SELECT recording_path FROM sessions WHERE session_id='S-old'").fetchone()[0]
    assert stored_path == "recordings/S-old.rrd"
    kept = [n["text"] for n in store.notes("S-old")]
    assert kept == (["camera bumped"] if later == [NOTES_V4] else [])
    store.add_note("S-old", Note(len(kept), "note", "experimenter", "written after the upgrade", 2.0, 0.0))
    assert store.final_learners("S-old") == {}  # stored before schema 7: its Table II is a refit (sessions.report)
    store.set_final_learner("S-old", "imitate", {"core_tests": ["[0 0]"]})
    assert store.final_learners("S-old") == {"imitate": {"core_tests": ["[0 0]"]}}
    assert [n["text"] for n in store.notes("S-old")][-1] == "written after the upgrade"
    store.close()
    assert _columns(data / DB_NAME) == _columns(fresh / DB_NAME)  # the same layout as a new database


def test_the_commands_read_an_upgraded_database(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    _old_database(data, [EMPTY_V4, PATHS_V5])
    assert main(["sessions", "show", "S-old", "--data-dir", str(data)]) == 0
    assert main(["sessions", "list", "--data-dir", str(data)]) == 0
    out = capsys.readouterr().out
    assert "S-old" in out and "status completed" in out


def test_a_database_at_todays_version_is_not_migrated_again(tmp_path: Path) -> None:
    Store(tmp_path).close()
    before = _columns(tmp_path / DB_NAME)
    store = Store(tmp_path)
    assert store.schema_version == SCHEMA_VERSION == len(MIGRATIONS)
    store.close()
    assert _columns(tmp_path / DB_NAME) == before
