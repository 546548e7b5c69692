"""ROS 2 plumbing of the robot package: DDS kept on this host, one node spinning on its own thread.

Nothing here imports ``rclpy`` at module level: the ``[ros]`` extra is optional, and the
rest of the project never loads it (tests/test_ros2_imports.py checks this).

Keeping DDS on this host (``discovery="localhost"``, the default). The wheels of the
``[ros]`` extra bring ``rmw_fastrtps_cpp`` (Fast DDS 3.2). Measured with ``ss`` on this
machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` alone still binds 0.0.0.0 and a socket
on the machine's own network address, because the middleware adds its own unrestricted UDP
transport in that mode. A Fast DDS profile that allows UDP on 127.0.0.1 only (plus shared
memory), with unicast discovery to 127.0.0.1, binds nothing but loopback, provided the
discovery range is ``SYSTEM_DEFAULT`` so that the middleware leaves the profile's transports
alone. :func:`confine_to_localhost` sets exactly that before the first node of the process
starts, and :func:`check_loopback_sockets` verifies it after a node is up.
``discovery="system"`` leaves the ROS environment as the lab configured it (e.g. an arm
whose controller runs on another computer); nothing is then checked.
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
import tempfile
import threading
from pathlib import Path
from typing import Any

from robot.exceptions import RobotConfigError, RobotError

ROS_EXTRA_HINT = "install the ROS 2 extra: pip install -e '.[ros]'"
DISCOVERY_MODES = ("localhost", "system")
LOOPBACK_RMW = "rmw_fastrtps_cpp"

# The same text is in perception/ros2_source.py (perception and robot do not import each
# other); tests/test_ros2_imports.py checks that the two copies are identical.
LOOPBACK_PROFILE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<!-- shadowpsr: Fast DDS restricted to this host (UDP on 127.0.0.1 and shared memory).
     Shared-memory segments of 16 MB and 4 MB socket buffers carry camera frames whole. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>shadowpsr_loopback_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>shadowpsr_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="shadowpsr_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>shadowpsr_loopback_udp</transport_id>
          <transport_id>shadowpsr_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


class Ros2UnavailableError(RobotConfigError):
    """The ``[ros]`` extra (rclpy and the message packages) is not installed or cannot load."""


def loopback_profile_path() -> Path:
    """The loopback-only Fast DDS profile, written once into the temporary folder (content-named)."""
    digest = hashlib.sha256(LOOPBACK_PROFILE_XML.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"shadowpsr-fastdds-loopback-{digest}.xml"
    if not path.is_file() or path.read_text() != LOOPBACK_PROFILE_XML:
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            stream.write(LOOPBACK_PROFILE_XML)
        os.replace(temporary, path)
    return path


def confine_to_localhost() -> dict[str, str]:
    """Set the environment so that every DDS participant this process creates stays on loopback.

    Must run before the process's first node (Fast DDS reads its profile once). Returns the
    variables it set. RobotConfigError if another middleware is selected: the profile is
    Fast DDS's, and another middleware would not be confined by it.
    """
    chosen = os.environ.get("RMW_IMPLEMENTATION", "").strip()
    if chosen and chosen != LOOPBACK_RMW:
        raise RobotConfigError(
            f"RMW_IMPLEMENTATION={chosen}: loopback confinement is set up for {LOOPBACK_RMW} only; "
            f"unset it, or use discovery 'system' and confine {chosen} yourself"
        )
    settings = {
        "RMW_IMPLEMENTATION": LOOPBACK_RMW,
        "FASTDDS_DEFAULT_PROFILES_FILE": str(loopback_profile_path()),
        # SYSTEM_DEFAULT: the middleware keeps the profile's transports (LOCALHOST would add
        # an unrestricted UDP transport of its own; see the module docstring).
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
    }
    os.environ.update(settings)
    for name in ("ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ.pop(name, None)
    return settings


# ---- sockets of this process -------------------------------------------------------------
def _decode_address(text: str) -> tuple[str, int]:
    """An address of /proc/net/{udp,tcp}[6] ("0100007F:1F90") as (ip, port)."""
    host, port = text.split(":")
    raw = bytes.fromhex(host)
    ip: ipaddress.IPv4Address | ipaddress.IPv6Address
    if len(raw) == 4:
        ip = ipaddress.IPv4Address(raw[::-1])
    else:  # four little-endian 32-bit words
        ip = ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
    return str(ip), int(port, 16)


def is_loopback(ip: str) -> bool:
    """True for 127.0.0.0/8, ::1 and IPv4-mapped loopback."""
    address = ipaddress.ip_address(ip)
    mapped = getattr(address, "ipv4_mapped", None)
    return bool(address.is_loopback or (mapped is not None and mapped.is_loopback))


def process_inet_sockets(pid: int | str = "self") -> list[dict[str, Any]]:
    """Every IPv4/IPv6 UDP and TCP socket of a process: protocol, local and remote (ip, port)."""
    inodes = set()
    fd_folder = Path(f"/proc/{pid}/fd")
    for entry in fd_folder.iterdir():
        try:
            target = os.readlink(entry)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    sockets = []
    for protocol in ("udp", "udp6", "tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{protocol}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 9 and fields[9] in inodes:
                sockets.append({"protocol": protocol, "local": _decode_address(fields[1]),
                                "remote": _decode_address(fields[2])})
    return sockets


def non_loopback_sockets(protocols: tuple[str, ...] = ("udp", "udp6")) -> list[dict[str, Any]]:
    """Sockets of this process bound to, or connected to, an address outside loopback."""
    bad = []
    for sock in process_inet_sockets():
        if sock["protocol"] not in protocols:
            continue
        remote_ip, remote_port = sock["remote"]
        connected = remote_port != 0  # an unconnected socket shows 0.0.0.0:0 (or [::]:0)
        if not is_loopback(sock["local"][0]) or (connected and not is_loopback(remote_ip)):
            bad.append(sock)
    return bad


def check_loopback_sockets() -> int:
    """Raise RobotError if any UDP socket of this process leaves loopback; return how many there are.

    DDS talks UDP; TCP listeners (the console, which may bind another host on purpose) are
    not its business.
    """
    bad = non_loopback_sockets()
    if bad:
        shown = ", ".join(f"{s['protocol']} {s['local'][0]}:{s['local'][1]}" for s in bad[:4])
        raise RobotError(
            f"DDS is not confined to this host: {len(bad)} UDP socket(s) outside loopback ({shown}); "
            "a node was probably created before confine_to_localhost()"
        )
    return sum(1 for s in process_inet_sockets() if s["protocol"].startswith("udp"))


# ---- a node on its own thread ------------------------------------------------------------
def import_rclpy() -> Any:
    """``rclpy`` (with the message packages the project uses), or Ros2UnavailableError with the install hint."""
    import warnings

    try:
        with warnings.catch_warnings():  # the message packages' parser imports deprecated sre modules
            warnings.simplefilter("ignore", DeprecationWarning)
            import rclpy
            import sensor_msgs.msg  # noqa: F401
            import std_msgs.msg  # noqa: F401
            import trajectory_msgs.msg  # noqa: F401
    except ImportError as error:
        raise Ros2UnavailableError(f"ROS 2 is not available ({error}); {ROS_EXTRA_HINT}") from None
    return rclpy


class RosNodeThread:
    """One rclpy context with one node, spun by a single-threaded executor on a daemon thread.

    Every callback of the node (subscriptions, timers) runs on that one thread, in order;
    other threads may publish and read state guarded by their own locks. ``close()`` stops
    the executor, destroys the node and shuts the context down; it is idempotent.
    """

    def __init__(self, name: str, namespace: str = "", *, domain_id: int | None = None,
                 discovery: str = "localhost") -> None:
        if discovery not in DISCOVERY_MODES:
            raise RobotConfigError(f"discovery must be one of {', '.join(DISCOVERY_MODES)}, got {discovery!r}")
        if domain_id is not None and not 0 <= int(domain_id) <= 232:
            raise RobotConfigError(f"ROS domain id must be in 0..232, got {domain_id}")
        if discovery == "localhost":
            confine_to_localhost()
        rclpy = import_rclpy()
        from rclpy.executors import SingleThreadedExecutor

        self.discovery = discovery
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        try:
            self.node = rclpy.create_node(name, namespace=namespace or "", context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.loopback_udp_sockets = check_loopback_sockets() if discovery == "localhost" else None
        except Exception:
            if hasattr(self, "node"):
                self.node.destroy_node()
            self.context.try_shutdown()
            raise
        self._closed = False
        self._thread = threading.Thread(target=self._spin, name=f"ros2:{name}", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:  # the context was shut down under the executor
            if not self._closed:
                raise

    def now_s(self) -> float:
        """The node's clock (ROS time; system time unless use_sim_time) [s]."""
        nanoseconds: int = self.node.get_clock().now().nanoseconds
        return nanoseconds * 1e-9

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.executor.shutdown(timeout_sec=1.0)
        finally:
            self._thread.join(timeout=2.0)
            try:
                self.node.destroy_node()
            finally:
                self.context.try_shutdown()
