"""Configuration and records of the ROS 2 driver: where the arm is on the graph, what it measured, its stops.

Plain values, no ROS import (robot/ros2_driver.py uses them; robot check and tests build them).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from robot.exceptions import RobotConfigError
from robot.model import RobotModel
from robot.ros2_runtime import DISCOVERY_MODES

DEFAULT_CONTROLLER = "joint_trajectory_controller"


def join_topic(*parts: str) -> str:
    """``join_topic("/wam", "joint_states")`` -> "/wam/joint_states" (empty parts skipped)."""
    cleaned = [p.strip("/") for p in parts if p and p.strip("/")]
    return "/" + "/".join(cleaned)


@dataclass(frozen=True)
class Ros2DriverConfig:
    """Where the arm is on the ROS 2 graph and how the driver streams to it.

    ``joint_map`` maps model joint names to the controller's (model names are used where
    it is empty). Times are seconds; ``max_following_error`` is radians.
    """

    namespace: str = ""
    controller: str = DEFAULT_CONTROLLER
    trajectory_topic: str = ""  # default: <namespace>/<controller>/joint_trajectory
    joint_states_topic: str = ""  # default: <namespace>/joint_states
    joint_map: tuple[tuple[str, str], ...] = ()
    lead_s: float = 0.12  # the arm runs this far behind the commands (>= 2 command periods)
    window: int = 4  # points per streamed segment (newest plus those still ahead of the arm)
    stale_after_s: float = 0.2  # joint states older than this stop the arm
    max_following_error: float = 0.05  # [rad] measured vs commanded beyond this stops the arm
    stop_time_s: float = 0.05  # time given to reach the hold pose on a stop
    watchdog_period_s: float = 0.02
    connect_timeout_s: float = 5.0
    max_ahead_s: float = 1.0  # commands further ahead of the arm's clock are refused (real time only)
    domain_id: int | None = None
    discovery: str = "localhost"
    node_name: str = "shadowpsr_driver"

    def __post_init__(self) -> None:
        for name in ("lead_s", "stale_after_s", "max_following_error", "stop_time_s", "watchdog_period_s",
                     "connect_timeout_s", "max_ahead_s"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise RobotConfigError(f"Ros2DriverConfig.{name} must be a positive number, got {value}")
        if self.window < 1:
            raise RobotConfigError(f"Ros2DriverConfig.window must be at least 1, got {self.window}")
        if self.discovery not in DISCOVERY_MODES:
            raise RobotConfigError(f"Ros2DriverConfig.discovery must be one of {', '.join(DISCOVERY_MODES)}")
        if self.namespace and not self.namespace.startswith("/"):
            raise RobotConfigError(f"ROS namespace must start with '/', got {self.namespace!r}")

    @classmethod
    def from_spec(cls, spec: str, **overrides: Any) -> Ros2DriverConfig:
        """``"ros2"`` or ``"ros2:/NAMESPACE"`` (the ``--driver`` syntax) plus keyword overrides."""
        kind, _, namespace = spec.partition(":")
        if kind != "ros2":
            raise RobotConfigError(f"driver {spec!r}: expected 'ros2' or 'ros2:/NAMESPACE'")
        if namespace and not namespace.startswith("/"):
            namespace = "/" + namespace
        return cls(namespace=namespace, **overrides)

    @property
    def trajectory(self) -> str:
        return self.trajectory_topic or join_topic(self.namespace, self.controller, "joint_trajectory")

    @property
    def joint_states(self) -> str:
        return self.joint_states_topic or join_topic(self.namespace, "joint_states")

    def controller_joint_names(self, model: RobotModel) -> tuple[str, ...]:
        """The controller's name of each model joint, in model order (RobotConfigError if the map is bad)."""
        mapping = dict(self.joint_map)
        unknown = sorted(set(mapping) - set(model.joint_names))
        if unknown:
            raise RobotConfigError(f"joint map names joints the model {model.name} does not have: {', '.join(unknown)}")
        names = tuple(mapping.get(name, name) for name in model.joint_names)
        if len(set(names)) != len(names):
            raise RobotConfigError(f"joint map sends two model joints to one controller joint: {names}")
        return names


@dataclass(frozen=True)
class StopRecord:
    """One hold the driver sent: when (monotonic and ROS time [s]), why, and the pose held (nq,) [rad]."""

    monotonic_s: float
    stamp_s: float
    reason: str
    hold: np.ndarray


@dataclass(frozen=True)
class JointMeasurement:
    """One ``/joint_states`` message in model order: positions (nq,) [rad], velocities (nq,) [rad/s] or None."""

    positions: np.ndarray
    velocities: np.ndarray | None
    stamp_s: float  # header stamp (ROS time) [s]
    received_s: float  # time.monotonic() at receipt [s]

    def age_s(self, now_s: float | None = None) -> float:
        """Seconds since receipt (monotonic clock)."""
        return (time.monotonic() if now_s is None else now_s) - self.received_s
