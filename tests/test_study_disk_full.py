"""A full disk ends the phase cleanly: what was written stays valid, the session is marked, the
message says how much space is needed, and later commands work. On a real, small file system
(a tmpfs mounted for the test; skipped where mounting is not allowed)."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sessions.disk_space import SessionDiskFullError
from sessions.embedded import build_behaviour_loop
from sessions.events import Event
from sessions.protocol import PhaseSpec, ProtocolConfig, StudyProtocol
from sessions.records import StepRecord
from sessions.recovery import recover_interrupted, verify_recording
from sessions.session import Session, open_participant
from sessions.storage import DB_NAME, Store

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def small_fs(tmp_path: Path) -> Iterator[Path]:
    """A 40 MiB tmpfs (a file system that really fills up)."""
    mount_point = tmp_path / "fs"
    mount_point.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(mount_point)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({result.stderr.decode().strip()[:80]})")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def fill(folder: Path, leave_bytes: int) -> Path:
    """Take all but ``leave_bytes`` of the file system (0: every last block)."""
    filler = folder / "filler"
    free = shutil.disk_usage(folder).free
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        if free - leave_bytes > 0:
            os.posix_fallocate(fd, 0, free - leave_bytes)
    finally:
        os.close(fd)
    if leave_bytes == 0:
        try:
            with open(folder / "filler-rest", "wb") as rest:
                while True:
                    rest.write(b"\0" * 4096)
                    rest.flush()
        except OSError:
            pass
    return filler


def _integrity(data: Path) -> str:
    with sqlite3.connect(data / DB_NAME) as db:
        return str(db.execute("PRAGMA integrity_check").fetchone()[0])


def _steps(data: Path) -> int:
    try:
        with sqlite3.connect(data / DB_NAME) as db:
            return int(db.execute("SELECT COUNT(*) FROM steps").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def _cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_a_disk_filling_mid_phase_ends_it_cleanly(small_fs: Path) -> None:
    data = small_fs / "data"
    run = subprocess.Popen([sys.executable, "-m", "app.cli", "session", "run", "--headless", "--speed", "realtime",
                            "--phase-seconds", "60", "--sensing", "behaviour", "--consent", "no-video", "--data-dir", str(data)],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        deadline = time.monotonic() + 90
        while _steps(data) < 4:
            assert run.poll() is None and time.monotonic() < deadline, "the phase did not run"
            time.sleep(0.1)
        filler = fill(small_fs, leave_bytes=1 << 20)  # below the low-water mark
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "disk full under" in err and "phase imitate ended at" in err and "free at least" in err
    assert _integrity(data) == "ok"
    store = Store(data)
    (row,) = store.sessions()
    assert row.status == "aborted" and store.transitions(row.session_id)[-1]["detail"] == "disk full"
    assert row.recording_path is not None and verify_recording(row.recording_path)[0]
    steps = store.step_count(row.session_id)
    store.close()
    listed = _cli("sessions", "list", "--data-dir", str(data))
    assert listed.returncode == 0 and "aborted" in listed.stdout and listed.stderr == ""
    again = _cli("session", "run", "--headless", "--phase-seconds", "2", "--sensing", "behaviour", "--data-dir", str(data))
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "a session cannot start" in again.stderr
    assert len(Store(data).sessions()) == 1 and Store(data).step_count(row.session_id) == steps
    filler.unlink()


def test_a_write_failing_outright_keeps_what_was_written(small_fs: Path) -> None:
    """No low-water mark: the disk fills under the running phase and a write fails. The reserve
    lets the end be recorded; the recording keeps what was flushed and verifies once repaired."""
    data = small_fs / "data"
    store = Store(data)
    participant = open_participant(store, "simulated", "no-video")
    protocol = StudyProtocol(participant, ProtocolConfig(phases=(PhaseSpec("imitate", "imitate", 60.0),)))
    session = Session(store, protocol, build_behaviour_loop(seed=3), low_space_bytes=0, reserve_bytes=2 << 20)
    filled: list[Path] = []

    def fill_at_step_40(event: Event) -> None:
        if isinstance(event, StepRecord) and event.step == 40 and not filled:
            filled.append(fill(small_fs, leave_bytes=0))

    session.events.subscribe(fill_at_step_40)
    started = time.monotonic()
    with pytest.raises(SessionDiskFullError, match="disk full under .*free at least"):
        session.run_protocol(speed="max")
    session.close()
    assert time.monotonic() - started < 60
    assert _integrity(data) == "ok"
    row = store.session(session.session_id)
    assert row.status == "aborted" and store.step_count(session.session_id) >= 40
    for path in small_fs.glob("filler*"):
        path.unlink()
    recover_interrupted(store)
    row = store.session(session.session_id)
    assert not row.recording_needs_repair and row.recording_path is not None and verify_recording(row.recording_path)[0]
    assert not list(data.glob(".reserve-*"))
