"""A study session on a ROS 2 arm: `session run --robot-driver ros2` against the fake controller node.

The fake joint_trajectory_controller runs in this process (its own node and DDS participant,
loopback only); the session drives it through the command line, in real time, and its
recording must hold the joints the fake arm published on /joint_states. A driver that stops
the arm by itself (stale joint states) is the session's emergency stop, never a crash.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ros2_support import DOMAIN_ID, require_ros, unique_namespace, wait_until

require_ros()

from app.cli import main  # noqa: E402
from robot.model import RobotModel  # noqa: E402
from robot.ros2_fake_controller import FakeTrajectoryController  # noqa: E402
from sessions import entities as E  # noqa: E402
from sessions.recovery import scalar_rows  # noqa: E402
from sessions.storage import Store  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def fake_arm(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # the rerun CLI (recording compaction) writes under $HOME
    model = RobotModel.load("wam4")
    namespace = unique_namespace("session")
    fake = FakeTrajectoryController(model.joint_names, model.rest, namespace=namespace, domain_id=DOMAIN_ID)
    try:
        yield model, namespace, fake
    finally:
        fake.close()


@pytest.mark.xfail(reason="open: beside the browser tests the session ends aborted now and then (1 to 3 runs in 4 of the full suite); cause not found yet, the assertion message names how each phase ended", strict=False)
def test_a_two_phase_session_drives_the_ros2_arm_and_records_its_measured_joints(fake_arm, tmp_path: Path) -> None:
    model, namespace, fake = fake_arm
    data = tmp_path / "data"
    started = time.monotonic()
    # The session runs in its own process, as it would against a real controller. (On a busy machine it has
    # ended "aborted, 0 steps" now and then, in this process and in its own: the message below says why.)
    done = subprocess.run([sys.executable, "-m", "app.cli", "session", "run", "--headless", "--robot-driver",
                           f"ros2:{namespace}", "--ros-domain-id", str(DOMAIN_ID), "--phase-seconds", "2", "--seed", "4",
                           "--data-dir", str(data)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    store = Store(data, create=False)
    (row,) = store.sessions()
    phases, notes = store.phases(row.session_id), store.notes(row.session_id)  # why, if it did not complete
    store.close()
    ended = [line for line in out.splitlines() if " steps" in line]
    reasons = [(phase.get("intent"), phase.get("end_reason")) for phase in phases]
    assert "completed, 4 steps" in out, f"{reasons} {ended} {notes}"  # short: pytest elides a long message's middle
    assert f"ROS 2 driver ros2:{namespace}" in out, out
    assert row.config["robot_driver"] == f"ros2:{namespace}" and row.config["speed"] == "realtime"
    recording = row.recording_path
    measured = np.array(scalar_rows(recording, E.ROBOT_Q_MEASURED))  # (frames, 4) [rad]
    commanded = np.array(scalar_rows(recording, E.ROBOT_Q_COMMANDED))
    assert measured.shape == commanded.shape == (120, model.nq)  # 2 phases x 2 s x 30 frames
    # Every recorded measurement is a /joint_states message of the fake arm, not the command.
    published = np.array([q for _, q in fake.history])  # (ticks, 4) [rad], every message it sent
    nearest = np.abs(measured[:, None, :] - published[None, :, :]).max(axis=2).min(axis=1)
    assert nearest.max() < 1e-12
    assert np.ptp(measured, axis=0).max() > 0.01  # the arm gestured
    lag = np.abs(measured - commanded).max()
    assert 1e-4 < lag < 0.05  # the arm follows its commands, a little behind (the driver's lead)
    # Real time: 4 s of phases took at least 4 s of wall time.
    assert time.monotonic() - started > 4.0


def test_a_driver_that_stops_the_arm_is_the_sessions_emergency_stop(fake_arm, tmp_path: Path) -> None:
    """The fake's joint states stop mid-phase: the driver's watchdog holds the arm, the session
    ends aborted with the reason and a "robot stopped" alert, and the loop does not crash."""
    from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver
    from sessions.embedded import build_arm_rig, default_controller_factory, embodied_config
    from sessions.events import Alert
    from sessions.loop import InteractionLoop
    from sessions.participants import IntentParticipant
    from sessions.protocol import ABORTED, PhaseSpec, ProtocolConfig, StudyProtocol
    from sessions.sensing import ConfusionSensor
    from sessions.session import Session, open_participant

    model, namespace, fake = fake_arm
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=DOMAIN_ID))
    driver.connect()
    try:
        config = embodied_config(seed=2, keep_images=False)
        rig, _ = build_arm_rig("wam4", driver=driver)
        loop = InteractionLoop(config, IntentParticipant(seed=2, step_rate_hz=config.step_rate_hz),
                               default_controller_factory(2, step_rate_hz=config.step_rate_hz),
                               ConfusionSensor(seed=2), rig)
        store = Store(tmp_path / "data")
        participant = open_participant(store, "simulated")
        protocol = StudyProtocol(participant, ProtocolConfig(phases=(PhaseSpec("imitate", "imitate", 20.0),)))
        session = Session(store, protocol, loop)
        alerts: list[Alert] = []
        session.events.subscribe(lambda event: alerts.append(event) if isinstance(event, Alert) else None)
        session.calibrate()
        runner = threading.Thread(target=session.run_phase, kwargs={"speed": "realtime"})
        runner.start()
        wait_until(lambda: session.now_s > 1.0, 10.0, "a second of the phase")
        fake.stall()
        runner.join(timeout=10.0)
        assert not runner.is_alive()
        assert session.state == ABORTED and session.robot_stopped
        # The watchdog or the next command finds the joint states stale, whichever comes first.
        assert [a.kind for a in alerts] == ["robot stopped"] and "joint states" in alerts[0].message
        (abort,) = [t for t in store.transitions(session.session_id) if t["event"] == "abort"]
        assert abort["detail"].startswith("emergency stop (robot driver: ") and "joint states" in abort["detail"]
        assert len(driver.stops) == 1 and not driver.armed  # one hold, nothing sent after it
        session.close()
        assert store.session(session.session_id).status == "aborted"
        store.close()
    finally:
        driver.close()


def test_no_controller_on_the_topic_is_one_line_and_nothing_is_written(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    namespace = unique_namespace("absent")
    for command in (["session", "run", "--headless"], ["console", "--port", "0"]):
        data = tmp_path / command[0]
        status = main([*command, "--robot-driver", f"ros2:{namespace}", "--ros-domain-id", str(DOMAIN_ID),
                       "--data-dir", str(data)])
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(err) == 1, err
        assert f"--robot-driver ros2:{namespace}" in err[0] and f"no message on {namespace}/joint_states" in err[0]
        assert not data.exists()
