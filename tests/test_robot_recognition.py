"""Recognition: the behaviour measured joints show, for every gesture, through a noisy simulated driver."""

from __future__ import annotations

import numpy as np
import pytest

from robot.drivers import SimulatedDriver
from robot.exceptions import RobotConfigError
from robot.gestures import GesturePlayer
from robot.model import RobotModel
from robot.recognition import RECOMMENDED_WINDOW_S, recognise_behaviour


def measured_history(model: RobotModel, behaviour: str, seconds: float, dt: float) -> np.ndarray:
    player = GesturePlayer(model)
    driver = SimulatedDriver(model, latency_s=0.05, tracking_error=0.001, seed=1)
    driver.connect()
    player.set_behaviour(behaviour)
    history = []
    for _ in range(int(seconds / dt)):
        driver.command(player.step(dt), player.time_s)
        history.append(driver.measured_positions())
    return np.array(history)


@pytest.mark.parametrize("name", ["wam4", "panda"])
@pytest.mark.parametrize("behaviour", ["Nod", "Talk", "None"])
def test_every_window_of_a_steady_gesture_is_recognised(name: str, behaviour: str) -> None:
    model = RobotModel.load(name)
    dt = 1 / 30
    history = measured_history(model, behaviour, 13.0, dt)
    window = int(RECOMMENDED_WINDOW_S / dt)
    steady = history[int(6.0 / dt) :]  # after the 4-5 s blend in
    labels = [recognise_behaviour(steady[start : start + window], dt, model) for start in range(0, len(steady) - window, 10)]
    assert labels.count(behaviour) == len(labels), labels


def test_short_or_malformed_histories() -> None:
    model = RobotModel.load("wam4")
    assert recognise_behaviour(np.tile(model.rest, (2, 1)), 0.1, model) == "None"
    with pytest.raises(RobotConfigError, match="expected"):
        recognise_behaviour(np.zeros((10, 3)), 0.1, model)
    with pytest.raises(RobotConfigError, match="dt"):
        recognise_behaviour(np.tile(model.rest, (5, 1)), 0.0, model)
