"""DDS stays on this host: after every kind of node the project makes has talked, ``ss`` finds no socket
of this process bound to or connected to an address outside loopback.

A UDP socket bound to 127.0.0.1 cannot send to another host (the kernel has no route from
a loopback source), so "bound to loopback" covers what the unconnected DDS sockets send.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import subprocess

import numpy as np
import pytest

from ros2_support import DOMAIN_ID, require_ros, unique_namespace, wait_until

require_ros()

from perception.ros2_source import Ros2ImagePublisher, Ros2ImageSource  # noqa: E402
from robot.model import RobotModel  # noqa: E402
from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver  # noqa: E402
from robot.ros2_fake_controller import FakeTrajectoryController  # noqa: E402
from robot.ros2_runtime import non_loopback_sockets  # noqa: E402
from sessions.ros2_publisher import Ros2StudyPublisher  # noqa: E402


def ss_sockets_of(pid: int) -> list[tuple[str, str, str]]:
    """(protocol, local, peer) of every TCP, UDP and raw inet socket of ``pid``, as ``ss`` lists them."""
    if shutil.which("ss") is None:
        reason = "ss (iproute2) is not installed: apt-get install iproute2"
        if os.environ.get("SHADOWPSR_REQUIRE_ROS") == "1":
            pytest.fail(reason, pytrace=False)
        pytest.skip(reason)
    output = subprocess.run(["ss", "-H", "-a", "-n", "-p", "-t", "-u", "-w"],
                            capture_output=True, text=True, check=True, timeout=30).stdout
    rows = []
    for line in output.splitlines():
        if f"pid={pid}," in line:
            fields = line.split()
            rows.append((fields[0], fields[4], fields[5]))
    return rows


def host_of(address: str) -> str:
    """"127.0.0.1:7400" -> "127.0.0.1"; "[::1]:80" -> "::1"; "0.0.0.0%lo:5" -> "0.0.0.0"; "*:*" -> "*"."""
    host = address.rsplit(":", 1)[0].strip("[]")
    return host.split("%", 1)[0]


def is_loopback(host: str) -> bool:
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return False  # "*": every address
    mapped = getattr(address, "ipv4_mapped", None)
    return address.is_loopback or (mapped is not None and mapped.is_loopback)


def test_every_socket_of_the_test_process_stays_on_loopback() -> None:
    model = RobotModel.load("wam4")
    namespace = unique_namespace("net")
    fake = FakeTrajectoryController(model.joint_names, model.rest, namespace=namespace, domain_id=DOMAIN_ID)
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=DOMAIN_ID))
    camera_publisher = Ros2ImagePublisher(namespace + "/image", domain_id=DOMAIN_ID)
    camera = Ros2ImageSource(namespace + "/image", domain_id=DOMAIN_ID)
    study = Ros2StudyPublisher(namespace + "/study", domain_id=DOMAIN_ID)
    try:
        driver.connect()
        driver.command(model.rest, 0.0)
        wait_until(lambda: fake.received > 0, 5.0, "a trajectory")
        wait_until(lambda: camera_publisher.subscribers() > 0, 5.0, "the camera subscription")
        camera_publisher.publish(np.zeros((8, 8, 3), np.uint8))
        assert camera.read(timeout_s=3.0).image.shape == (8, 8, 3)
        study.publish_gesture("Nod")
        rows = ss_sockets_of(os.getpid())
        udp = [row for row in rows if row[0] == "udp"]
        assert len(udp) >= 10  # five participants, each with its own sockets: the check sees them
        outside = [row for row in rows if not is_loopback(host_of(row[1]))
                   or (host_of(row[2]) not in ("*", "0.0.0.0", "::") and not is_loopback(host_of(row[2])))]
        assert outside == [], f"sockets outside loopback: {outside}"
        assert non_loopback_sockets(("udp", "udp6", "tcp", "tcp6")) == []  # the driver's own check agrees
    finally:
        study.close()
        camera.close()
        camera_publisher.close()
        driver.close()
        fake.close()
