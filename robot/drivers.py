"""Robot drivers behind one interface: the simulated WAM, and what a hardware driver implements.

A driver receives timed joint commands and reports measured joint positions. The
:class:`RobotDriver` base class documents the contract; :class:`SimulatedDriver` plays it
without hardware (the embedded default) by integrating the commanded trajectory.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque

import numpy as np

from robot.exceptions import LimitError, RobotConfigError, RobotError
from robot.model import RobotModel
from robot.safety import DEFAULT_LIMITS, SafetyLimits, SafetyMonitor


class DriverStateError(RobotError):
    """A command to a driver that is not connected, or is halted by its emergency stop."""


class RobotDriver(ABC):
    """What every driver (simulated or hardware) implements.

    Life cycle: ``connect()``, then any number of ``command(q, t)`` with non-decreasing
    times ``t`` [s] and ``measured_positions()`` reads, then ``close()``. Every command is
    checked against the safety limits (position with margin, joint speed between commands)
    and refused with LimitError if it would leave them. ``emergency_stop()`` halts the arm
    where it is at once and refuses further commands until ``connect()`` re-arms it; for a
    smooth stop to the rest pose use ``GesturePlayer.emergency_stop()`` and keep commanding.
    A hardware driver (e.g. over libbarrett) maps these calls to its real-time loop.
    """

    def __init__(self, model: RobotModel, limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        self.model = model
        self.monitor = SafetyMonitor(model, limits)

    @abstractmethod
    def connect(self) -> None:
        """Open the link to the arm (and re-arm it after an emergency stop)."""

    @abstractmethod
    def command(self, q: np.ndarray, t: float) -> None:
        """Command joint positions q (nq,) [rad] for time t [s]; LimitError if outside the limits."""

    @abstractmethod
    def measured_positions(self) -> np.ndarray:
        """The latest measured joint positions (nq,) [rad]."""

    @abstractmethod
    def emergency_stop(self) -> None:
        """Halt at once and refuse commands until connect()."""

    @abstractmethod
    def close(self) -> None:
        """Release the arm."""

    def __enter__(self) -> RobotDriver:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class SimulatedDriver(RobotDriver):
    """A simulated arm: a servo at ``control_rate_hz`` tracks the commanded trajectory.

    The servo follows the linearly interpolated commands with a first-order lag of
    ``servo_time_constant_s``; measurements are the servo state ``latency_s`` ago plus
    Gaussian noise of ``tracking_error`` [rad] (standard deviation), seeded by ``seed``.
    """

    def __init__(
        self, model: RobotModel, control_rate_hz: float = 500.0, latency_s: float = 0.02,
        tracking_error: float = 0.0005, servo_time_constant_s: float = 0.03, seed: int = 0,
        limits: SafetyLimits = DEFAULT_LIMITS,
    ) -> None:
        super().__init__(model, limits)
        for label, value in (("control_rate_hz", control_rate_hz), ("servo_time_constant_s", servo_time_constant_s)):
            if not np.isfinite(value) or value <= 0:
                raise RobotConfigError(f"SimulatedDriver {label} must be positive, got {value}")
        for label, value in (("latency_s", latency_s), ("tracking_error", tracking_error)):
            if not np.isfinite(value) or value < 0:
                raise RobotConfigError(f"SimulatedDriver {label} must be zero or positive, got {value}")
        self.control_rate_hz = float(control_rate_hz)
        self.latency_s = float(latency_s)
        self.tracking_error = float(tracking_error)
        self.servo_time_constant_s = float(servo_time_constant_s)
        self._rng = np.random.default_rng(seed)
        self._connected = False
        self._halted = False
        self._state = model.rest.copy()  # servo joint positions (nq,) [rad]
        self._time = 0.0  # [s] simulated time of the servo
        self._last_command: tuple[float, np.ndarray] | None = None
        keep = int(np.ceil((self.latency_s + 1.0) * self.control_rate_hz)) + 2
        self._history: deque[tuple[float, np.ndarray]] = deque([(0.0, self._state.copy())], maxlen=keep)

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def time_s(self) -> float:
        """Simulated time [s] the servo has reached."""
        return self._time

    def connect(self) -> None:
        self._connected = True
        self._halted = False

    def command(self, q: np.ndarray, t: float) -> None:
        if not self._connected:
            raise DriverStateError(f"{self.model.name}: driver is not connected (call connect())")
        if self._halted:
            raise DriverStateError(f"{self.model.name}: driver is halted by its emergency stop (call connect() to re-arm)")
        q = self.model.check_configuration(q)
        t = float(t)
        previous = self._last_command if self._last_command is not None else (self._time, self._state.copy())
        if t < max(previous[0], self._time) - 1e-12:
            raise RobotConfigError(f"command time {t} s is earlier than the arm's time {max(previous[0], self._time)} s")
        if t - previous[0] <= 1e-12:
            self.monitor.check_position(q)
            if np.abs(q - previous[1]).max() > 1e-9:
                raise LimitError(f"{self.model.name}: a command that moves the arm needs a later time than {previous[0]} s")
        else:
            self.monitor.check_command(q, previous[1], t - previous[0])
        self._run_servo(previous, (t, q.copy()))
        self._last_command = (t, q.copy())

    def _run_servo(self, previous: tuple[float, np.ndarray] | None, current: tuple[float, np.ndarray]) -> None:
        """Integrate the servo from its time to ``current``'s time, tracking the interpolated command."""
        period = 1.0 / self.control_rate_hz
        gain = 1.0 - np.exp(-period / self.servo_time_constant_s)
        start_t, start_q = previous if previous is not None else (self._time, self._state.copy())
        end_t, end_q = current
        span = end_t - start_t
        change = end_q - start_q  # (nq,) [rad]
        while self._time + period <= end_t + 1e-12:
            self._time += period
            fraction = 1.0 if span <= 0 else min(max((self._time - start_t) / span, 0.0), 1.0)
            target = start_q + fraction * change
            self._state = self._state + gain * (target - self._state)
            self._history.append((self._time, self._state))  # a new array each tick: kept as it is

    def advance(self, t: float) -> None:
        """Let the servo run on to time t [s] holding the last command (no new command)."""
        if self._last_command is not None and not self._halted:
            self._run_servo((self._time, self._last_command[1]), (float(t), self._last_command[1]))

    def measured_positions(self) -> np.ndarray:
        """The servo state as it was ``latency_s`` ago, plus measurement noise (nq,) [rad]."""
        wanted = self._time - self.latency_s
        measured = self._history[0][1]
        for time_s, state in reversed(self._history):  # times increase: the latest one not after ``wanted``
            if time_s <= wanted + 1e-12:
                measured = state
                break
        noise = self._rng.normal(0.0, self.tracking_error, self.model.nq) if self.tracking_error > 0 else 0.0
        return measured + noise

    def emergency_stop(self) -> None:
        self._halted = True
        self._last_command = None

    def close(self) -> None:
        self._connected = False
