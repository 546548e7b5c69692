"""Gestures: they repeat at the cycle rate, blend with continuous position and velocity, stop smoothly."""

from __future__ import annotations

import numpy as np
import pytest

from robot.exceptions import LimitError, RobotConfigError
from robot.gesture_library import BEHAVIOURS, fit_fourier, gestures_for
from robot.gestures import GesturePlayer, max_safe_cycle_rate
from robot.model import RobotModel
from robot.safety import DEFAULT_LIMITS


@pytest.fixture(scope="module")
def wam4() -> RobotModel:
    return RobotModel.load("wam4")


def play(player: GesturePlayer, schedule: list[tuple[str, float]], dt: float) -> np.ndarray:
    """Joint commands (m, nq) for a schedule of (behaviour, seconds)."""
    commands = [player.q]
    for behaviour, seconds in schedule:
        player.set_behaviour(behaviour)
        for _ in range(int(round(seconds / dt))):
            commands.append(player.step(dt))
    return np.array(commands)


def test_starts_at_rest_and_none_holds_still(wam4: RobotModel) -> None:
    player = GesturePlayer(wam4)
    commands = play(player, [("None", 3.0)], 0.01)
    np.testing.assert_array_equal(commands, np.tile(wam4.rest, (len(commands), 1)))
    assert player.behaviour == "None" and player.at_rest


@pytest.mark.parametrize("rate", [0.1, 0.2])
def test_a_persisting_behaviour_repeats_at_the_cycle_rate(wam4: RobotModel, rate: float) -> None:
    player = GesturePlayer(wam4, cycle_rate_hz=rate)
    dt = 0.01
    commands = play(player, [("Nod", 6.0 + 3 / rate)], dt)
    steady = commands[int(6.0 / dt) :]  # envelope full after the blend
    period = int(round(1 / rate / dt))
    np.testing.assert_allclose(steady[period:], steady[:-period], atol=1e-9)
    spectrum = np.abs(np.fft.rfft(steady[:, 3] - steady[:, 3].mean()))
    frequencies = np.fft.rfftfreq(len(steady), dt)
    assert frequencies[np.argmax(spectrum)] == pytest.approx(rate, abs=0.5 / (len(steady) * dt))


def test_nod_and_talk_move_the_head_differently(wam4: RobotModel) -> None:
    gestures = gestures_for(wam4)
    phases = np.linspace(0, 2 * np.pi, 50)
    for name, vertical in (("Nod", True), ("Talk", False)):
        path = np.array([wam4.end_point(wam4.rest + gestures[name].offset(p)) for p in phases])
        extent = np.ptp(path, axis=0)  # (x, y, z)
        assert (extent[2] > 2 * extent[1]) == vertical
        assert max(extent[1], extent[2]) > 0.015  # strokes of 2-3 cm (docs/robot.md)


@pytest.mark.parametrize("first, second", [(a, b) for a in BEHAVIOURS for b in BEHAVIOURS if a != b])
def test_every_switch_is_c1(wam4: RobotModel, first: str, second: str) -> None:
    dt = 0.005
    player = GesturePlayer(wam4)
    commands = play(player, [(first, 6.3), (second, 5.0)], dt)
    velocity = np.diff(commands, axis=0) / dt
    acceleration = np.diff(velocity, axis=0) / dt
    # continuous position and velocity: per-step changes stay bounded by the limits x dt
    assert np.abs(velocity).max() <= DEFAULT_LIMITS.velocity
    assert np.abs(acceleration).max() <= DEFAULT_LIMITS.acceleration
    assert np.abs(np.diff(velocity, axis=0)).max() <= DEFAULT_LIMITS.acceleration * dt


