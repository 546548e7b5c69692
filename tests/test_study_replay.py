"""The replay of a session: the arm in 3D, notes, `replay --check` on phases ended early, and a
recording read while it is still written (replay --check and export of a running session).

Sessions run the real loop on the behaviour level with the simulated WAM (ConfusionSensor +
ArmRig: the frame streams and the arm's poses are real, the steps fast), stored in a real
SQLite file and recorded to a real .rrd read back with the SDK and `rerun rrd verify`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from robot.model import RobotModel
from sessions import entities as E
from sessions.embedded import build_behaviour_loop
from sessions.protocol import ABORTED, COMPLETED, PhaseSpec, ProtocolConfig, StudyProtocol
from sessions.recovery import entity_row_counts, has_footer, verify_recording
from sessions.session import Session, open_participant
from sessions.snapshot import late_notes_layer, open_recording
from sessions.storage import Store

ROOT = Path(__file__).resolve().parents[1]
PHASE_S = 5.0


def _session(folder: Path, seed: int = 0, consent: str = "full-video") -> Session:
    store = Store(folder)
    participant = open_participant(store, "simulated", consent)
    phases = (PhaseSpec("imitate", "imitate", PHASE_S), PhaseSpec("non-imitate", "non-imitate", PHASE_S))
    protocol = StudyProtocol(participant, ProtocolConfig(phases=phases, counterbalance=False))
    return Session(store, protocol, build_behaviour_loop(seed=seed, robot="wam4"))


def _ticks(session: Session, n: int) -> None:
    for _ in range(n):
        session.tick()


def _check(session: Session, capsys: pytest.CaptureFixture[str]) -> str:
    status = main(["replay", session.session_id, "--check", "--data-dir", str(session.store.data_dir)])
    out, err = capsys.readouterr()
    assert status == 0, err
    return out


def _frames_line(out: str, entity: str) -> int:
    line = next(line for line in out.splitlines() if line.split() and line.split()[0] == entity)
    return int(line.split()[1])


@pytest.mark.parametrize("ending", ["stop phase", "abort", "emergency stop"])
def test_check_passes_when_a_phase_ends_early(tmp_path: Path, capsys: pytest.CaptureFixture[str], ending: str) -> None:
    """Frames off any step boundary (47, 53, an E-STOP from another thread mid-phase): the check
    derives the frames from the phases' start and end in the database."""
    session = _session(tmp_path / "data", seed=len(ending))
    session.calibrate()
    session.start_phase()
    if ending == "stop phase":
        _ticks(session, 47)
        session.stop_phase(reason="stopped by the experimenter")
        session.submit_survey({"q1": 4, "q2": 3, "q3": "led"})
        session.run_phase()
        session.submit_survey({"q1": 2, "q2": 2, "q3": "did the opposite"})
        assert session.state == COMPLETED
        frames = 47 + round(PHASE_S * 30)
    elif ending == "abort":
        _ticks(session, 53)
        session.abort()
        frames = 53
    else:
        def stop_mid_phase() -> None:  # from another thread, at whatever frame the loop is on by then
            while session.clock.frames < 40:
                time.sleep(0.001)
            session.emergency_stop(by="observer, client 2")

        stopper = threading.Thread(target=stop_mid_phase)  # not a timer: on a fast machine the phase ends first
        stopper.start()
        while session.state != ABORTED:
            session.tick()
            time.sleep(0.002)
        stopper.join()
        frames = session.clock.frames
        assert 0 < frames < PHASE_S * 30 and session.robot_stopped
    session.close()
    out = _check(session, capsys)
    for entity in (E.ROBOT_Q_MEASURED, E.arm_link("wam_link4"), E.arm_link("wam_tool")):
        assert _frames_line(out, entity) == frames, (entity, out)
    phases = session.store.phases(session.session_id)
    assert phases[0]["end_reason"] in ("stopped by the experimenter", "aborted")
    if ending == "emergency stop":
        aborts = [t for t in session.store.transitions(session.session_id) if t["event"] == "abort"]
        assert aborts[0]["detail"] == "emergency stop (observer, client 2)"


def test_the_arm_is_posed_by_the_measured_joints(tmp_path: Path) -> None:
    """Each moving link's recorded pose is the forward kinematics of that frame's measured joints;
    the geometry is static, logged once per visual object."""
    from rerun.chunk import RrdReader

    session = _session(tmp_path / "data", seed=3)
    session.calibrate()
    session.start_phase()
    _ticks(session, 40)
    session.abort()
    session.close()
    path = session.recording_path
    measured: list[list[float]] = []
    translations: list[list[float]] = []
    static_entities = set()
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entity = str(chunk.entity_path).lstrip("/")
        if chunk.is_static:
            static_entities.add(entity)
            continue
        batch = chunk.to_record_batch()
        if entity == E.ROBOT_Q_MEASURED:
            measured += batch.column("Scalars:scalars").to_pylist()
        elif entity == E.arm_link("wam_tool"):
            translations += batch.column("Transform3D:translation").to_pylist()
    model = RobotModel.load("wam4")
    assert len(measured) == len(translations) == 40
    for q, translation in zip(measured[::7], translations[::7]):
        expected = model.forward_kinematics(np.asarray(q))["wam_tool"][:3, 3]
        assert np.allclose(np.asarray(translation).reshape(-1), expected, atol=1e-5)
    assert len({q[0] for q in measured}) > 1  # the arm moved
    geometry = {e for e in static_entities if e.startswith(E.ARM + "/") and e.count("/") == 3}
    assert len(geometry) == len(model.visual_model.geometryObjects)
    assert E.WALL_CAMERA in static_entities and entity_row_counts(path)[E.SHADOW_IMAGE] >= 2


