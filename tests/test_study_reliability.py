"""Nothing lost, nothing touched while alive: liveness from the OS lock, participant IDs from one
transaction, the survey that asks again and a session that waits to be resumed, the SQLite URI,
a damaged configuration row, leftovers of killed repairs, and the files' modes. Real processes,
real SQLite files, real Rerun recordings read back."""

from __future__ import annotations

import os
import signal
import sqlite3
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app.cli import main
from sessions.protocol import Participant
from sessions.recovery import recover_interrupted, verify_recording
from sessions.session import open_participant
from sessions.storage import DB_NAME, SCHEMA_VERSION, Store

ROOT = Path(__file__).resolve().parents[1]


def _cli(args: list[str], stdin: int | None = subprocess.PIPE) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], cwd=ROOT, stdin=stdin, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _run(args: list[str], timeout_s: float = 120.0, stdin_text: str | None = None) -> tuple[int, str, str]:
    result = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                            input=stdin_text, timeout=timeout_s, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return result.returncode, result.stdout, result.stderr


def _wait_for_output(process: subprocess.Popen[str], text: str, timeout_s: float = 90.0) -> None:
    """Read the process's stdout until a line holds ``text`` (the rest stays readable)."""
    assert process.stdout is not None
    found = threading.Event()

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            if text in line:
                found.set()
                return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert found.wait(timeout_s), f"never printed {text!r}"


