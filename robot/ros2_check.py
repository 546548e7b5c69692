"""What a ROS 2 arm looks like from here, without moving it (``shadowpsr robot check --driver ros2``).

:func:`inspect_ros2_arm` listens only: it subscribes to the joint states and the robot
description, reads the ROS graph and asks the controller node for its ``joints``
parameter. It never publishes on the trajectory topic. The report says which controller
listens on the trajectory topic, which joints the joint states carry (and which of the
model's are missing), whether the controller's joints match the driver's joint map,
whether the URDF the lab publishes agrees with the model's limits (the model's range less
the safety margin inside the lab's range; the lab's joint speed limit at least the
project's), whether the measured pose is inside the safety range, and whether every DDS
socket of this process is on loopback.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ElementTree
from typing import Any

import numpy as np

from robot.exceptions import RobotError
from robot.model import RobotModel
from robot.ros2_driver import Ros2DriverConfig, join_topic
from robot.ros2_runtime import RosNodeThread, import_rclpy
from robot.safety import DEFAULT_LIMITS, SafetyLimits, SafetyMonitor


def urdf_joint_limits(urdf_xml: str) -> dict[str, dict[str, float]]:
    """Joint name -> {"lower", "upper", "velocity"} of a URDF's revolute/prismatic joints (what it states)."""
    try:
        root = ElementTree.fromstring(urdf_xml)
    except ElementTree.ParseError as error:
        raise RobotError(f"robot_description is not valid XML ({error})") from None
    limits = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") in ("revolute", "prismatic") and limit is not None:
            limits[joint.get("name", "")] = {key: float(limit.get(key, "nan")) for key in ("lower", "upper", "velocity")}
    return limits


def inspect_ros2_arm(model: RobotModel, config: Ros2DriverConfig, timeout_s: float = 3.0,
                     limits: SafetyLimits = DEFAULT_LIMITS) -> dict[str, Any]:
    """The report of the module docstring as a JSON-ready dict (``ok``: every check passed)."""
    import_rclpy()
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    controller_joints = config.controller_joint_names(model)
    ros = RosNodeThread("shadowpsr_check", domain_id=config.domain_id, discovery=config.discovery)
    try:
        node = ros.node
        states: list[tuple[float, Any]] = []
        descriptions: list[str] = []
        node.create_subscription(JointState, config.joint_states, lambda m: states.append((time.monotonic(), m)),
                                 qos_profile_sensor_data)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        description_topic = join_topic(config.namespace, "robot_description")
        node.create_subscription(String, description_topic, lambda m: descriptions.append(m.data), latched)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (len(states) >= 20 and descriptions):
            time.sleep(0.02)
        subscribers = node.get_subscriptions_info_by_topic(config.trajectory)
        controllers = sorted({join_topic(info.node_namespace, info.node_name) for info in subscribers})
        parameter_joints = _controller_joints(node, controllers, GetParameters, deadline=time.monotonic() + 1.5)
    finally:
        ros.close()

    report: dict[str, Any] = {"robot": model.name, "trajectory_topic": config.trajectory,
                              "joint_states_topic": config.joint_states, "controller_joints": list(controller_joints),
                              "dds_loopback_udp_sockets": ros.loopback_udp_sockets,
                              "discovery": config.discovery}
    checks: dict[str, bool] = {}
    report["controllers"] = controllers
    checks["controller listens"] = bool(controllers)
    report["controller_joints_parameter"] = parameter_joints
    if parameter_joints is not None:
        checks["controller joints match"] = sorted(parameter_joints) == sorted(controller_joints)

    report["joint_states_received"] = len(states)
    checks["joint states arrive"] = bool(states)
    if states:
        last = states[-1][1]
        names = list(last.name)
        report["joint_state_names"] = names
        missing = [name for name in controller_joints if name not in names]
        report["missing_joints"] = missing
        checks["joint states carry every joint"] = not missing
        if len(states) >= 2:
            span = states[-1][0] - states[0][0]
            report["joint_state_rate_hz"] = round((len(states) - 1) / span, 1) if span > 0 else None
        if not missing:
            positions = np.array([last.position[names.index(n)] for n in controller_joints], dtype=float)
            report["measured_positions"] = [round(float(x), 5) for x in positions]
            monitor = SafetyMonitor(model, limits)
            inside = bool(np.all(positions >= monitor.lower) & np.all(positions <= monitor.upper))
            report["distance_from_rest_rad"] = round(float(np.abs(positions - model.rest).max()), 5)
            checks["measured pose inside the safety range"] = inside

    report["robot_description"] = bool(descriptions)
    if descriptions:
        rows, agree = _limit_rows(model, controller_joints, urdf_joint_limits(descriptions[-1]), limits)
        report["limits"] = rows
        checks["limits agree"] = agree
    report["checks"] = checks
    report["ok"] = all(checks.values())
    return report