def test_notes_are_stored_recorded_listed_exported_and_replayed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session = _session(tmp_path / "data", seed=5)
    session.add_note("participant sat down")
    session.calibrate()
    session.start_phase()
    _ticks(session, 31)
    session.add_note("participant laughed", author="experimenter, client 0")
    session.add_note("observer 3 took the experimenter role", author="console", kind="role")
    for bad in ("", "   ", "x" * 5000):
        with pytest.raises(Exception, match="note"):
            session.add_note(bad)
    session.emergency_stop(by="experimenter")
    session.add_note("pressed because the arm came close to the lamp")  # after the end: database only
    store = session.store
    session.close()
    with pytest.raises(Exception, match="closed"):
        session.add_note("too late")
    notes = store.notes(session.session_id)
    assert [n["seq"] for n in notes] == [0, 1, 2, 3] and notes[1]["time_s"] == pytest.approx(31 / 30)
    assert entity_row_counts(session.recording_path)[E.NOTES] == 3
    out = _check(session, capsys)
    assert "1 written after the session ended" in out
    data = ["--data-dir", str(store.data_dir)]
    assert main(["sessions", "show", session.session_id, *data]) == 0
    shown = capsys.readouterr().out
    assert "participant laughed" in shown and "[role] console: observer 3 took" in shown and "arm came close" in shown
    assert main(["sessions", "export", session.session_id, "-o", str(tmp_path / "export"), *data]) == 0
    capsys.readouterr()
    assert len((tmp_path / "export" / "notes.csv").read_text().strip().splitlines()) == 1 + 4
    opened = open_recording(store, session.session_id)
    layer = late_notes_layer(store, session.session_id, opened, tmp_path / "late.rrd")
    assert layer is not None and entity_row_counts(layer)[E.NOTES] == 1


def test_a_running_session_is_checked_and_exported_as_a_snapshot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """While the session runs its recording has no footer: check and export read a snapshot cut at
    one session time for the recording and the tables alike; afterwards the whole session."""
    session = _session(tmp_path / "data", seed=7, consent="landmarks")
    session.calibrate()
    session.start_phase()
    _ticks(session, 95)  # 3 steps at 1 Hz, and a partial one
    session.flush()
    assert not has_footer(session.recording_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert not verify_recording(session.recording_path)[0]
    out = _check(session, capsys)
    assert "is still running" in out and "a snapshot up to session time 3.00 s" in out
    assert _frames_line(out, E.ROBOT_Q_MEASURED) == 90 and _frames_line(out, E.LOOP_ACTION) == 3
    data = ["--data-dir", str(session.store.data_dir)]
    target = tmp_path / "live-export"
    assert main(["sessions", "export", session.session_id, "-o", str(target), *data]) == 0
    err = capsys.readouterr().err
    assert "still running" in err and "cut at the same time" in err
    exported = target / "recording.rrd"
    assert verify_recording(exported)[0] and has_footer(exported)
    assert entity_row_counts(exported)[E.LOOP_ACTION] == len((target / "steps.csv").read_text().strip().splitlines()) - 1 == 3
    _ticks(session, 200)  # the phase goes on meanwhile
    assert session.state == "survey"
    session.submit_survey({"q1": 5, "q2": 5, "q3": "copied"})
    session.abort()
    assert has_footer(session.recording_path)  # finished at the end, before close()
    out = _check(session, capsys)
    assert "still running" not in out and _frames_line(out, E.ROBOT_Q_MEASURED) == 150
    session.close()


def _listening(ports: set[int]) -> dict[int, set[str]]:
    """Local addresses listening on each of ``ports`` (from /proc/net/tcp and tcp6)."""
    found: dict[int, set[str]] = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, port = local.split(":")
            if state == "0A" and int(port, 16) in ports:
                found.setdefault(int(port, 16), set()).add(address)
    return found


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_replay_serves_the_viewer_on_loopback_only(tmp_path: Path) -> None:
    session = _session(tmp_path / "data", seed=9)
    session.calibrate()
    session.start_phase()
    _ticks(session, 30)
    session.abort()
    session.close()
    grpc, web = _free_port(), _free_port()
    command = [sys.executable, "-m", "app.cli", "replay", session.session_id, "--web", "--port", str(grpc),
               "--web-port", str(web), "--data-dir", str(tmp_path / "data")]
    replay = subprocess.Popen(command, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(_listening({grpc, web})) < 2 and time.monotonic() < deadline and replay.poll() is None:
            time.sleep(0.2)
        listening = _listening({grpc, web})
        assert set(listening) == {grpc, web}, (listening, replay.poll())
        assert all(addresses == {"0100007F"} for addresses in listening.values()), listening  # 127.0.0.1 only
    finally:
        replay.terminate()
        replay.wait(timeout=20)
    deadline = time.monotonic() + 10
    while _listening({grpc, web}) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _listening({grpc, web})  # the viewer went with the command