def _steps(data: Path) -> int:
    try:
        with sqlite3.connect(data / DB_NAME) as db:
            return int(db.execute("SELECT COUNT(*) FROM steps").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def test_a_session_waiting_in_its_survey_is_live_and_never_recovered(tmp_path: Path) -> None:
    """Item 1: a real participant in the terminal survey for "two hours" (its row's clock fields
    moved back) is not touched by another command; the survey then completes normally."""
    data = tmp_path / "data"
    run = _cli(["session", "run", "--participant", "P01", "--headless", "--phase-seconds", "2", "--sensing", "behaviour",
                "--consent", "no-video", "--data-dir", str(data)])
    try:
        _wait_for_output(run, "Survey after phase")
        with sqlite3.connect(data / DB_NAME) as db:  # as if it had waited two hours without writing
            db.execute("UPDATE sessions SET started_wall = started_wall - 7200, heartbeat_wall = heartbeat_wall - 7200")
        status, _, err = _run(["sessions", "list", "--data-dir", str(data)])
        assert status == 0 and "recovered" not in err
        store = Store(data)
        (row,) = store.sessions()
        assert row.status == "running" and store.transitions(row.session_id)[-1]["event"] == "stop_phase"
        from sessions.recovery import is_live

        assert is_live(store, row.session_id)
        assert recover_interrupted(store) == []
        store.close()
        out, err = run.communicate("5\n4\nled\n2\n2\nfollowed\n", timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, err
    assert "completed" in out and err == ""
    store = Store(data)
    row = store.session(row.session_id)
    assert row.status == "completed" and len(store.surveys(row.session_id)) == 2
    assert not is_live(store, row.session_id)
    assert row.recording_path is not None and verify_recording(row.recording_path)[0]


def test_a_killed_session_is_not_live_and_is_recovered(tmp_path: Path) -> None:
    data = tmp_path / "data"
    run = _cli(["session", "run", "--participant", "P02", "--headless", "--phase-seconds", "2", "--sensing", "behaviour",
                "--consent", "no-video", "--data-dir", str(data)])
    _wait_for_output(run, "Survey after phase")
    run.send_signal(signal.SIGKILL)
    run.communicate(timeout=30)
    from sessions.recovery import is_live

    store = Store(data)
    (row,) = store.sessions()
    assert row.status == "running" and not is_live(store, row.session_id)
    (recovered,) = recover_interrupted(store)
    assert recovered.recording_verified and store.session(row.session_id).status == "interrupted"


def test_two_sessions_allocating_at_once_get_their_own_ids_and_ordinals(tmp_path: Path) -> None:
    """Item 7: two processes (two connections) each allocate before either creates its session."""
    first, second = Store(tmp_path), Store(tmp_path)
    a, b = open_participant(first, "simulated"), open_participant(second, "simulated")
    assert a.participant_id != b.participant_id and a.ordinal != b.ordinal
    p01, p02 = open_participant(first, "P01"), open_participant(second, "P02")
    assert len({a.ordinal, b.ordinal, p01.ordinal, p02.ordinal}) == 4
    assert p01.ordinal % 2 != p02.ordinal % 2  # counterbalanced: different phase orders
    assert open_participant(second, "P01").ordinal == p01.ordinal  # a known ID keeps its ordinal


def test_a_bad_survey_answer_is_asked_again_and_a_closed_stdin_suspends(tmp_path: Path) -> None:
    """Item 8: 7 on a 1-6 scale is asked again; stdin closing in the second survey keeps the
    session (suspended); `session resume` answers it and completes the session."""
    data = tmp_path / "data"
    status, out, err = _run(["session", "run", "--participant", "P03", "--headless", "--phase-seconds", "2",
                             "--sensing", "behaviour", "--consent", "no-video", "--data-dir", str(data)],
                            stdin_text="7\n5\nx\n4\nled\n")
    assert out.count("please answer again") == 2 and status == 2
    assert err.count("\n") == 1 and "stdin closed during the survey of phase" in err and "session resume" in err
    store = Store(data)
    (row,) = store.sessions()
    assert row.status == "suspended" and store.surveys(row.session_id)[0]["q1"] == 5
    store.close()
    status, out, err = _run(["session", "resume", row.session_id, "--headless", "--data-dir", str(data)],
                            stdin_text="3\n3\nopposite\n")
    assert status == 0, err
    store = Store(data)
    row = store.session(row.session_id)
    assert row.status == "completed" and [s["q3"] for s in store.surveys(row.session_id)] == ["led", "opposite"]
    events = [t["event"] for t in store.transitions(row.session_id)]
    assert events[-3:] == ["suspended", "resumed", "submit_survey"]
    status, out, _ = _run(["replay", row.session_id, "--check", "--data-dir", str(data)])
    assert status == 0 and "32 rows (= database)" in out
    status, _, err = _run(["session", "resume", row.session_id, "--data-dir", str(data)])
    assert status == 2 and err.count("\n") == 1 and "is completed" in err


@pytest.mark.parametrize("odd", ["with#hash", "with?query", "a#b?c=d"])
def test_newer_schema_is_refused_whatever_the_path(tmp_path: Path, odd: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Item 9: the schema guard holds for a data folder whose path has '#' or '?' in it, and
    leaves no -wal/-shm beside the refused database."""
    data = tmp_path / odd
    Store(data).close()
    with sqlite3.connect(data / DB_NAME) as db:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    listing = sorted(p.name for p in data.iterdir())
    status = main(["session", "run", "--headless", "--phase-seconds", "1", "--sensing", "behaviour", "--data-dir", str(data)])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "is newer than this shadowpsr" in err
    reader = sqlite3.connect(data / DB_NAME)  # a plain path: no URI parsing
    assert reader.execute("SELECT COUNT(*) FROM sessions").fetchone()[0] == 0  # nothing was written
    reader.close()
    assert sorted(p.name for p in data.iterdir()) == listing


def test_a_refused_database_is_not_written(tmp_path: Path) -> None:
    """Item 13: a newer database is refused without a byte of it or its write-ahead log changed,
    and, closed cleanly (no log beside it), without any file made beside it."""
    import hashlib

    data = tmp_path / "data"
    Store(data).close()
    writer = sqlite3.connect(data / DB_NAME)
    writer.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    writer.commit()  # the change is in the -wal while the writer stays open

    def state() -> dict[str, str]:
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in data.iterdir() if not p.name.endswith("-shm")}

    before = state()
    with pytest.raises(Exception, match="is newer than this shadowpsr"):
        Store(data)
    assert state() == before
    writer.close()  # the last connection: SQLite checkpoints and removes its side files
    listing = sorted(p.name for p in data.iterdir())
    assert listing == [DB_NAME]
    with pytest.raises(Exception, match="is newer than this shadowpsr"):
        Store(data)
    assert sorted(p.name for p in data.iterdir()) == listing


def test_a_damaged_config_row_breaks_no_command(tmp_path: Path) -> None:
    """Item 11: a corrupt config_json row: list and show work, recovery of a killed session works,
    the command that needs the configuration says so in one line."""
    data = tmp_path / "data"
    status, _, _ = _run(["session", "run", "--headless", "--phase-seconds", "1", "--sensing", "behaviour", "--consent",
                         "no-video", "--data-dir", str(data)])
    assert status == 0
    with sqlite3.connect(data / DB_NAME) as db:
        session_id = db.execute("SELECT session_id FROM sessions").fetchone()[0]
        db.execute("UPDATE sessions SET config_json = '{\"phases\": [1, 2' , status = 'running'")
    for command in (["sessions", "list"], ["sessions", "show", session_id], ["report", "--out", str(tmp_path / "r")]):
        status, out, err = _run(command + ["--data-dir", str(data)])
        assert status == 0 and "Traceback" not in err, err
    assert Store(data).session(session_id).status == "interrupted"  # recovered despite the row
    status, _, err = _run(["session", "resume", session_id, "--data-dir", str(data)])
    assert status == 2 and err.count("\n") == 1 and "configuration cannot be read" in err


def test_reading_commands_create_nothing(tmp_path: Path) -> None:
    """Item 13: a typo'd --data-dir is refused by every reading command, and nothing is made."""
    missing = tmp_path / "no-such-data"
    for command in (["sessions", "list"], ["sessions", "show", "X"], ["sessions", "export", "X", "-o", str(tmp_path / "e")],
                    ["replay", "X"], ["reanalyze", "X"], ["report"]):
        status, _, err = _run(command + ["--data-dir", str(missing)])
        assert status == 2 and err.count("\n") == 1 and "does not exist" in err, (command, err)
    assert sorted(tmp_path.iterdir()) == []


def test_killed_repairs_leave_nothing_and_recordings_are_stored_inside_the_data_folder(tmp_path: Path) -> None:
    """Item 13: temporary files of a repair killed mid-way are removed by the next recovery; the
    recording path is stored relative to the data folder, so a copied folder repairs its own files."""
    import shutil

    data = tmp_path / "data"
    run = _cli(["session", "run", "--participant", "P04", "--headless", "--phase-seconds", "2", "--sensing", "behaviour",
                "--consent", "no-video", "--data-dir", str(data)])
    _wait_for_output(run, "Survey after phase")
    run.send_signal(signal.SIGKILL)
    run.communicate(timeout=30)
    with sqlite3.connect(data / DB_NAME) as db:
        session_id, stored = db.execute("SELECT session_id, recording_path FROM sessions").fetchone()
    assert stored == f"recordings/{session_id}.rrd"
    leftovers = [data / "recordings" / f".{session_id}.99999999.repairing.rrd", data / "recordings" / f"{session_id}.repairing.rrd"]
    for path in leftovers:
        path.write_bytes(b"half a copy")
    copy = tmp_path / "copy"
    shutil.copytree(data, copy)
    original = (data / "recordings" / f"{session_id}.rrd").read_bytes()
    (recovered,) = recover_interrupted(Store(copy))
    assert recovered.recording_verified
    assert (data / "recordings" / f"{session_id}.rrd").read_bytes() == original  # the original is untouched
    assert sorted(p.name for p in (copy / "recordings").iterdir()) == [f"{session_id}.rrd"]


def test_sigterm_ends_a_session_cleanly(tmp_path: Path) -> None:
    """Item 13: `kill` (SIGTERM) of a running session: exit 143, session kept and marked, no
    temporary files, the recording verifies."""
    data = tmp_path / "data"
    run = _cli(["session", "run", "--headless", "--speed", "realtime", "--phase-seconds", "60", "--sensing", "behaviour",
                "--consent", "no-video", "--data-dir", str(data)])
    deadline = time.monotonic() + 60
    while _steps(data) < 4:
        assert time.monotonic() < deadline and run.poll() is None
        time.sleep(0.2)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 143 and err.strip().endswith("terminated") and "Traceback" not in err
    (row,) = Store(data).sessions()
    assert row.status == "aborted" and row.recording_path is not None and verify_recording(row.recording_path)[0]
    assert [p.name for p in (data / "recordings").iterdir()] == [f"{row.session_id}.rrd"]
    assert not list(data.glob(".reserve-*"))


def test_study_data_is_private_whatever_the_umask(tmp_path: Path) -> None:
    """Item 13: under umask 022 the data folder, recordings and database are the owner's only."""
    data = tmp_path / "data"
    old = os.umask(0o022)
    try:
        status, _, _ = _run(["session", "run", "--headless", "--phase-seconds", "1", "--sensing", "behaviour",
                             "--consent", "no-video", "--data-dir", str(data)])
    finally:
        os.umask(old)
    assert status == 0
    for path in [data, data / "recordings", data / "locks", *data.rglob("*")]:
        mode = stat.S_IMODE(path.stat().st_mode)
        assert mode & 0o077 == 0, f"{path} is {oct(mode)}"


def test_native_lines_stay_off_stderr(tmp_path: Path) -> None:
    """Item 13: a broken URDF gives our one line (quoting urdfdom), not urdfdom's own lines."""
    urdf = tmp_path / "bad.urdf"
    urdf.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
                    '<child link="b"/></joint></robot>')
    for command in (["robot", "check", "--robot", str(urdf)], ["robot", "show", "--robot", str(urdf), "--port", "0"],
                    ["console", "--robot", str(urdf), "--port", "0", "--data-dir", str(tmp_path / "d")]):
        status, _, err = _run(command, timeout_s=60)
        assert status == 2 and err.count("\n") == 1 and "not a usable URDF" in err and "limits" in err, err
    assert not (tmp_path / "d").exists()


def test_participant_row_written_with_its_session(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.create_session("S", Participant("P9", ordinal=3), {}, str(tmp_path / "recordings" / "S.rrd"))
    assert store.session("S").recording_path == str(tmp_path.resolve() / "recordings" / "S.rrd")