def _controller_joints(node: Any, controllers: list[str], service_type: Any, deadline: float) -> list[str] | None:
    """The ``joints`` parameter of the first controller node that answers (None if none does)."""
    for name in controllers:
        client = node.create_client(service_type, f"{name}/get_parameters")
        try:
            if not client.wait_for_service(timeout_sec=max(deadline - time.monotonic(), 0.05)):
                continue
            future = client.call_async(service_type.Request(names=["joints"]))
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if future.done() and future.result() is not None and future.result().values:
                value = future.result().values[0]
                if len(value.string_array_value):
                    return list(value.string_array_value)
        finally:
            node.destroy_client(client)
    return None


def _limit_rows(model: RobotModel, controller_joints: tuple[str, ...], urdf: dict[str, dict[str, float]],
                limits: SafetyLimits) -> tuple[list[dict[str, Any]], bool]:
    """Per joint: the model's safety range against the lab's URDF range and speed limit."""
    monitor = SafetyMonitor(model, limits)
    rows, agree = [], True
    for j, (name, theirs) in enumerate(zip(model.joint_names, controller_joints)):
        lab = urdf.get(theirs)
        row: dict[str, Any] = {"joint": name, "controller_joint": theirs, "in_robot_description": lab is not None,
                               "safety_range": [round(float(monitor.lower[j]), 4), round(float(monitor.upper[j]), 4)]}
        if lab is None:
            row["ok"] = False
        else:
            row["lab_range"] = [lab["lower"], lab["upper"]]
            row["lab_velocity"] = lab["velocity"]
            inside = monitor.lower[j] >= lab["lower"] - 1e-9 and monitor.upper[j] <= lab["upper"] + 1e-9
            fast_enough = not np.isfinite(lab["velocity"]) or lab["velocity"] >= limits.velocity
            row["ok"] = bool(inside and fast_enough)
        agree = agree and row["ok"]
        rows.append(row)
    return rows, agree


def format_ros2_report(report: dict[str, Any]) -> str:
    """The report as text: what was found, then one line per check."""
    if report["discovery"] == "localhost":
        sockets = f"{report['dds_loopback_udp_sockets']} UDP sockets, all on loopback"
    else:
        sockets = "sockets not checked"
    lines = [f"{report['robot']} over ROS 2 ({report['discovery']} discovery; {sockets})"]
    lines.append(f"  trajectory topic {report['trajectory_topic']}: controller {', '.join(report['controllers']) or 'none'}")
    if report.get("controller_joints_parameter") is not None:
        lines.append(f"  controller joints: {', '.join(report['controller_joints_parameter'])}")
    lines.append(f"  joint states {report['joint_states_topic']}: {report['joint_states_received']} messages"
                 + (f" at {report['joint_state_rate_hz']} Hz" if report.get("joint_state_rate_hz") else ""))
    if report.get("joint_state_names"):
        lines.append(f"  joint state names: {', '.join(report['joint_state_names'])}")
    if report.get("missing_joints"):
        lines.append(f"  missing joints: {', '.join(report['missing_joints'])}")
    if report.get("measured_positions"):
        lines.append(f"  measured pose [rad]: {report['measured_positions']} "
                     f"({report['distance_from_rest_rad']} rad from rest)")
    for row in report.get("limits", []):
        lab = f"lab [{row['lab_range'][0]:.4f}, {row['lab_range'][1]:.4f}], {row['lab_velocity']:g} rad/s" \
            if row["in_robot_description"] else "not in the robot description"
        lines.append(f"  {row['joint']:<18} -> {row['controller_joint']:<22} safety "
                     f"[{row['safety_range'][0]:.4f}, {row['safety_range'][1]:.4f}]; {lab}  {'ok' if row['ok'] else 'NO'}")
    if not report["robot_description"]:
        lines.append("  no robot_description published: limits not compared")
    for name, passed in report["checks"].items():
        lines.append(f"  {'ok ' if passed else 'NO '} {name}")
    return "\n".join(lines)
