"""A real arm through ROS 2: ros2_control's joint_trajectory_controller and ``/joint_states``.

:class:`Ros2TrajectoryDriver` implements :class:`robot.drivers.RobotDriver`. Each
``command(q, t)`` is checked against the safety limits (position with margin, joint speed
and acceleration between commands, end-point speed; LimitError, never clipped), then
streamed as a short ``trajectory_msgs/JointTrajectory`` on the controller's topic
(``<controller>/joint_trajectory``): the newest command and the last few still ahead of the
arm, each at its scheduled time ``t + offset`` (the offset fixed at the first command, so
the arm runs ``lead_s`` behind the loop). Each message replaces the controller's trajectory
from the point it has reached, so consecutive messages agree and the arm follows the
commands' piecewise-linear path. Points carry positions only: the controller then
interpolates linearly, so joint speeds are exactly those checked here; finite-difference
velocities would make its cubic overshoot (acceleration up to 4x the stream's), and its
default ``allow_nonzero_velocity_at_trajectory_end: false`` would reject them anyway.
Short segments also mean that if this process stops, the arm stops within ``lead_s``.

Why streaming rather than one segment per gesture cycle: the driver sees one command at a
time (the RobotDriver contract), a behaviour may change mid-cycle, and a 5 s segment would
keep the arm moving for seconds after the loop died. docs/robot.md gives the measurements.

Measured positions come from ``/joint_states`` (names mapped to the model's order, extra
joints ignored) with their age. A watchdog on the node's thread stops the arm (a hold at the
current pose) when the joint states go stale or the arm falls too far behind its commands,
and the driver then refuses commands until ``connect()`` (or ``resume()``) re-arms it.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np
import numpy.typing as npt

from robot.drivers import DriverStateError, RobotDriver
from robot.exceptions import LimitError, RobotConfigError
from robot.model import RobotModel
from robot.ros2_config import JointMeasurement, Ros2DriverConfig, StopRecord, join_topic
from robot.ros2_runtime import RosNodeThread, import_rclpy
from robot.safety import DEFAULT_LIMITS, SafetyLimits

__all__ = ["JointMeasurement", "Ros2DriverConfig", "Ros2TrajectoryDriver", "StopRecord", "join_topic"]

class Ros2TrajectoryDriver(RobotDriver):
    """An arm behind a joint_trajectory_controller (see the module docstring).

    Life cycle: ``connect()`` starts the node (its own rclpy context and executor thread),
    waits for the joint states and the controller, and arms the driver; ``command`` may then
    be called from one loop thread; ``emergency_stop()`` from any thread; ``close()`` stops
    the node. ``move_to(q)`` brings the arm to a pose slowly (e.g. the rest pose before a
    session, or back after a stop).
    """

    def __init__(self, model: RobotModel, config: Ros2DriverConfig | None = None,
                 limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        super().__init__(model, limits)
        self.config = config or Ros2DriverConfig()
        self.controller_joints = self.config.controller_joint_names(model)
        self.limits = limits
        self._lock = threading.RLock()
        self._ros: RosNodeThread | None = None
        self._armed = False
        self.fault: str | None = None  # why the driver stopped the arm itself (None: it did not)
        self._measurement: JointMeasurement | None = None
        self._measurement_problem: str | None = None
        self._index_cache: dict[tuple[str, ...], np.ndarray | None] = {}
        self._measurements: deque[JointMeasurement] = deque(maxlen=30000)  # recent /joint_states, oldest first
        self._sent: deque[tuple[float, float, np.ndarray]] = deque(maxlen=30000)  # (monotonic at publish, T [s], q)
        self.stops: list[StopRecord] = []  # every hold sent, oldest first
        self.slips = 0  # commands rescheduled later because they came late
        self._reset_stream()

    # ---- life cycle --------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._ros is not None

    @property
    def armed(self) -> bool:
        """True when commands are accepted (connected, no stop since the last connect)."""
        return self._armed

    def connect(self) -> None:
        """Start the node if needed, wait for joint states and a controller, and (re-)arm."""
        if self._ros is None:
            self._start_node()
        deadline = time.monotonic() + self.config.connect_timeout_s
        while time.monotonic() < deadline:
            fresh = self._measurement is not None and self._measurement.age_s() < self.config.stale_after_s
            if fresh and self._publisher.get_subscription_count() > 0:
                break
            time.sleep(0.01)
        else:
            raise DriverStateError(self._connect_problem())
        with self._lock:
            self._reset_stream()
            self.fault = None
            self._armed = True

    def resume(self) -> None:
        """Re-arm after a stop (the same as ``connect()``)."""
        self.connect()

    def _connect_problem(self) -> str:
        config = self.config
        if self._measurement is None:
            why = self._measurement_problem or f"no message on {config.joint_states}"
            return f"{self.model.name}: no usable joint states within {config.connect_timeout_s:g} s ({why})"
        if self._measurement.age_s() >= config.stale_after_s:
            return f"{self.model.name}: joint states on {config.joint_states} stopped (last {self._measurement.age_s():.2f} s ago)"
        return f"{self.model.name}: no controller subscribes to {config.trajectory} within {config.connect_timeout_s:g} s"

    def _start_node(self) -> None:
        import_rclpy()
        from rclpy.qos import QoSProfile, qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        config = self.config
        self._ros = RosNodeThread(config.node_name, domain_id=config.domain_id, discovery=config.discovery)
        node = self._ros.node
        self._publisher = node.create_publisher(JointTrajectory, config.trajectory, QoSProfile(depth=10))
        # Best effort receives from reliable and best-effort publishers alike.
        node.create_subscription(JointState, config.joint_states, self._on_joint_state, qos_profile_sensor_data)
        node.create_timer(config.watchdog_period_s, self._watchdog)

    def close(self) -> None:
        """Stop the node; the arm finishes the segment it has (at most ``lead_s`` of motion) and holds."""
        with self._lock:
            self._armed = False
            ros, self._ros = self._ros, None
        if ros is not None:
            ros.close()

    # ---- measurements ------------------------------------------------------------------------
    def _on_joint_state(self, message: Any) -> None:
        """Executor thread: one /joint_states message in model order (extra joints ignored)."""
        names = tuple(message.name)
        index = self._index_cache.get(names, False)
        if index is False:
            positions_of = {name: i for i, name in enumerate(names)}
            missing = [name for name in self.controller_joints if name not in positions_of]
            index = None if missing else np.array([positions_of[n] for n in self.controller_joints])
            if missing:
                self._measurement_problem = f"{self.config.joint_states} lacks joints {', '.join(missing)}"
            self._index_cache[names] = index
        if index is None or len(message.position) != len(names):
            return
        positions = np.asarray(message.position, dtype=float)[index]
        velocities = np.asarray(message.velocity, dtype=float)[index] if len(message.velocity) == len(names) else None
        stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        measurement = JointMeasurement(positions, velocities, stamp, time.monotonic())
        self._measurement = measurement
        self._measurements.append(measurement)

    def measurement(self) -> JointMeasurement:
        """The latest joint states (with their age); DriverStateError if none has arrived."""
        measurement = self._measurement
        if measurement is None:
            raise DriverStateError(f"{self.model.name}: no joint states received on {self.config.joint_states}")
        return measurement

    def measurement_history(self) -> list[JointMeasurement]:
        """The recent joint states (up to 30,000), oldest first: a copy, safe while messages arrive."""
        return list(self._measurements)

    def sent_history(self) -> list[tuple[float, float, np.ndarray]]:
        """Every message sent (up to 30,000), oldest first: (time.monotonic() at publish [s], the
        ROS time its newest point is scheduled for [s], that point's q (nq,) [rad])."""
        return list(self._sent)

    def last_sent(self) -> tuple[float, float, np.ndarray] | None:
        """The newest entry of ``sent_history()`` (None before the first message)."""
        return self._sent[-1] if self._sent else None

    def measured_positions(self) -> np.ndarray:
        """The latest measured joint positions (nq,) [rad] (``measurement().age_s()`` says how old)."""
        return self.measurement().positions.copy()

    # ---- commands ----------------------------------------------------------------------------
    def _reset_stream(self) -> None:
        self._offset: float | None = None  # T = t + offset [s]
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, q, v) of the last command
        self._schedule: deque[tuple[float, np.ndarray]] = deque(maxlen=64)  # (T [s] ROS time, q) sent

    def _require_armed(self) -> JointMeasurement:
        if self._ros is None:
            raise DriverStateError(f"{self.model.name}: driver is not connected (call connect())")
        if not self._armed:
            why = f" ({self.fault})" if self.fault else ""
            raise DriverStateError(f"{self.model.name}: driver is stopped{why}; call resume() to re-arm")
        measurement = self.measurement()
        if measurement.age_s() > self.config.stale_after_s:
            raise DriverStateError(f"{self.model.name}: joint states are {measurement.age_s():.2f} s old")
        return measurement

    def command(self, q: np.ndarray, t: float) -> None:
        """Check ``q`` (nq,) [rad] for loop time ``t`` [s] against the limits, then stream it."""
        q = self.model.check_configuration(q)
        t = float(t)
        with self._lock:
            measurement = self._require_armed()
            self.monitor.check_position(q)
            now = self._ros.now_s()  # type: ignore[union-attr]
            lead = self.config.lead_s
            if self._last is None:
                self._check_start(q, measurement.positions)
                scheduled, velocity = now + lead, np.zeros(self.model.nq)
            else:
                t_last, q_last, v_last = self._last
                if t < t_last - 1e-12:
                    raise RobotConfigError(f"command time {t} s is earlier than the last command's {t_last} s")
                dt = t - t_last
                if dt <= 1e-12:
                    if np.abs(q - q_last).max() > 1e-9:
                        raise LimitError(f"{self.model.name}: a command that moves the arm needs a later time than {t_last} s")
                    return
                velocity = (q - q_last) / dt
                self.monitor.check_motion(velocity, (velocity - v_last) / dt)
                self._check_end_point_speed(q_last, q, dt)
                scheduled = self._schedule_time(t, dt, now)
            self._offset = scheduled - t
            self._schedule.append((scheduled, q.copy()))
            points = [(when, pose) for when, pose in list(self._schedule)[-self.config.window:] if when > now]
            self._publish(points, now)
            self._last = (t, q.copy(), velocity)

    def _check_start(self, q: np.ndarray, measured: np.ndarray) -> None:
        """The first command after (re-)arming must be reachable from the measured pose within the lead."""
        reach = self.limits.velocity * self.config.lead_s
        gap = np.abs(q - measured)
        j = int(np.argmax(gap))
        if gap[j] > reach:
            raise LimitError(
                f"{self.model.name}: first command is {gap[j]:.4f} rad from the measured pose on joint "
                f"{self.model.joint_names[j]} (at most {reach:.4f} rad in the {self.config.lead_s:g} s lead at "
                f"{self.limits.velocity:g} rad/s); bring the arm there first with move_to()"
            )

    def _check_end_point_speed(self, q_last: np.ndarray, q: np.ndarray, dt: float) -> None:
        speed = float(np.linalg.norm(self.model.end_point(q) - self.model.end_point(q_last))) / dt
        if speed > self.limits.end_point_speed * (1 + 1e-9):
            raise LimitError(f"{self.model.name}: end-point speed {speed:.4f} m/s exceeds the limit "
                             f"{self.limits.end_point_speed:.4f} m/s")

    def _schedule_time(self, t: float, dt: float, now: float) -> float:
        """When command ``t`` runs on the arm: ``t + offset``, later if the command came late.

        A late command is pushed back (and every later one with it) so that its segment is at
        least as long as the loop's ``dt``: the arm never moves faster than was checked.
        """
        assert self._offset is not None
        scheduled = t + self._offset
        earliest = now + self.config.lead_s / 2
        if self._schedule and self._schedule[-1][0] <= now:  # the arm already holds the last point
            earliest = max(earliest, now + dt)
        if scheduled < earliest:
            scheduled = earliest
            self.slips += 1
        if scheduled - now > self.config.max_ahead_s + self.config.lead_s:
            raise DriverStateError(
                f"{self.model.name}: commands run {scheduled - now:.2f} s ahead of the arm's clock; "
                "a real arm needs a loop that runs in real time"
            )
        return scheduled

    def _publish(self, points: list[tuple[float, np.ndarray]], now: float,
                 velocities: list[np.ndarray] | None = None) -> None:
        """One JointTrajectory: stamp ``now``, points at their scheduled times (positions, optional velocities)."""
        from builtin_interfaces.msg import Duration, Time
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        message = JointTrajectory()
        seconds = int(now // 1)
        message.header.stamp = Time(sec=seconds, nanosec=int(round((now - seconds) * 1e9)) % 1_000_000_000)
        message.joint_names = list(self.controller_joints)
        for i, (when, pose) in enumerate(points):
            offset = max(when - now, 1e-6)
            point = JointTrajectoryPoint(positions=[float(x) for x in pose])
            if velocities is not None:
                point.velocities = [float(x) for x in velocities[i]]
            whole = int(offset // 1)
            point.time_from_start = Duration(sec=whole, nanosec=int(round((offset - whole) * 1e9)) % 1_000_000_000)
            message.points.append(point)
        self._publisher.publish(message)
        self._sent.append((time.monotonic(), points[-1][0], points[-1][1].copy()))

    def commanded_at(self, when_s: float) -> np.ndarray | None:
        """The streamed path at ROS time ``when_s`` (linear between scheduled points), None outside it."""
        schedule = list(self._schedule)
        if not schedule or when_s < schedule[0][0] or when_s > schedule[-1][0]:
            return None
        times = np.array([s[0] for s in schedule])
        k = int(np.searchsorted(times, when_s))
        if k == 0:
            return schedule[0][1].copy()
        (t0, q0), (t1, q1) = schedule[k - 1], schedule[k]
        commanded: npt.NDArray[np.float64] = q0 + (q1 - q0) * ((when_s - t0) / (t1 - t0))
        return commanded

    # ---- stops -------------------------------------------------------------------------------
    def emergency_stop(self, reason: str = "emergency stop") -> None:
        """Hold the arm at its current measured pose at once; refuse commands until resume().

        Once per stop: while stopped nothing else is sent, so the arm keeps the first hold (a second
        one would hold a pose measured while it decelerates, or a stale one after the watchdog's)."""
        with self._lock:
            already_held = not self._armed and bool(self.stops)
            self._armed = False
            if self._ros is None or already_held:
                return
            measurement = self._measurement
            fresh = measurement is not None and measurement.age_s() <= self.config.stale_after_s
            now = self._ros.now_s()
            hold = measurement.positions if fresh else self.commanded_at(now)  # type: ignore[union-attr]
            if hold is None and measurement is not None:
                hold = measurement.positions
            if hold is not None:
                self._publish([(now + self.config.stop_time_s, hold)], now, velocities=[np.zeros(self.model.nq)])
                self.stops.append(StopRecord(time.monotonic(), now, reason, np.array(hold, dtype=float)))
            self._reset_stream()

    def _fault(self, reason: str) -> None:
        self.fault = reason
        self.emergency_stop(reason)

    def _watchdog(self) -> None:
        """Executor thread: stop the arm when joint states go stale or it does not follow."""
        if not self._armed:
            return
        measurement = self._measurement
        if measurement is None or measurement.age_s() > self.config.stale_after_s:
            age = "never arrived" if measurement is None else f"{measurement.age_s():.2f} s old"
            self._fault(f"joint states on {self.config.joint_states} are stale ({age})")
            return
        expected = self.commanded_at(measurement.stamp_s)
        if expected is not None:
            error = np.abs(measurement.positions - expected)
            j = int(np.argmax(error))
            if error[j] > self.config.max_following_error:
                self._fault(f"joint {self.model.joint_names[j]} is {error[j]:.3f} rad from its command "
                            f"(limit {self.config.max_following_error:g} rad): is the controller active?")

    # ---- slow moves --------------------------------------------------------------------------
    def move_to(self, q: np.ndarray, speed_fraction: float = 0.5, timeout_s: float | None = None,
                tolerance: float = 0.01) -> float:
        """Move to ``q`` (nq,) [rad] on a minimum-jerk path within ``speed_fraction`` of the limits.

        One checked trajectory (positions and velocities, 20 points a second); waits until the
        measured pose is within ``tolerance`` [rad] and returns the move's duration [s].
        """
        if not 0 < speed_fraction <= 1:
            raise RobotConfigError(f"speed_fraction must be in (0, 1], got {speed_fraction}")
        q = self.model.check_configuration(q)
        with self._lock:
            start = self._require_armed().positions.copy()
            self.monitor.check_position(q)
            distance = float(np.abs(q - start).max())
            # Minimum jerk: peak speed 1.875 d / T, peak acceleration 5.774 d / T^2.
            duration: float = max(1.875 * distance / (speed_fraction * self.limits.velocity),
                           np.sqrt(5.774 * distance / (speed_fraction * self.limits.acceleration)), 0.2)
            samples = max(2, int(np.ceil(duration * 20)) + 1)
            s = np.linspace(0.0, 1.0, samples)
            shape = 10 * s**3 - 15 * s**4 + 6 * s**5
            rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
            path = start + np.outer(shape, q - start)  # (samples, nq)
            speeds = np.outer(rate, q - start)
            self.monitor.check_trajectory(path, duration / (samples - 1))
            now = self._ros.now_s()  # type: ignore[union-attr]
            begin = now + self.config.lead_s
            times = begin + s * duration
            self._schedule.clear()
            self._schedule.extend((when, pose) for when, pose in zip(times, path))
            self._publish(list(zip(times, path)), now, velocities=list(speeds))
            self._last = None  # the next streamed command starts afresh from the measured pose
            self._offset = None
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else duration + self.config.lead_s + 2.0)
        while time.monotonic() < deadline:
            if not self._armed:
                raise DriverStateError(f"{self.model.name}: move stopped ({self.fault or 'emergency stop'})")
            if self._ros_time() >= times[-1] and np.abs(self.measured_positions() - q).max() <= tolerance:
                return duration
            time.sleep(0.01)
        raise DriverStateError(f"{self.model.name}: the arm did not reach the pose within {tolerance} rad in time")

    def _ros_time(self) -> float:
        ros = self._ros
        return ros.now_s() if ros is not None else 0.0