@pytest.mark.parametrize("first, second", [("None", "Nod"), ("Nod", "Talk"), ("Talk", "None")])
def test_a_switch_lands_on_the_new_behaviour_within_one_and_a_half_seconds(wam4: RobotModel, first: str, second: str) -> None:
    dt = 0.01
    player = GesturePlayer(wam4)
    play(player, [(first, 3.0)], dt)
    player.set_behaviour(second)
    play(player, [(second, 1.5)], dt)
    expected = {name: 1.0 if name == second else 0.0 for name in ("Nod", "Talk")}
    assert player.envelopes == expected  # settled: the new gesture alone, at full amplitude
    fresh = GesturePlayer(wam4)
    fresh.set_behaviour(second)
    play(fresh, [(second, 1.0)], dt)
    assert fresh.envelopes != expected or second == "None"  # and not much sooner: the blend is time-limited


def test_emergency_stop_comes_smoothly_to_rest(wam4: RobotModel) -> None:
    dt = 0.01
    player = GesturePlayer(wam4)
    moving = play(player, [("Talk", 8.0)], dt)
    player.emergency_stop()
    assert player.stopped and player.behaviour == "None"
    stopping = [player.step(dt) for _ in range(700)]
    player.set_behaviour("Nod")  # remembered, not played, while stopped
    held = [player.step(dt) for _ in range(100)]
    trajectory = np.vstack([moving, stopping, held])
    assert np.abs(np.diff(trajectory, n=2, axis=0) / dt**2).max() <= DEFAULT_LIMITS.acceleration
    np.testing.assert_array_equal(stopping[-1], wam4.rest)
    np.testing.assert_array_equal(np.array(held), np.tile(wam4.rest, (100, 1)))
    assert player.at_rest
    player.resume()
    assert player.behaviour == "Nod"
    resumed = [player.step(dt) for _ in range(200)]
    assert np.abs(resumed[-1] - wam4.rest).max() > 1e-3


def test_bad_requests_are_refused(wam4: RobotModel) -> None:
    player = GesturePlayer(wam4)
    with pytest.raises(RobotConfigError, match="unknown behaviour 'Wave'"):
        player.set_behaviour("Wave")
    with pytest.raises(RobotConfigError):
        GesturePlayer(wam4, cycle_rate_hz=0.0)
    with pytest.raises(LimitError, match="at most 0.2"):
        GesturePlayer(wam4, cycle_rate_hz=1.0)
    with pytest.raises(RobotConfigError):
        player.step(-0.1)
    player.set_cycle_rate(0.1)  # at rest: fine
    player.set_behaviour("Nod")
    player.step(0.5)
    with pytest.raises(RobotConfigError, match="only while the arm is at rest"):
        player.set_cycle_rate(0.15)


def test_fourier_fit_recovers_a_known_series() -> None:
    phases = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    samples = np.column_stack([0.3 + 0.2 * np.cos(phases) - 0.1 * np.sin(3 * phases), np.sin(2 * phases)])
    gesture = fit_fourier("Nod", samples)
    test_phases = np.linspace(0, 2 * np.pi, 17)
    expected = np.column_stack([0.3 + 0.2 * np.cos(test_phases) - 0.1 * np.sin(3 * test_phases), np.sin(2 * test_phases)])
    np.testing.assert_allclose(gesture.offset(test_phases), expected, atol=1e-12)
    np.testing.assert_allclose(gesture.derivative(test_phases, 1)[:, 1], 2 * np.cos(2 * test_phases), atol=1e-12)
    np.testing.assert_allclose(gesture.derivative(test_phases, 2)[:, 1], -4 * np.sin(2 * test_phases), atol=1e-12)


@pytest.mark.parametrize("name", ["wam7", "panda", "ur5"])
def test_other_arms_follow_the_wam_end_point_motion(name: str) -> None:
    wam4 = RobotModel.load("wam4")
    arm = RobotModel.load(name)
    reference, transferred = gestures_for(wam4), gestures_for(arm)
    for gesture in ("Nod", "Talk"):
        for phase in np.linspace(0, 2 * np.pi, 9):
            wam_motion = wam4.end_point(wam4.rest + reference[gesture].offset(phase)) - wam4.end_point(wam4.rest)
            arm_motion = arm.end_point(arm.rest + transferred[gesture].offset(phase)) - arm.end_point(arm.rest)
            np.testing.assert_allclose(arm_motion, wam_motion, atol=2e-3)
    assert 0 < max_safe_cycle_rate(arm, transferred) < 5
