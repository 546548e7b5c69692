"""The ROS 2 options of `session run`, `session resume` and `console`: a real arm, a camera topic, the study's topics.

- ``--robot-driver simulated|ros2[:/NAMESPACE]``: the simulated arm (default) or a real one
  behind ros2_control (robot.ros2_driver.Ros2TrajectoryDriver), with ``--joint-map`` and
  ``--ros-domain-id``;
- ``--camera ros2:/TOPIC`` is handled by perception.sources.open_source like any camera;
- ``--ros-publish``: the study's state on ROS 2 topics (sessions.ros2_publisher).

Everything is checked and connected before the data folder is touched: the extra not
installed, no joint states, no controller on the topic, or a bad joint map is one line
(exit 2) and nothing is written. A connected arm is brought to its rest pose slowly before
the first session (and again after an emergency stop, once re-armed). Nothing here imports
ROS unless one of these options asks for it.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from app.errors import CommandError

if TYPE_CHECKING:
    from robot.model import RobotModel

SIMULATED = "simulated"
REST_SPEED_FRACTION = 0.2  # fraction of the speed limits for the move to the rest pose (docs/robot.md checklist)
REST_TOLERANCE = 0.01  # [rad] an arm this close to its rest pose is not moved there first


def add_ros_arguments(parser: argparse.ArgumentParser) -> None:
    """``--robot-driver``, ``--joint-map``, ``--ros-domain-id``, ``--ros-publish``."""
    parser.add_argument("--robot-driver", default=SIMULATED,
                        help="simulated (default) or ros2[:/NAMESPACE]: a real arm behind a ros2_control "
                        "joint_trajectory_controller (needs pip install -e '.[ros]'; the loop then runs in real time)")
    parser.add_argument("--joint-map", default="", help="with --robot-driver ros2: MODEL=CONTROLLER joint names, comma separated")
    parser.add_argument("--ros-domain-id", type=int, default=None, help="ROS domain id (default $ROS_DOMAIN_ID or 0)")
    parser.add_argument("--ros-publish", action="store_true",
                        help="publish the recognised gesture, (A_t, O_t), the robot's behaviour and the PSR's prediction "
                        "on ROS 2 topics under /shadowpsr (for the lab's ros2 bag)")


def uses_ros_driver(args: argparse.Namespace) -> bool:
    return getattr(args, "robot_driver", SIMULATED) != SIMULATED


def check_ros_arguments(args: argparse.Namespace) -> None:
    """The option values alone (no ROS yet): a clear one-line error for a bad spec. A
    ``--ros-domain-id`` becomes this process's ROS_DOMAIN_ID (the camera topic's node included)."""
    spec = args.robot_driver
    if spec != SIMULATED and spec.partition(":")[0] != "ros2":
        raise CommandError(f"--robot-driver {spec!r}: expected 'simulated', 'ros2' or 'ros2:/NAMESPACE'")
    if args.joint_map and spec == SIMULATED:
        raise CommandError("--joint-map is for --robot-driver ros2")
    if args.ros_domain_id is not None:
        if not 0 <= args.ros_domain_id <= 232:
            raise CommandError(f"--ros-domain-id {args.ros_domain_id}: must be 0-232")
        os.environ["ROS_DOMAIN_ID"] = str(args.ros_domain_id)  # every node of this process: the camera's too


@dataclass
class RosHardware:
    """What the ROS 2 options opened: the connected driver (None: the simulated arm) and the study publisher."""

    driver_spec: str = SIMULATED
    driver: Any = None  # robot.ros2_driver.Ros2TrajectoryDriver
    publisher: Any = None  # sessions.ros2_publisher.Ros2StudyPublisher
    moves: list[float] = field(default_factory=list)  # [s] moves to the rest pose made

    @property
    def label(self) -> str:
        """How the robot is driven, in words (the console and the command line show it)."""
        if self.driver is None:
            return "simulated driver"
        return f"ROS 2 driver {self.driver_spec} (trajectory {self.driver.config.trajectory}, joint states {self.driver.config.joint_states})"

    def subscribe(self, subscribe: Any) -> None:
        """Give the study publisher (if any) to a session's ``events.subscribe``."""
        if self.publisher is not None:
            subscribe(self.publisher.on_event)

    def ready_arm(self, model: RobotModel) -> None:
        """Before a session: (re-)arm the driver, which checks again that joint states and the
        controller are there and starts a fresh command stream (each session's clock starts
        anew), and bring the arm to the rest pose slowly when it is not there (the gestures
        start from it)."""
        from robot.drivers import DriverStateError

        driver = self.driver
        if driver is None:
            return
        try:
            driver.resume()
            if float(np.abs(driver.measured_positions() - model.rest).max()) > REST_TOLERANCE:
                self.moves.append(driver.move_to(model.rest, speed_fraction=REST_SPEED_FRACTION))
        except DriverStateError as error:
            raise CommandError(f"--robot-driver {self.driver_spec}: {error}") from None

    def close(self) -> None:
        for part in (self.publisher, self.driver):
            if part is not None:
                try:
                    part.close()
                except Exception:  # closing must not hide what ended the command
                    pass
        self.publisher = self.driver = None


def open_ros_hardware(args: argparse.Namespace, model: RobotModel) -> RosHardware:
    """Connect what the ROS 2 options ask for (see the module docstring); CommandError (one line)
    when the extra is missing or the controller is not there. Nothing is moved here."""
    from app.commands_robot import parse_joint_map
    from robot.exceptions import RobotError

    check_ros_arguments(args)
    hardware = RosHardware(args.robot_driver)
    try:
        if uses_ros_driver(args):
            from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver

            config = Ros2DriverConfig.from_spec(args.robot_driver, joint_map=parse_joint_map(args.joint_map),
                                                domain_id=args.ros_domain_id)
            hardware.driver = Ros2TrajectoryDriver(model, config)
            try:
                hardware.driver.connect()
            except RobotError as error:  # the extra missing, no joint states, no controller
                raise CommandError(f"--robot-driver {args.robot_driver}: {error}") from None
        if args.ros_publish:
            from sessions.ros2_publisher import Ros2StudyPublisher

            try:
                hardware.publisher = Ros2StudyPublisher(domain_id=args.ros_domain_id)
            except RobotError as error:  # the extra missing
                raise CommandError(f"--ros-publish: {error}") from None
    except BaseException:
        hardware.close()
        raise
    return hardware

