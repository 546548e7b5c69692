"""A camera on a ROS 2 topic: ``sensor_msgs/Image`` frames as a FrameSource (``open_source("ros2:/TOPIC")``).

Encodings rgb8, bgr8 and mono8 become BGR frames; any other raises SourceError naming it.
Like the live OpenCV sources, the newest ``buffer`` frames are kept (older ones dropped so
the caller sees the present), opening waits at most ``open_timeout_s`` for a publisher,
``read`` at most its timeout for a frame, and a camera whose publisher leaves reads as lost.
``timestamp_s`` is the receipt time since the source was opened (``opened_monotonic_s`` +
``timestamp_s`` is the ``time.monotonic()`` of receipt); ``header_stamp(index)`` is the
publisher's stamp of a recent frame (ROS time [s]).

Nothing imports ``rclpy`` until a source is opened. DDS is kept on this host exactly as in
robot/ros2_runtime.py (its docstring says why): the profile text below is a copy of that
module's, kept identical by tests/test_ros2_imports.py (perception and robot do not import
each other). ``discovery="system"`` leaves the lab's ROS environment alone.
"""

from __future__ import annotations

import hashlib
import os
import queue
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from perception.exceptions import SourceError
from perception.frames import FramePacket, FrameSource

ENCODINGS = ("rgb8", "bgr8", "mono8")
ROS_EXTRA_HINT = "install the ROS 2 extra: pip install -e '.[ros]'"
LOOPBACK_RMW = "rmw_fastrtps_cpp"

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


