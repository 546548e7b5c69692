"""Safety limits for an arm that moves beside a person, and the check every command passes.

libbarrett's defaults for joint-space moves are 0.5 rad/s and 0.5 rad/s^2, and its safety
module faults on end-point speeds above a configured value (1.5 m/s in its examples). The
project's software limits sit well inside those: 70 % of the joint defaults, a third of
the end-point speed, and a margin from every mechanical stop. A command that would leave
them raises :class:`LimitError`; nothing is clipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.exceptions import LimitError, RobotConfigError
from robot.model import RobotModel, read_only

LIBBARRETT_JOINT_VELOCITY = 0.5  # [rad/s] default joint-space move velocity
LIBBARRETT_JOINT_ACCELERATION = 0.5  # [rad/s^2] default joint-space move acceleration
LIBBARRETT_END_POINT_SPEED_FAULT = 1.5  # [m/s] the safety module's example velocity fault


@dataclass(frozen=True)
class SafetyLimits:
    """Software limits: position margin [rad], joint velocity [rad/s], acceleration [rad/s^2], end speed [m/s]."""

    position_margin: float = 0.15
    velocity: float = 0.7 * LIBBARRETT_JOINT_VELOCITY
    acceleration: float = 0.7 * LIBBARRETT_JOINT_ACCELERATION
    end_point_speed: float = LIBBARRETT_END_POINT_SPEED_FAULT / 3

    def __post_init__(self) -> None:
        for field_name in ("position_margin", "velocity", "acceleration", "end_point_speed"):
            value = getattr(self, field_name)
            if not np.isfinite(value) or value <= 0:
                raise RobotConfigError(f"SafetyLimits.{field_name} must be a positive number, got {value}")
        if self.velocity > LIBBARRETT_JOINT_VELOCITY or self.acceleration > LIBBARRETT_JOINT_ACCELERATION:
            raise RobotConfigError(
                f"SafetyLimits velocity {self.velocity} rad/s / acceleration {self.acceleration} rad/s^2 "
                f"must stay within libbarrett's defaults ({LIBBARRETT_JOINT_VELOCITY}, {LIBBARRETT_JOINT_ACCELERATION})"
            )


DEFAULT_LIMITS = SafetyLimits()


class SafetyMonitor:
    """Checks commanded configurations against the model's limits shrunk by the margin."""

    def __init__(self, model: RobotModel, limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        self.model = model
        self.limits = limits
        self.lower = read_only(model.lower + limits.position_margin)  # (nq,) [rad]
        self.upper = read_only(model.upper - limits.position_margin)  # (nq,) [rad]
        if np.any(self.lower > self.upper):
            raise RobotConfigError(f"{model.name}: the position margin {limits.position_margin} rad leaves no range")
        if np.any(model.rest < self.lower) or np.any(model.rest > self.upper):
            raise RobotConfigError(f"{model.name}: the rest pose is within {limits.position_margin} rad of a joint stop")

    def check_position(self, q: np.ndarray) -> None:
        """Raise LimitError when any joint of ``q`` is outside the margined range."""
        q = self.model.check_configuration(q)
        outside = np.flatnonzero((q < self.lower) | (q > self.upper))
        if outside.size:
            j = int(outside[0])
            raise LimitError(
                f"{self.model.name}: joint {self.model.joint_names[j]} command {q[j]:.4f} rad is outside "
                f"[{self.lower[j]:.4f}, {self.upper[j]:.4f}] (stops less {self.limits.position_margin} rad margin)"
            )

    def check_motion(self, velocity: np.ndarray, acceleration: np.ndarray | None = None) -> None:
        """Raise LimitError when a joint velocity [rad/s] or acceleration [rad/s^2] is over the limit."""
        for label, values, limit, unit in (
            ("velocity", velocity, self.limits.velocity, "rad/s"),
            ("acceleration", acceleration, self.limits.acceleration, "rad/s^2"),
        ):
            if values is None:
                continue
            values = np.asarray(values, dtype=float)
            over = np.flatnonzero(np.abs(values) > limit * (1 + 1e-9))
            if over.size:
                j = int(over[0])
                raise LimitError(
                    f"{self.model.name}: joint {self.model.joint_names[j]} {label} {values[j]:.4f} {unit} "
                    f"exceeds the limit {limit:.4f} {unit}"
                )

    def check_command(self, q: np.ndarray, previous: np.ndarray | None, dt: float) -> None:
        """Check a command ``q`` that follows ``previous`` after ``dt`` seconds (position and speed)."""
        self.check_position(q)
        if previous is not None and dt > 0:
            self.check_motion((np.asarray(q) - np.asarray(previous)) / dt)

    def check_trajectory(self, q: np.ndarray, dt: float) -> None:
        """Check a sampled trajectory (m, nq) at spacing ``dt`` [s]: positions, finite-difference speeds."""
        q = np.asarray(q, dtype=float)
        for row in q:
            self.check_position(row)
        if len(q) >= 2:
            for row in np.diff(q, axis=0) / dt:
                self.check_motion(row)
        if len(q) >= 3:
            for row in np.diff(q, n=2, axis=0) / dt**2:
                self.check_motion(np.zeros(q.shape[1]), row)
