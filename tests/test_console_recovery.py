"""A console killed mid-phase (SIGKILL, a real process) is recovered by the next console start.

The first console runs the embedded default (synthetic camera, perception, simulated WAM);
a raw websocket client registers a participant and starts the first phase, and once steps
are committed the process is killed. A second console on the same data folder marks the
session interrupted, repairs its recording (which then verifies) and says so at start.
"""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from wire_client import WireClient

from sessions.recovery import verify_recording
from sessions.storage import DB_NAME, Store

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _console(data_dir: Path, port: int) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "app.cli", "console", "--port", str(port), "--data-dir", str(data_dir),
               "--phase-seconds", "120"]
    return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _wait_for_line(process: subprocess.Popen[str], text: str, timeout_s: float = 120.0) -> str:
    assert process.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if text in line:
            return line
        if not line and process.poll() is not None:
            break
    raise AssertionError(f"the console never printed {text!r}")


def _steps(data_dir: Path) -> int:
    try:
        with sqlite3.connect(data_dir / DB_NAME) as db:
            return int(db.execute("SELECT COUNT(*) FROM steps").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


@pytest.mark.slow
def test_a_console_killed_mid_phase_is_recovered_at_the_next_start(tmp_path: Path) -> None:
    data = tmp_path / "data"
    port = _free_port()
    first = _console(data, port)
    try:
        _wait_for_line(first, "open http")
        client = WireClient(port)
        client.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant", timeout=30)
        client.wait_for(lambda m: "sim-001" in str(m), timeout=30)  # the form's suggested ID has arrived: ours replaces it
        client.set_value("Participant ID", "P-killed")
        client.click("Register participant")
        client.wait_for(lambda m: "**CALIBRATION**" in str(m.get("updates", "")), timeout=60)
        client.click("5. Finish calibration")
        client.wait_for(lambda m: "**READY**" in str(m.get("updates", "")), timeout=30)
        client.click("Start phase (S)")
        deadline = time.monotonic() + 60
        while _steps(data) < 3:  # steps of the running phase are committed
            assert first.poll() is None and time.monotonic() < deadline, "the phase did not run"
            time.sleep(0.2)
        os.kill(first.pid, signal.SIGKILL)
        first.wait(timeout=30)
        client.close()
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()

    before = Store(data)
    (running,) = before.sessions(status="running")  # the kill left it running
    steps_at_kill = before.step_count(running.session_id)
    before.close()

    second = _console(data, _free_port())
    try:
        _wait_for_line(second, "open http")
        second.send_signal(signal.SIGTERM)
        _, stderr = second.communicate(timeout=120)  # closing compacts the recording: slow on a busy machine
    finally:
        if second.poll() is None:
            second.kill()
            second.wait()
    assert f"recovered session {running.session_id}: interrupted" in stderr
    after = Store(data)
    row = after.session(running.session_id)
    assert row.status == "interrupted" and row.participant_id == "P-killed"
    assert after.step_count(running.session_id) == steps_at_kill >= 3
    assert after.transitions(running.session_id)[-1]["event"] == "interrupted"
    assert row.recording_path is not None and verify_recording(row.recording_path)[0]
