"""How the loop drives the robot: the simulated (or real) arm, or a behaviour-level stand-in.

A rig takes the robot's behaviour for the coming step, is advanced one camera frame at a
time, and tells what behaviour the arm was *measured* doing (what the person sees).

- :class:`ArmRig`: robot.GesturePlayer -> robot driver (SimulatedDriver or hardware), and
  robot.recognise_behaviour on the measured joints of the last ``window_s`` seconds.
- :class:`BehaviourRig`: no kinematics, for large sweeps; the measured behaviour is the
  commanded one ``latency_frames`` frames late (the driver latency plus the time a gesture
  needs to become visible).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np

from robot.drivers import DriverStateError, RobotDriver
from robot.exceptions import LimitError
from robot.gestures import GesturePlayer
from robot.model import RobotModel
from sessions.coding import check_behaviour
from sessions.exceptions import SessionError

_NO_JOINTS = np.zeros(0)


Recogniser = Callable[[np.ndarray, float], str]
"""(measured q (k, n_joints) [rad] sampled every dt [s], dt) -> the behaviour the arm showed."""


class RobotHalted(SessionError):
    """The driver stopped the arm by itself (its watchdog: stale joint states, a joint that does
    not follow; or it refused a command): the rig has halted, and the session handles it as an
    emergency stop (sessions.session.Session.tick)."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"the robot driver stopped the arm: {reason}")
        self.reason = reason


class RobotRig(Protocol):
    """The loop's view of the robot. ``emergency_stop`` may be called from any thread."""

    @property
    def robot_model(self) -> RobotModel | None:
        """The kinematic model behind the rig (None for a behaviour-level stand-in)."""
        ...

    def set_behaviour(self, name: str) -> None: ...

    def advance(self, dt_s: float, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame: (commanded q (n_joints,), measured q (n_joints,)) [rad]."""
        ...

    def measured_behaviour(self) -> str | None: ...

    def emergency_stop(self) -> None: ...


class BehaviourRig:
    """Behaviour-level robot: measured behaviour = commanded behaviour ``latency_frames`` ago."""

    def __init__(self, latency_frames: int = 4) -> None:
        if latency_frames < 0:
            raise SessionError(f"latency_frames must be >= 0, got {latency_frames}")
        self._commanded = "None"
        self._history: deque[str] = deque(["None"] * (latency_frames + 1), maxlen=latency_frames + 1)
        self.stopped = False

    @property
    def robot_model(self) -> RobotModel | None:
        return None

    def set_behaviour(self, name: str) -> None:
        self._commanded = check_behaviour(name, "robot behaviour")

    def advance(self, dt_s: float, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        self._history.append("None" if self.stopped else self._commanded)
        return _NO_JOINTS, _NO_JOINTS

    def measured_behaviour(self) -> str | None:
        return self._history[0]

    def emergency_stop(self) -> None:
        self.stopped = True


class ArmRig:
    """A kinematic arm: gesture player -> driver; the measured joints are recognised back.

    ``player`` plays the gestures of ``player.model``; ``driver`` is a connected
    robot.RobotDriver; ``recognise`` (robot.recognise_behaviour bound to the model) is applied
    to the last ``window_s`` seconds of measurements.
    """

    def __init__(self, player: GesturePlayer, driver: RobotDriver, recognise: Recogniser, window_s: float = 2.0) -> None:
        if not window_s > 0:
            raise SessionError(f"window_s must be positive, got {window_s}")
        self.player = player
        self.driver = driver
        self.recognise = recognise
        self.window_s = float(window_s)
        self._measured: deque[np.ndarray] = deque()
        self._dt = 0.0
        self.stopped = False
        self._q_commanded: np.ndarray | None = None

    @property
    def robot_model(self) -> RobotModel:
        return self.player.model

    def set_behaviour(self, name: str) -> None:
        self.player.set_behaviour(check_behaviour(name, "robot behaviour"))

    def advance(self, dt_s: float, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame; :class:`RobotHalted` (after halting the arm) when the driver stopped it or
        refused the command (DriverStateError, LimitError): never a crash of the loop."""
        if self.stopped and self._q_commanded is not None:  # halted: no more commands
            return self._q_commanded, self._measured_or(self._q_commanded)
        q_commanded = np.asarray(self.player.step(dt_s), dtype=float)
        try:
            self.driver.command(q_commanded, time_s + dt_s)
            q_measured = np.asarray(self.driver.measured_positions(), dtype=float)
        except (DriverStateError, LimitError) as error:
            if self.stopped:  # an emergency stop from another thread halted the driver mid-frame
                self._q_commanded = q_commanded
                return q_commanded, self._measured_or(q_commanded)
            self.emergency_stop()
            raise RobotHalted(str(error)) from error
        self._q_commanded = q_commanded
        self._dt = dt_s
        self._measured.append(q_measured)
        keep = max(3, int(round(self.window_s / dt_s)))
        while len(self._measured) > keep:
            self._measured.popleft()
        return q_commanded, q_measured

    def _measured_or(self, fallback: np.ndarray) -> np.ndarray:
        """The driver's latest measurement, or ``fallback`` when it has none (no joint states)."""
        try:
            return np.asarray(self.driver.measured_positions(), dtype=float)
        except DriverStateError:
            return fallback

    def measured_behaviour(self) -> str | None:
        if len(self._measured) < 3:
            return None
        return self.recognise(np.stack(list(self._measured)), self._dt)

    def emergency_stop(self) -> None:
        """Halt the arm where it is (driver) and drop the gesture (player); once (a later call
        would replace the hold with one at a pose measured while the arm decelerates)."""
        if self.stopped:
            return
        self.stopped = True
        self.player.emergency_stop()
        self.driver.emergency_stop()
