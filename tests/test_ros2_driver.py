"""Ros2TrajectoryDriver against a fake joint_trajectory_controller node in this process (real ROS 2, loopback).

Tracking through renamed and reordered joints, the emergency stop, the stale-state
watchdog, the following-error watchdog, limit refusal before anything is sent, slow moves
and ``robot check --driver ros2``. The commands run in real time (a few seconds each).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from ros2_support import DOMAIN_ID, require_ros, unique_namespace, wait_until

require_ros()

from app.cli import main  # noqa: E402
from robot.drivers import DriverStateError  # noqa: E402
from robot.exceptions import LimitError, RobotConfigError  # noqa: E402
from robot.gestures import GesturePlayer  # noqa: E402
from robot.model import RobotModel  # noqa: E402
from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver  # noqa: E402
from robot.ros2_fake_controller import FakeTrajectoryController  # noqa: E402

DT = 0.04  # [s] the gesture player's step (25 Hz)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.load("wam4")


def lab_names(model: RobotModel) -> list[str]:
    """The controller's joint names: not the model's (the driver must map them)."""
    return [f"lab_arm/{name}_ctrl" for name in model.joint_names]


def make_rig(model: RobotModel, **config: object) -> tuple[FakeTrajectoryController, Ros2TrajectoryDriver]:
    namespace = unique_namespace("arm")
    fake = FakeTrajectoryController(lab_names(model), model.rest, namespace=namespace, domain_id=DOMAIN_ID,
                                    published_order=[2, 0, 3, 1], robot_description=model.urdf_xml)
    # Joint states may pause on a loaded test machine: half a second before the watchdog trips
    # (its own test sets a shorter time).
    settings = dict(namespace=namespace, joint_map=tuple(zip(model.joint_names, lab_names(model))), domain_id=DOMAIN_ID,
                    stale_after_s=0.5)
    settings.update(config)
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(**settings))  # type: ignore[arg-type]
    driver.connect()
    return fake, driver


def stream(driver: Ros2TrajectoryDriver, player: GesturePlayer, plan: list[tuple[str, float]], t0: float = 0.0) -> float:
    """Play ``plan`` [(behaviour, seconds)] through the driver in real time; returns the loop time reached."""
    start = time.monotonic()
    t = t0
    for behaviour, seconds in plan:
        player.set_behaviour(behaviour)
        for _ in range(int(round(seconds / DT))):
            t += DT
            driver.command(player.step(DT), t)
            delay = start + (t - t0) - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return t


def tracking_errors(driver: Ros2TrajectoryDriver) -> np.ndarray:
    """|measured - commanded| (n_commands, nq) [rad], measured at each command's scheduled time."""
    history = driver.measurement_history()
    stamps = np.array([m.stamp_s for m in history])
    measured = np.array([m.positions for m in history])
    rows = [np.abs(np.array([np.interp(when, stamps, measured[:, j]) for j in range(measured.shape[1])]) - q)
            for _, when, q in driver.sent_history() if stamps[0] <= when <= stamps[-1]]
    return np.array(rows)


def test_driver_tracks_nod_talk_none_through_mapped_joints(model: RobotModel) -> None:
    fake, driver = make_rig(model)
    try:
        player = GesturePlayer(model)
        stream(driver, player, [("Nod", 3.0), ("Talk", 3.0), ("None", 1.6)])
        time.sleep(0.3)
        errors = tracking_errors(driver)
        commanded = np.array([q for _, _, q in driver.sent_history()])
        assert np.abs(commanded - model.rest).max() > 0.01  # the arm really moved
        assert len(errors) > 150
        assert errors.max() < 0.01, errors.max(axis=0)  # 0.12 rad/s at most, 20 ms servo lag
        assert fake.rejected == [] and driver.fault is None
        # The measurements arrived in model order despite the controller's names and order.
        np.testing.assert_allclose(driver.measured_positions(), fake.positions(), atol=0.02)
        assert driver.measurement().age_s() < 0.1
    finally:
        driver.close()
        fake.close()


def test_emergency_stop_holds_the_measured_pose_and_refuses_commands(model: RobotModel) -> None:
    fake, driver = make_rig(model)
    try:
        player = GesturePlayer(model)
        t = stream(driver, player, [("Nod", 2.5)])
        driver.emergency_stop()
        hold = driver.stops[-1].hold
        assert driver.stops[-1].reason == "emergency stop"
        time.sleep(0.4)
        np.testing.assert_allclose(fake.desired(), hold, atol=1e-9)  # the controller holds the pose sent
        still = fake.positions()
        time.sleep(0.2)
        assert np.abs(fake.positions() - still).max() < 1e-4
        with pytest.raises(DriverStateError, match="stopped"):
            driver.command(player.step(DT), t + DT)
        driver.resume()
        with pytest.raises(LimitError, match="move_to"):  # far from where the arm stopped
            driver.command(model.rest + np.array([0.0, 0.0, 0.0, 0.2]), t + 2 * DT)
        driver.command(driver.measured_positions(), t + 3 * DT)  # from the measured pose it streams again
        assert driver.armed
    finally:
        driver.close()
        fake.close()


def test_watchdog_stops_the_arm_when_joint_states_go_stale(model: RobotModel) -> None:
    fake, driver = make_rig(model, stale_after_s=0.3)
    try:
        player = GesturePlayer(model)
        t = stream(driver, player, [("Nod", 2.0)])
        fake.stall()
        stalled_at = time.monotonic()
        wait_until(lambda: driver.fault is not None, 2.0, "the watchdog")
        assert time.monotonic() - stalled_at < 1.0
        assert "stale" in driver.fault  # type: ignore[operator]
        assert not driver.armed
        with pytest.raises(DriverStateError):
            driver.command(player.step(DT), t + DT)
        time.sleep(0.3)
        still = fake.positions()
        time.sleep(0.2)
        assert np.abs(fake.positions() - still).max() < 1e-4  # the arm holds
        fake.stall(False)
        driver.resume()
        assert driver.armed and driver.fault is None
    finally:
        driver.close()
        fake.close()


