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


def _reference_servo(model: RobotModel, commands: list[tuple[float, np.ndarray]], driver: SimulatedDriver) -> list[np.ndarray]:
    """The servo of SimulatedDriver's docstring written out plainly (first-order lag towards the linearly
    interpolated command at every control tick) and its measurement (the state ``latency_s`` ago, found
    by a forward scan): the measured joints after each command."""
    period = 1.0 / driver.control_rate_hz
    gain = 1.0 - np.exp(-period / driver.servo_time_constant_s)
    time_s, state = 0.0, model.rest.copy()
    history = [(0.0, state.copy())]
    previous = (0.0, model.rest.copy())
    out = []
    for t, q in commands:
        start_t, start_q = previous
        while time_s + period <= t + 1e-12:
            time_s += period
            fraction = 1.0 if t - start_t <= 0 else np.clip((time_s - start_t) / (t - start_t), 0.0, 1.0)
            state = state + gain * (start_q + fraction * (q - start_q) - state)
            history.append((time_s, state.copy()))
        previous = (t, q.copy())
        measured = history[0][1]
        for when, value in history:
            if when > time_s - driver.latency_s + 1e-12:
                break
            measured = value
        out.append(measured)
    return out


def test_servo_and_measurement_equal_the_plain_reference_bit_for_bit(wam4: RobotModel) -> None:
    driver = SimulatedDriver(wam4, tracking_error=0.0)
    driver.connect()
    player = GesturePlayer(wam4)
    commands = []
    for i in range(600):
        if i % 50 == 0:
            player.set_behaviour(("Nod", "Talk", "None")[(i // 50) % 3])
        commands.append(((i + 1) / 30.0, np.asarray(player.step(1 / 30.0), dtype=float)))
    measured = []
    for t, q in commands:
        driver.command(q, t)
        measured.append(driver.measured_positions())
    expected = _reference_servo(wam4, commands, driver)
    assert all(np.array_equal(a, b) for a, b in zip(measured, expected))
