"""Safety: every commanded trajectory stays inside the limits; a command outside them is refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robot.exceptions import LimitError, RobotConfigError
from robot.gesture_library import BEHAVIOURS
from robot.gestures import GesturePlayer, motion_bounds
from robot.model import RobotModel
from robot.safety import LIBBARRETT_JOINT_ACCELERATION, LIBBARRETT_JOINT_VELOCITY, SafetyLimits, SafetyMonitor

MODELS = {name: RobotModel.load(name) for name in ("wam4", "panda", "ur5")}

schedules = st.lists(
    st.tuples(st.sampled_from(BEHAVIOURS + ("STOP", "RESUME")), st.floats(min_value=0.0, max_value=4.0)),
    min_size=1,
    max_size=6,
)


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(MODELS)), schedule=schedules, dt=st.sampled_from([0.005, 0.01, 1 / 30]))
def test_random_behaviour_sequences_respect_every_limit(name: str, schedule, dt: float) -> None:
    model = MODELS[name]
    player = GesturePlayer(model)
    limits, monitor = player.limits, player.monitor
    commands = [player.q]
    for event, seconds in schedule:
        if event == "STOP":
            player.emergency_stop()
        elif event == "RESUME":
            player.resume()
        else:
            player.set_behaviour(event)
        for _ in range(int(seconds / dt)):
            commands.append(player.step(dt))
    commands = np.array(commands)
    assert np.all(commands >= monitor.lower) and np.all(commands <= monitor.upper)
    if len(commands) >= 2:
        assert np.abs(np.diff(commands, axis=0) / dt).max() <= limits.velocity
    if len(commands) >= 3:
        assert np.abs(np.diff(commands, n=2, axis=0) / dt**2).max() <= limits.acceleration


def test_default_limits_sit_well_inside_libbarrett() -> None:
    limits = SafetyLimits()
    assert limits.velocity <= 0.75 * LIBBARRETT_JOINT_VELOCITY
    assert limits.acceleration <= 0.75 * LIBBARRETT_JOINT_ACCELERATION
    with pytest.raises(RobotConfigError, match="within libbarrett's defaults"):
        SafetyLimits(velocity=0.9)
    with pytest.raises(RobotConfigError):
        SafetyLimits(position_margin=-0.1)


def test_motion_bound_covers_the_player() -> None:
    model = MODELS["wam4"]
    player = GesturePlayer(model)
    bounds = motion_bounds(model.rest, player.gestures, player.cycle_rate_hz)
    assert np.all(bounds.velocity <= player.limits.velocity)
    assert np.all(bounds.acceleration <= player.limits.acceleration)


def test_a_command_outside_the_limits_is_refused_not_clipped() -> None:
    model = MODELS["wam4"]
    monitor = SafetyMonitor(model)
    q = model.rest.copy()
    q[3] = model.upper[3] - 0.05  # inside the stop, but within the 0.15 rad margin
    with pytest.raises(LimitError, match=r"joint wam_joint4 command 3\.0500 rad is outside \[-0\.7500, 2\.9500\]"):
        monitor.check_position(q)
    too_fast = model.rest + np.array([0.0, 0.01, 0.0, 0.0])
    with pytest.raises(LimitError, match="wam_joint2 velocity 1.0000 rad/s exceeds the limit 0.3500"):
        monitor.check_command(too_fast, model.rest, 0.01)
    monitor.check_command(model.rest + np.array([0.0, 0.003, 0.0, 0.0]), model.rest, 0.01)  # 0.3 rad/s is fine
    trajectory = np.array([model.rest + [0, 0.5 * 0.3 * t * t, 0, 0] for t in np.arange(0, 1, 0.01)])
    monitor.check_trajectory(trajectory, 0.01)  # 0.3 rad/s^2
    with pytest.raises(LimitError, match="acceleration"):
        monitor.check_trajectory(np.array([model.rest + [0, 0.5 * 0.45 * t * t, 0, 0] for t in np.arange(0, 0.5, 0.01)]), 0.01)
