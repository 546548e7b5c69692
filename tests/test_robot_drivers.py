"""Drivers: the simulated WAM tracks commands, reports them late by its latency, refuses bad commands."""

from __future__ import annotations

import numpy as np
import pytest

from robot.drivers import DriverStateError, RobotDriver, SimulatedDriver
from robot.exceptions import LimitError, RobotConfigError
from robot.gestures import GesturePlayer
from robot.model import RobotModel


@pytest.fixture(scope="module")
def wam4() -> RobotModel:
    return RobotModel.load("wam4")


def run_nod(driver: SimulatedDriver, model: RobotModel, seconds: float, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Commands and measurements (m, nq) of a nod played through ``driver``."""
    player = GesturePlayer(model)
    player.set_behaviour("Nod")
    commands, measured = [], []
    for _ in range(int(seconds / dt)):
        q = player.step(dt)
        driver.command(q, player.time_s)
        commands.append(q)
        measured.append(driver.measured_positions())
    return np.array(commands), np.array(measured)


def test_simulated_driver_implements_the_interface(wam4: RobotModel) -> None:
    assert issubclass(SimulatedDriver, RobotDriver)
    with SimulatedDriver(wam4) as driver:
        assert driver.connected
        np.testing.assert_allclose(driver.measured_positions(), wam4.rest, atol=0.005)
    assert not driver.connected


def test_latency_delays_the_measurements_by_exactly_the_latency(wam4: RobotModel) -> None:
    dt, latency = 0.01, 0.1
    prompt = SimulatedDriver(wam4, control_rate_hz=500, latency_s=0.0, tracking_error=0.0)
    late = SimulatedDriver(wam4, control_rate_hz=500, latency_s=latency, tracking_error=0.0)
    prompt.connect()
    late.connect()
    _, prompt_measured = run_nod(prompt, wam4, 8.0, dt)
    _, late_measured = run_nod(late, wam4, 8.0, dt)
    shift = int(round(latency / dt))
    np.testing.assert_allclose(late_measured[shift:], prompt_measured[:-shift], atol=1e-12)
    assert np.abs(late_measured[shift:] - prompt_measured[shift:]).max() > 1e-4  # the delay shows


def test_servo_tracks_commands_with_a_small_lag(wam4: RobotModel) -> None:
    driver = SimulatedDriver(wam4, tracking_error=0.0, latency_s=0.0, servo_time_constant_s=0.03)
    driver.connect()
    commands, measured = run_nod(driver, wam4, 10.0)
    error = np.abs(commands - measured).max()
    assert 1e-5 < error < 0.01  # lags, but by far less than the gesture (0.06 rad)
    driver.advance(driver.time_s + 1.0)
    np.testing.assert_allclose(driver.measured_positions(), commands[-1], atol=1e-9)


def test_tracking_error_is_the_configured_noise(wam4: RobotModel) -> None:
    driver = SimulatedDriver(wam4, tracking_error=0.002, seed=3)
    driver.connect()
    samples = np.array([driver.measured_positions() for _ in range(4000)]) - wam4.rest
    assert np.std(samples) == pytest.approx(0.002, rel=0.05)


def test_bad_commands_are_refused_and_not_applied(wam4: RobotModel) -> None:
    driver = SimulatedDriver(wam4, tracking_error=0.0, latency_s=0.0)
    with pytest.raises(DriverStateError, match="not connected"):
        driver.command(wam4.rest, 0.0)
    driver.connect()
    driver.command(wam4.rest, 0.0)
    jump = wam4.rest + np.array([0.0, 0.2, 0.0, 0.0])
    with pytest.raises(LimitError, match="velocity"):
        driver.command(jump, 0.1)  # 2 rad/s
    outside = wam4.rest.copy()
    outside[0] = 2.55
    with pytest.raises(LimitError, match="outside"):
        driver.command(outside, 100.0)
    driver.advance(1.0)
    np.testing.assert_allclose(driver.measured_positions(), wam4.rest, atol=1e-12)  # nothing applied
    with pytest.raises(RobotConfigError, match="earlier"):
        driver.command(wam4.rest, -1.0)
    with pytest.raises(RobotConfigError):
        SimulatedDriver(wam4, control_rate_hz=0)


def test_emergency_stop_halts_until_rearmed(wam4: RobotModel) -> None:
    driver = SimulatedDriver(wam4, tracking_error=0.0)
    driver.connect()
    commands, _ = run_nod(driver, wam4, 3.0)
    driver.emergency_stop()
    with pytest.raises(DriverStateError, match="emergency stop"):
        driver.command(commands[-1], 10.0)
    driver.connect()
    now = driver.time_s
    with pytest.raises(LimitError, match="velocity"):
        driver.command(wam4.rest + 0.3, now + 0.05)  # re-armed: the first command is checked against where the arm is
    with pytest.raises(LimitError, match="later time"):
        driver.command(wam4.rest + 0.01, now)
    driver.command(commands[-1], now + 0.05)
