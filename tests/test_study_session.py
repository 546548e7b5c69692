"""A Session over the real interaction loop: the whole protocol headless, pause/resume, abort,
emergency stop, and a real process killed with SIGKILL then recovered."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sessions import entities as E
from sessions.events import SessionClosed
from sessions.protocol import PAUSED, ProtocolConfig, ProtocolError, StudyProtocol, Transition, paper_phases
from sessions.records import StepRecord
from sessions.recovery import entity_row_counts, max_time_s, recover_interrupted, verify_recording
from sessions.embedded import build_behaviour_loop
from sessions.session import Session, open_participant
from sessions.storage import DB_NAME, Store

STEP_RATE = 8.0


def _session(data_dir: Path, seconds: float, participant: str = "simulated") -> Session:
    store = Store(data_dir)
    person = open_participant(store, participant, "landmarks")
    protocol = StudyProtocol(person, ProtocolConfig(phases=paper_phases(seconds)))
    return Session(store, protocol, build_behaviour_loop(seed=person.ordinal))


def test_full_protocol_headless_stores_and_records_every_step(tmp_path: Path) -> None:
    session = _session(tmp_path, seconds=15.0)
    seen: list[object] = []
    session.events.subscribe(seen.append)
    assert session.run_protocol(speed="max") == "completed"
    session.emergency_stop()  # after the end: the robot stops, the session stays completed
    session.close()
    store = session.store
    per_phase = round(15.0 * STEP_RATE)
    assert [len(store.steps(session.session_id, p.name)) for p in session.protocol.phase_order] == [per_phase, per_phase]
    assert store.session(session.session_id).status == "completed"
    assert len(store.surveys(session.session_id)) == 2 and all(s["simulated"] for s in store.surveys(session.session_id))
    counts = entity_row_counts(session.recording_path)
    for entity in E.STEP_ENTITIES:
        assert counts[entity] == 2 * per_phase, entity
    assert counts[E.PROTOCOL] == len(store.transitions(session.session_id)) == 8
    assert counts[E.SURVEY] == 2 and counts[E.CAMERA_IMAGE] == 0  # landmarks consent: no frames kept
    kinds = [type(event) for event in seen]
    assert kinds.count(StepRecord) == 2 * per_phase and kinds.count(Transition) == 8 and kinds[-1] is SessionClosed
    assert verify_recording(session.recording_path)[0]
    times = [t["time_s"] for t in store.transitions(session.session_id)]
    assert times == sorted(times) and times[-1] == pytest.approx(30.0, abs=0.2)


def test_pause_resume_does_not_count_paused_time_and_abort_keeps_data(tmp_path: Path) -> None:
    session = _session(tmp_path, seconds=5.0)
    session.calibrate()
    session.start_phase()
    for _ in range(30):
        session.tick()
    session.pause()
    assert session.state == PAUSED
    elapsed = session.phase_elapsed_s
    assert session.tick() is False and session.phase_elapsed_s == elapsed
    with pytest.raises(ProtocolError, match="cannot start phase while the protocol is paused"):
        session.start_phase()
    with pytest.raises(ProtocolError, match="survey q1"):
        session.submit_survey({"q1": 9, "q2": 3})
    session.resume()
    while session.state == "running":
        session.tick()
    assert session.state == "survey" and session.phase_elapsed_s == pytest.approx(5.0, abs=0.2)
    with pytest.raises(ProtocolError, match="survey q2"):
        session.submit_survey({"q1": 3, "q2": 0, "q3": ""})
    assert session.state == "survey" and session.store.surveys(session.session_id) == []
    session.submit_survey({"q1": 3, "q2": 4, "q3": "tried to lead"})
    session.start_phase()
    for _ in range(10):
        session.tick()
    session.emergency_stop()
    session.close()
    store = Store(tmp_path)
    row = store.session(session.session_id)
    assert row.status == "aborted"
    assert store.transitions(session.session_id)[-1]["detail"] == "emergency stop"
    assert store.step_count(session.session_id) == round(5.0 * STEP_RATE) + 10 * STEP_RATE // 30
    assert verify_recording(session.recording_path)[0]


def _kill_child(data_dir: Path) -> tuple[float, int]:
    """Start a real-time session in a subprocess, SIGKILL it mid-phase; (kill wall time, steps seen)."""
    command = [sys.executable, "-m", "app.cli", "session", "run", "--headless", "--speed", "realtime",
               "--phase-seconds", "60", "--sensing", "behaviour", "--data-dir", str(data_dir)]
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        seen = 0
        while seen < 20:  # 2.5 s of steps committed
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
            assert time.monotonic() < deadline, "the session did not start"
            time.sleep(0.2)
            if (data_dir / DB_NAME).exists():
                try:
                    with sqlite3.connect(data_dir / DB_NAME) as db:
                        seen = db.execute("SELECT COUNT(*) FROM steps").fetchone()[0]
                except sqlite3.OperationalError:
                    seen = 0
        time.sleep(0.37)
        killed_at = time.time()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return killed_at, seen


@pytest.mark.slow
def test_a_killed_session_is_recovered_with_everything_up_to_the_kill(tmp_path: Path) -> None:
    killed_at, seen = _kill_child(tmp_path)
    store = Store(tmp_path)
    (running,) = store.sessions(status="running")
    recovered = recover_interrupted(store)
    assert [r.session_id for r in recovered] == [running.session_id]
    assert recovered[0].recording_verified and store.session(running.session_id).status == "interrupted"
    assert verify_recording(running.recording_path)[0]
    assert store.step_count(running.session_id) >= seen
    counts = entity_row_counts(running.recording_path)
    assert counts[E.LOOP_ACTION] >= seen - 8  # the recording's last flush is at most ~0.5 s old
    session_time_at_kill = killed_at - running.started_wall
    assert max_time_s(running.recording_path) <= session_time_at_kill
    assert store.transitions(running.session_id)[-1]["event"] == "interrupted"
    assert recover_interrupted(store) == []  # done once


@pytest.mark.slow
def test_embedded_pixels_session_records_video_and_model_per_consent(tmp_path: Path) -> None:
    from sessions.embedded import build_embedded_loop
    from sessions.recording_check import check_session_recording

    store = Store(tmp_path)
    person = open_participant(store, "simulated", "full-video")
    protocol = StudyProtocol(person, ProtocolConfig(phases=paper_phases(2.0)))
    session = Session(store, protocol, build_embedded_loop(seed=1))
    assert session.run_protocol(speed="max") == "completed"
    session.close()
    lines = check_session_recording(store, session.session_id)  # raises on any mismatch
    counts = entity_row_counts(session.recording_path)
    frames = counts[E.ROBOT_Q_MEASURED]
    assert frames == 2 * 2.0 * 30 and counts[E.CAMERA_IMAGE] == frames // 2
    assert 0 < counts[E.OVERLAY_POINTS] <= frames and counts[E.GESTURE_LABEL] == frames
    assert any("robot/model" in line and " 1 static" in line for line in lines)
    from sessions.export import export_session

    exported = export_session(store, session.session_id, tmp_path / "export", fmt="csv", no_video=True)
    shared = entity_row_counts(next(p for p in exported.files if p.suffix == ".rrd"))
    assert shared[E.CAMERA_IMAGE] == 0 and shared[E.OVERLAY_POINTS] == counts[E.OVERLAY_POINTS]