def confine_to_localhost() -> dict[str, str]:
    """Keep this process's DDS participants on loopback (before its first node; see the module docstring)."""
    chosen = os.environ.get("RMW_IMPLEMENTATION", "").strip()
    if chosen and chosen != LOOPBACK_RMW:
        raise SourceError(f"RMW_IMPLEMENTATION={chosen}: loopback confinement is set up for {LOOPBACK_RMW} only; "
                          f"unset it, or open the source with discovery 'system' and confine {chosen} yourself")
    digest = hashlib.sha256(LOOPBACK_PROFILE_XML.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"shadowpsr-fastdds-loopback-{digest}.xml"
    if not path.is_file() or path.read_text() != LOOPBACK_PROFILE_XML:
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            stream.write(LOOPBACK_PROFILE_XML)
        os.replace(temporary, path)
    settings = {"RMW_IMPLEMENTATION": LOOPBACK_RMW, "FASTDDS_DEFAULT_PROFILES_FILE": str(path),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
    os.environ.update(settings)
    for name in ("ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ.pop(name, None)
    return settings


def image_to_bgr(encoding: str, height: int, width: int, step: int, data: Any) -> np.ndarray:
    """A sensor_msgs/Image payload as a BGR (H, W, 3) uint8 array; SourceError for other encodings."""
    if encoding not in ENCODINGS:
        raise SourceError(f"encoding {encoding!r} is not supported ({', '.join(ENCODINGS)})")
    channels = 1 if encoding == "mono8" else 3
    buffer = np.frombuffer(data, dtype=np.uint8)
    if height <= 0 or width <= 0 or step < width * channels or buffer.size < height * step:
        raise SourceError(f"image of {width}x{height} ({encoding}, step {step}) has {buffer.size} bytes of data")
    rows = buffer[: height * step].reshape(height, step)[:, : width * channels]
    if encoding == "mono8":
        return cv2.cvtColor(np.ascontiguousarray(rows), cv2.COLOR_GRAY2BGR)
    image = rows.reshape(height, width, 3)
    return np.ascontiguousarray(image[:, :, ::-1] if encoding == "rgb8" else image)


class _NodeThread:
    """One rclpy context and node, spun by a single-threaded executor on a daemon thread."""

    def __init__(self, name: str, label: str, domain_id: int | None, discovery: str) -> None:
        if discovery not in ("localhost", "system"):
            raise SourceError(f"{label}: discovery must be 'localhost' or 'system', got {discovery!r}")
        if discovery == "localhost":
            confine_to_localhost()
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
        except ImportError as error:
            raise SourceError(f"{label}: ROS 2 is not available ({error}); {ROS_EXTRA_HINT}") from None
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, name=f"ros2:{label}", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # shut down under the executor (close)
            pass

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()


class Ros2ImageSource(FrameSource):
    """Frames from a ``sensor_msgs/Image`` topic (see the module docstring).

    The node has its own rclpy context and spins on a daemon thread; ``read`` may be called
    from any one thread.
    """

    def __init__(self, topic: str, *, open_timeout_s: float = 5.0, buffer: int = 4,
                 domain_id: int | None = None, discovery: str = "localhost") -> None:
        if not topic.startswith("/"):
            raise SourceError(f"ros2:{topic}: the topic must start with '/' (e.g. ros2:/camera/image_raw)")
        self.topic = topic
        self.name = f"ros2:{topic}"
        self.open_timeout_s = float(open_timeout_s)
        self.domain_id = domain_id
        self.discovery = discovery
        self._buffer = int(buffer)
        self._ros: _NodeThread | None = None
        self._open()

    def _open(self) -> None:
        self._frames: queue.Queue[FramePacket | str] = queue.Queue(maxsize=self._buffer)
        self._index = 0
        self._had_publisher = False
        self.last_header_stamp_s: float | None = None
        self._stamps: dict[int, float] = {}
        self.opened_monotonic_s = time.monotonic()
        ros = _NodeThread("shadowpsr_camera", self.name, self.domain_id, self.discovery)
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Image

        # Best effort receives from reliable and best-effort camera drivers alike.
        ros.node.create_subscription(Image, self.topic, self._on_image, qos_profile_sensor_data)
        self._ros = ros
        deadline = time.monotonic() + self.open_timeout_s
        while ros.node.count_publishers(self.topic) == 0:
            if time.monotonic() > deadline:
                self.close()
                raise SourceError(f"{self.name}: no publisher on {self.topic} within {self.open_timeout_s:g} s")
            time.sleep(0.01)
        self._had_publisher = True

    def _on_image(self, message: Any) -> None:
        """Executor thread: convert and queue one frame (dropping the oldest when full)."""
        received = time.monotonic()
        try:
            image = image_to_bgr(message.encoding, message.height, message.width, message.step, message.data)
        except SourceError as error:
            self._put(str(error))
            return
        self.last_header_stamp_s = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        self._stamps[self._index] = self.last_header_stamp_s
        self._stamps.pop(self._index - 4 * self._buffer - 64, None)
        self._put(FramePacket(image=image, index=self._index, timestamp_s=received - self.opened_monotonic_s))
        self._index += 1

    def _put(self, item: FramePacket | str) -> None:
        while True:
            try:
                self._frames.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._frames.get_nowait()  # drop the oldest
                except queue.Empty:
                    pass

    def header_stamp(self, index: int) -> float | None:
        """The publisher's header stamp of frame ``index`` [s, ROS time], while it is recent."""
        return self._stamps.get(index)

    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        ros = self._ros
        if ros is None:
            raise SourceError(f"{self.name}: source is closed")
        try:
            item = self._frames.get(timeout=timeout_s)
        except queue.Empty:
            if self._had_publisher and ros.node.count_publishers(self.topic) == 0:
                raise SourceError(f"{self.name}: the publisher left (camera lost)") from None
            raise SourceError(f"{self.name}: no frame within {timeout_s:g} s") from None
        if isinstance(item, str):
            raise SourceError(f"{self.name}: {item}")
        return item

    def close(self) -> None:
        ros, self._ros = self._ros, None
        if ros is not None:
            ros.close()

    def reopen(self) -> None:
        self.close()
        self._open()


def bgr_to_image_message(image: np.ndarray, encoding: str, stamp_s: float, frame_id: str = "camera") -> Any:
    """A BGR (H, W, 3) uint8 frame as a sensor_msgs/Image in ``encoding`` (rgb8, bgr8 or mono8)."""
    from sensor_msgs.msg import Image

    if encoding not in ENCODINGS:
        raise SourceError(f"encoding {encoding!r} is not supported ({', '.join(ENCODINGS)})")
    if encoding == "mono8":
        pixels = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    else:
        pixels = image[:, :, ::-1] if encoding == "rgb8" else image
    pixels = np.ascontiguousarray(pixels)
    message = Image(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding, is_bigendian=0,
                    step=pixels.shape[1] * (1 if encoding == "mono8" else 3))
    seconds = int(stamp_s // 1)
    message.header.stamp.sec, message.header.stamp.nanosec = seconds, int((stamp_s - seconds) * 1e9) % 1_000_000_000
    message.header.frame_id = frame_id
    message.data = pixels.tobytes()
    return message


class Ros2ImagePublisher:
    """Publishes BGR frames on a ``sensor_msgs/Image`` topic (a camera node for tests, benchmarks, dry runs)."""

    def __init__(self, topic: str, encoding: str = "bgr8", *, domain_id: int | None = None,
                 discovery: str = "localhost", reliable: bool = False) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.topic = topic
        self.encoding = encoding
        self._ros: _NodeThread | None = _NodeThread("shadowpsr_camera_publisher", f"ros2:{topic}", domain_id, discovery)
        from sensor_msgs.msg import Image

        reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
        self._publisher = self._ros.node.create_publisher(Image, topic, QoSProfile(depth=2, reliability=reliability))

    def subscribers(self) -> int:
        """How many subscriptions match this publisher."""
        return self._publisher.get_subscription_count()

    def publish(self, image: np.ndarray, encoding: str | None = None, stamp_s: float | None = None) -> None:
        """Publish one BGR frame (stamped now unless ``stamp_s`` [s, ROS time] is given)."""
        assert self._ros is not None, "publisher is closed"
        now = self._ros.node.get_clock().now().nanoseconds * 1e-9 if stamp_s is None else stamp_s
        self._publisher.publish(bgr_to_image_message(image, encoding or self.encoding, now))

    def publish_message(self, message: Any) -> None:
        """Publish a prepared sensor_msgs/Image (e.g. an unsupported encoding, in tests)."""
        self._publisher.publish(message)

    def close(self) -> None:
        ros, self._ros = self._ros, None
        if ros is not None:
            ros.close()