def test_limits_are_refused_before_anything_is_sent(model: RobotModel) -> None:
    fake, driver = make_rig(model)
    try:
        rest = model.rest.copy()
        driver.command(rest, 0.0)
        wait_until(lambda: fake.received >= 1, 2.0, "the first segment")
        sent = fake.received
        upper = driver.monitor.upper
        beyond = rest.copy()
        beyond[3] = upper[3] + 0.01
        with pytest.raises(LimitError, match="outside"):
            driver.command(beyond, 10.0)
        fast = rest.copy()
        fast[1] += 0.35 * DT * 1.5  # 1.5 x the joint speed limit
        with pytest.raises(LimitError, match="velocity"):
            driver.command(fast, DT)
        jerk = rest.copy()
        jerk[1] += 0.3 * DT  # within the speed limit, but from rest in one step: 7.5 rad/s^2
        with pytest.raises(LimitError, match="acceleration"):
            driver.command(jerk, DT)
        with pytest.raises(RobotConfigError, match="shape"):
            driver.command(rest[:3], DT)
        time.sleep(0.2)
        assert fake.received == sent  # nothing left the driver
        np.testing.assert_allclose(fake.desired(), rest, atol=1e-9)  # and nothing was clipped and sent
        assert driver.armed  # a refused command is not a fault
        with pytest.raises(DriverStateError, match="ahead"):
            driver.command(rest, 60.0)
    finally:
        driver.close()
        fake.close()


def test_move_to_reaches_a_pose_and_a_lagging_arm_trips_the_following_watchdog(model: RobotModel) -> None:
    fake, driver = make_rig(model)
    try:
        target = model.rest + np.array([0.1, -0.08, 0.05, 0.12])
        duration = driver.move_to(target, speed_fraction=1.0)
        assert 0.5 < duration < 3.0
        assert np.abs(driver.measured_positions() - target).max() < 0.01
    finally:
        driver.close()
        fake.close()
    namespace = unique_namespace("slow")
    fake = FakeTrajectoryController(model.joint_names, model.rest, namespace=namespace, domain_id=DOMAIN_ID,
                                    servo_time_constant_s=3.0)  # an arm that barely follows
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=DOMAIN_ID, stale_after_s=0.5))
    try:
        driver.connect()
        with pytest.raises(DriverStateError, match="from its command"):
            driver.move_to(model.rest + np.array([0.0, 0.0, 0.0, 0.3]), speed_fraction=1.0)
        assert "controller active" in driver.fault  # type: ignore[operator]
    finally:
        driver.close()
        fake.close()


def test_connect_names_what_is_missing(model: RobotModel) -> None:
    namespace = unique_namespace("missing")
    fake = FakeTrajectoryController(lab_names(model), model.rest, namespace=namespace, domain_id=DOMAIN_ID)
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=DOMAIN_ID,
                                                          connect_timeout_s=0.6))  # no joint map
    try:
        with pytest.raises(DriverStateError, match="lacks joints wam_joint1"):
            driver.connect()
        with pytest.raises(DriverStateError, match="not connected|stopped"):
            driver.command(model.rest, 0.0)
    finally:
        driver.close()
        fake.close()
    with pytest.raises(RobotConfigError, match="does not have"):
        Ros2DriverConfig(joint_map=(("elbow", "x"),)).controller_joint_names(model)
    with pytest.raises(RobotConfigError, match="ros2"):
        Ros2DriverConfig.from_spec("ros1:/wam")


def test_robot_check_reports_the_controller_without_moving_the_arm(model: RobotModel, capsys) -> None:
    namespace = unique_namespace("check")
    names = lab_names(model)
    description = model.urdf_xml
    for ours, theirs in zip(model.joint_names, names):
        description = description.replace(f'name="{ours}"', f'name="{theirs}"')
    fake = FakeTrajectoryController(names, model.rest, namespace=namespace, domain_id=DOMAIN_ID,
                                    robot_description=description)
    joint_map = ",".join(f"{a}={b}" for a, b in zip(model.joint_names, names))
    try:
        argv = ["robot", "check", "--driver", f"ros2:{namespace}", "--joint-map", joint_map,
                "--domain-id", str(DOMAIN_ID), "--timeout", "8", "--json"]
        assert main(argv) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["controllers"] == [f"{namespace}/joint_trajectory_controller"]
        assert report["controller_joints_parameter"] == names
        assert set(report["joint_state_names"]) == set(names) | {"gripper_finger_joint"}
        assert all(row["ok"] for row in report["limits"]) and report["ok"]
        assert report["dds_loopback_udp_sockets"] > 0
        # Controller joints that are not the ones mapped: the checks fail, exit 1.
        assert main(argv[:-1] + ["--joint-map", ",".join(f"{a}=x{i}" for i, a in enumerate(model.joint_names))]) == 1
        out = capsys.readouterr().out
        assert "NO  controller joints match" in out and "NO  joint states carry every joint" in out
        assert fake.received == 0  # it only listened
    finally:
        fake.close()
    assert main(["robot", "check", "--driver", "ros2:/x", "--joint-map", "bad"]) == 2
    assert "MODEL=CONTROLLER" in capsys.readouterr().err
