"""A stand-in for ros2_control's joint_trajectory_controller and the arm behind it.

For tests and dry runs without hardware: a node named after the controller subscribes to
``<namespace>/<controller>/joint_trajectory``, follows each trajectory as the real
controller's topic interface does, and publishes ``<namespace>/joint_states``:

- a message replaces the current trajectory; the controller starts from the desired state
  it had at receipt and reaches the first point at ``header.stamp + time_from_start``
  (a zero stamp means "now"); between points it interpolates linearly when the points
  carry positions only and by cubic Hermite when they carry velocities; after the last
  point it holds it;
- a message whose joint names differ from the controller's ``joints`` parameter, whose
  times do not increase or whose arrays have the wrong size is rejected and counted
  (``rejected``), as the real controller logs and ignores it; an empty one holds the
  current desired pose;
- the arm follows the desired positions as a first-order servo (time constant
  ``servo_time_constant_s``), updated and published at ``rate_hz``; ``stall()`` stops the
  joint-state messages (the watchdog tests).

Run ``python -m robot.ros2_fake_controller --robot wam4`` to try the driver without an arm.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from robot.exceptions import RobotConfigError
from robot.ros2_config import DEFAULT_CONTROLLER
from robot.ros2_runtime import RosNodeThread, import_rclpy


def _seconds(stamp: Any) -> float:
    seconds: int = stamp.sec
    nanoseconds: int = stamp.nanosec
    return seconds + nanoseconds * 1e-9


class FakeTrajectoryController:
    """The controller and the arm (see the module docstring). ``close()`` stops the node."""

    def __init__(
        self, joint_names: Sequence[str], initial_positions: np.ndarray, *, namespace: str = "",
        controller: str = DEFAULT_CONTROLLER, rate_hz: float = 200.0, servo_time_constant_s: float = 0.02,
        extra_joints: Sequence[str] = ("gripper_finger_joint",), published_order: Sequence[int] | None = None,
        robot_description: str | None = None, domain_id: int | None = None, discovery: str = "localhost",
    ) -> None:
        self.joint_names = tuple(joint_names)
        initial = np.asarray(initial_positions, dtype=float)
        if initial.shape != (len(self.joint_names),):
            raise RobotConfigError(f"initial positions have shape {initial.shape}, expected ({len(self.joint_names)},)")
        if rate_hz <= 0 or servo_time_constant_s <= 0:
            raise RobotConfigError("rate_hz and servo_time_constant_s must be positive")
        import_rclpy()
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from rcl_interfaces.msg import ParameterDescriptor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        self.rate_hz = float(rate_hz)
        self.servo_time_constant_s = float(servo_time_constant_s)
        self.extra_joints = tuple(extra_joints)
        order = list(published_order) if published_order is not None else list(range(len(self.joint_names)))[::-1]
        if sorted(order) != list(range(len(self.joint_names))):
            raise RobotConfigError(f"published_order must be a permutation of 0..{len(self.joint_names) - 1}")
        self._order = np.array(order)  # joint states list the joints in this order (not the controller's)
        self._lock = threading.Lock()
        self._desired = initial.copy()
        self._desired_velocity = np.zeros_like(initial)
        self._state = initial.copy()
        self._trajectory: list[tuple[float, np.ndarray, np.ndarray | None]] = []
        self._before: tuple[float, np.ndarray, np.ndarray] | None = None
        self._last_tick: float | None = None
        self._stalled = False
        self.received = 0
        self.rejected: list[str] = []
        self.arrivals: list[tuple[float, float]] = []  # (ROS time at receipt, header stamp) of every message
        self.history: list[tuple[float, np.ndarray]] = []  # (ROS time [s], arm positions) at every tick

        self._ros = RosNodeThread(controller, namespace, domain_id=domain_id, discovery=discovery)
        node = self._ros.node
        node.declare_parameter("joints", list(self.joint_names), ParameterDescriptor(description="controlled joints"))
        node.declare_parameter("interpolation_method", "splines")
        self._JointState = JointState
        self._states = node.create_publisher(JointState, (namespace.rstrip("/") or "") + "/joint_states", 10)
        node.create_subscription(JointTrajectory, "~/joint_trajectory", self._on_trajectory, 10)
        if robot_description is not None:
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._description = node.create_publisher(String, (namespace.rstrip("/") or "") + "/robot_description", latched)
            self._description.publish(String(data=robot_description))
        node.create_timer(1.0 / self.rate_hz, self._tick)

    # ---- trajectories ---------------------------------------------------------------------
    def _on_trajectory(self, message: Any) -> None:
        now = self._ros.now_s()
        with self._lock:
            self.received += 1
            self.arrivals.append((now, _seconds(message.header.stamp)))
            if len(self.arrivals) > 100_000:
                del self.arrivals[:50_000]
            if not message.points:
                self._trajectory, self._before = [], None
                self._desired_velocity = np.zeros_like(self._desired)
                return
            problem = self._validate(message)
            if problem:
                self.rejected.append(problem)
                return
            index = [list(message.joint_names).index(name) for name in self.joint_names]
            start = _seconds(message.header.stamp) or now
            points = []
            for point in message.points:
                positions = np.asarray(point.positions, dtype=float)[index]
                velocities = np.asarray(point.velocities, dtype=float)[index] if len(point.velocities) else None
                points.append((start + _seconds(point.time_from_start), positions, velocities))
            desired, velocity = self._sample(now)
            self._before = (now, desired, velocity)
            self._trajectory = points

    def _validate(self, message: Any) -> str | None:
        names = list(message.joint_names)
        if sorted(names) != sorted(self.joint_names):
            return f"joint names {names} do not match the controller's {list(self.joint_names)}"
        times = [_seconds(p.time_from_start) for p in message.points]
        if any(b <= a for a, b in zip(times, times[1:])):
            return "time_from_start does not increase"
        for point in message.points:
            if len(point.positions) != len(names) or len(point.velocities) not in (0, len(names)):
                return "a point's positions or velocities have the wrong size"
        return None

    def _sample(self, when: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired (positions, velocities) of the current trajectory at ROS time ``when``."""
        if not self._trajectory:
            return self._desired.copy(), np.zeros_like(self._desired)
        points = self._trajectory
        v0: np.ndarray | None
        if when >= points[-1][0]:
            return points[-1][1].copy(), np.zeros_like(self._desired)
        if when < points[0][0]:
            assert self._before is not None
            t0, q0, v0 = self._before
            t1, q1, v1 = points[0]
            return _interpolate(when, t0, q0, v0 if v1 is not None else None, t1, q1, v1)
        k = int(np.searchsorted([p[0] for p in points], when, side="right"))
        (t0, q0, v0), (t1, q1, v1) = points[k - 1], points[k]
        return _interpolate(when, t0, q0, v0, t1, q1, v1)

    # ---- the arm --------------------------------------------------------------------------
    def _tick(self) -> None:
        now = self._ros.now_s()
        with self._lock:
            desired, velocity = self._sample(now)
            self._desired, self._desired_velocity = desired, velocity
            dt = 0.0 if self._last_tick is None else max(now - self._last_tick, 0.0)
            self._last_tick = now
            previous = self._state.copy()
            self._state = self._state + (1.0 - np.exp(-dt / self.servo_time_constant_s)) * (desired - self._state)
            speed = (self._state - previous) / dt if dt > 0 else np.zeros_like(self._state)
            self.history.append((now, self._state.copy()))
            if len(self.history) > 100_000:
                del self.history[:50_000]
            stalled, state = self._stalled, self._state.copy()
        if stalled:
            return
        message = self._JointState()
        seconds = int(now // 1)
        message.header.stamp.sec, message.header.stamp.nanosec = seconds, int((now - seconds) * 1e9) % 1_000_000_000
        message.name = [self.joint_names[i] for i in self._order] + list(self.extra_joints)
        message.position = [float(state[i]) for i in self._order] + [0.0] * len(self.extra_joints)
        message.velocity = [float(speed[i]) for i in self._order] + [0.0] * len(self.extra_joints)
        self._states.publish(message)

    def stall(self, stalled: bool = True) -> None:
        """Stop (or restart) publishing joint states; the arm keeps following its trajectory."""
        with self._lock:
            self._stalled = stalled

    def positions(self) -> np.ndarray:
        """The arm's joint positions now (controller order) [rad]."""
        with self._lock:
            return self._state.copy()

    def desired(self) -> np.ndarray:
        """The controller's desired positions now (controller order) [rad]."""
        with self._lock:
            return self._desired.copy()

    def close(self) -> None:
        self._ros.close()

    def __enter__(self) -> FakeTrajectoryController:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _interpolate(when: float, t0: float, q0: np.ndarray, v0: np.ndarray | None,
                 t1: float, q1: np.ndarray, v1: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Linear (no velocities) or cubic Hermite (both ends' velocities) between two timed points."""
    span = t1 - t0
    if span <= 0:
        return q1.copy(), np.zeros_like(q1)
    s = min(max((when - t0) / span, 0.0), 1.0)
    if v0 is None or v1 is None:
        return q0 + s * (q1 - q0), (q1 - q0) / span
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    position = h00 * q0 + h10 * span * v0 + h01 * q1 + h11 * span * v1
    velocity = (d00 * q0 + d10 * span * v0 + d01 * q1 + d11 * span * v1) / span
    return position, velocity


def main(argv: list[str] | None = None) -> int:
    """Serve a fake controller for one of the project's arms until Ctrl-C (or ``--seconds``)."""
    from robot.model import RobotModel

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="wam4")
    parser.add_argument("--namespace", default="")
    parser.add_argument("--controller", default=DEFAULT_CONTROLLER)
    parser.add_argument("--seconds", type=float)
    args = parser.parse_args(argv)
    model = RobotModel.load(args.robot)
    fake = FakeTrajectoryController(model.joint_names, model.rest, namespace=args.namespace,
                                    controller=args.controller, robot_description=model.urdf_xml)
    print(f"fake {args.controller} for {model.name} under '{args.namespace or '/'}' (Ctrl-C to stop)", flush=True)
    start = time.monotonic()
    try:
        while args.seconds is None or time.monotonic() - start < args.seconds:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        fake.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
