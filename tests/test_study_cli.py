"""The study commands end to end, and every kind of bad input: one line, exit 2, data untouched."""

from __future__ import annotations

import hashlib
import io
import sqlite3
from pathlib import Path

import pytest

from app.cli import main
from sessions.storage import DB_NAME, SCHEMA_VERSION, Store


def _digest(folder: Path) -> dict[str, str]:
    """Every recording's bytes and the database's content (WAL checkpoints move bytes between files)."""
    digest = {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
              for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.startswith(DB_NAME)}
    with sqlite3.connect(f"file:{folder / DB_NAME}?mode=ro", uri=True) as db:
        dump = "\n".join(db.iterdump()) + str(db.execute("PRAGMA user_version").fetchone())
    digest[DB_NAME] = hashlib.sha256(dump.encode()).hexdigest()
    return digest


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture
def data_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    folder = tmp_path / "data"
    status, out, _ = _run(["session", "run", "--headless", "--phase-seconds", "4", "--sensing", "behaviour",
                           "--consent", "no-video", "--data-dir", str(folder)], capsys)
    assert status == 0 and "completed, 64 steps" in out
    return folder


def _session_id(folder: Path) -> str:
    return Store(folder).sessions()[0].session_id


def test_list_show_check_export_reanalyze_report(data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session_id = _session_id(data_dir)
    status, out, _ = _run(["sessions", "list", "--data-dir", str(data_dir)], capsys)
    assert status == 0 and session_id in out and "completed" in out
    status, out, _ = _run(["sessions", "show", session_id, "--data-dir", str(data_dir)], capsys)
    assert status == 0 and "phase 1 imitate: 32 steps" in out and "survey non-imitate: Q1" in out
    status, out, _ = _run(["replay", session_id, "--check", "--data-dir", str(data_dir)], capsys)
    assert status == 0 and "loop/action" in out and "64 rows (= database)" in out
    for fmt in ("csv", "parquet"):
        target = tmp_path / f"export-{fmt}"
        status, out, _ = _run(["sessions", "export", session_id, "--format", fmt, "--no-video", "-o", str(target),
                               "--data-dir", str(data_dir)], capsys)
        assert status == 0 and (target / f"steps.{fmt}").is_file() and (target / "recording.rrd").is_file()
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "export-parquet" / "steps.parquet").num_rows == 64
    assert len((tmp_path / "export-csv" / "steps.csv").read_text().strip().splitlines()) == 65
    status, out, _ = _run(["reanalyze", session_id, "--learner", "naive", "--data-dir", str(data_dir)], capsys)
    assert "Table II of the paper's learner re-run" in out and "->" in out
    assert status == 0 and "imitate" in out and "non-imitate" in out
    status, out, _ = _run(["report", "--out", str(tmp_path / "report"), "--data-dir", str(data_dir)], capsys)
    report = (tmp_path / "report" / "report.md").read_text()
    assert status == 0 and "Table I" in report and "Table II" in report and (tmp_path / "report" / "match-rates.png").is_file()


def test_unknown_session_id(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = _digest(data_dir)
    for command in (["sessions", "show", "nope"], ["replay", "nope", "--check"], ["reanalyze", "nope"],
                    ["sessions", "export", "nope"]):
        status, _, err = _run(command + ["--data-dir", str(data_dir)], capsys)
        assert status == 2 and err.count("\n") == 1 and "unknown session ID 'nope'" in err
    assert _digest(data_dir) == before


def test_corrupt_or_truncated_recording(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session_id = _session_id(data_dir)
    recording = Path(Store(data_dir).session(session_id).recording_path)
    recording.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])
    before = _digest(data_dir)
    status, _, err = _run(["replay", session_id, "--check", "--data-dir", str(data_dir)], capsys)
    assert status == 2 and err.count("\n") == 1 and "verify failed" in err
    assert _digest(data_dir) == before


def test_newer_schema_database(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with sqlite3.connect(data_dir / DB_NAME) as db:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 5}")
    before = _digest(data_dir)
    status, _, err = _run(["sessions", "list", "--data-dir", str(data_dir)], capsys)
    assert status == 2 and err.count("\n") == 1 and "is newer than this shadowpsr" in err
    assert _digest(data_dir) == before


def test_out_of_range_survey_answer(tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("7\n3\nled\n"))
    folder = tmp_path / "data"
    status, out, err = _run(["session", "run", "--participant", "P01", "--headless", "--phase-seconds", "1",
                             "--sensing", "behaviour", "--data-dir", str(folder)], capsys)
    assert "survey q1: '7' is not an integer 1-6; please answer again" in out  # asked again, not aborted
    assert status == 2 and err.count("\n") == 1 and "stdin closed during the survey of phase" in err
    (row,) = Store(folder).sessions()
    assert row.status == "suspended" and Store(folder).step_count(row.session_id) == 8  # kept, resumable


def test_unwritable_data_dir_and_bad_participant(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    status, _, err = _run(["sessions", "list", "--data-dir", str(blocker / "data")], capsys)
    assert status == 2 and err.count("\n") == 1 and "does not exist" in err  # a reading command makes nothing
    status, _, err = _run(["session", "run", "--headless", "--data-dir", str(blocker / "data")], capsys)
    assert status == 2 and err.count("\n") == 1 and "cannot be created" in err
    status, _, err = _run(["session", "run", "--participant", "../etc", "--headless", "--data-dir", str(tmp_path / "d")], capsys)
    assert status == 2 and err.count("\n") == 1 and "participant ID" in err
