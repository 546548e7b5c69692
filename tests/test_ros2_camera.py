"""Ros2ImageSource against a camera node publishing synthetic frames in this process (real ROS 2, loopback)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from ros2_support import DOMAIN_ID, require_ros, unique_namespace, wait_until

require_ros()

from perception.exceptions import SourceError  # noqa: E402
from perception.ros2_source import Ros2ImagePublisher, Ros2ImageSource, bgr_to_image_message  # noqa: E402
from perception.synthetic import SyntheticCamera  # noqa: E402


def camera_pair(encoding: str = "bgr8", **source: object) -> tuple[Ros2ImagePublisher, Ros2ImageSource]:
    topic = unique_namespace("cam") + "/image_raw"
    publisher = Ros2ImagePublisher(topic, encoding, domain_id=DOMAIN_ID)
    camera = Ros2ImageSource(topic, domain_id=DOMAIN_ID, **source)  # type: ignore[arg-type]
    wait_until(lambda: publisher.subscribers() > 0, 5.0, "the subscription to match")
    return publisher, camera


@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "mono8"])
def test_frames_round_trip_exactly(encoding: str) -> None:
    synthetic = SyntheticCamera(seed=5, width=320, height=240)
    frames = [synthetic.read().image for _ in range(3)]
    publisher, camera = camera_pair(encoding)
    try:
        received = []
        for image in frames:
            publisher.publish(image)
            received.append(camera.read(timeout_s=3.0))
        for image, packet in zip(frames, received):
            expected = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR) if encoding == "mono8" else image
            assert packet.image.shape == (240, 320, 3) and packet.image.dtype == np.uint8
            np.testing.assert_array_equal(packet.image, expected)
        assert [p.index for p in received] == [0, 1, 2]
        assert received[0].timestamp_s <= received[1].timestamp_s <= received[2].timestamp_s
        assert camera.last_header_stamp_s is not None and abs(camera.last_header_stamp_s - time.time()) < 5
        assert camera.header_stamp(0) <= camera.header_stamp(2) == camera.last_header_stamp_s
    finally:
        camera.close()
        publisher.close()


def test_other_encodings_and_bad_sizes_are_clear_errors() -> None:
    publisher, camera = camera_pair()
    try:
        message = bgr_to_image_message(np.zeros((4, 6, 3), np.uint8), "bgr8", time.time())
        message.encoding = "yuv422"
        publisher.publish_message(message)
        with pytest.raises(SourceError, match=r"ros2:/.*encoding 'yuv422' is not supported \(rgb8, bgr8, mono8\)"):
            camera.read(timeout_s=3.0)
        message.encoding, message.height = "bgr8", 40  # the data holds 4 rows, not 40
        publisher.publish_message(message)
        with pytest.raises(SourceError, match="bytes of data"):
            camera.read(timeout_s=3.0)
        publisher.publish(np.full((4, 6, 3), 7, np.uint8))  # and the next good frame still reads
        assert camera.read(timeout_s=3.0).image.max() == 7
    finally:
        camera.close()
        publisher.close()


def test_timeouts_and_a_lost_camera_behave_like_the_opencv_sources() -> None:
    topic = unique_namespace("nobody") + "/image_raw"
    started = time.monotonic()
    with pytest.raises(SourceError, match=r"no publisher on .* within 0.5 s"):
        Ros2ImageSource(topic, domain_id=DOMAIN_ID, open_timeout_s=0.5)
    assert time.monotonic() - started < 3.0
    publisher, camera = camera_pair()
    try:
        started = time.monotonic()
        with pytest.raises(SourceError, match="no frame within 0.3 s"):
            camera.read(timeout_s=0.3)
        assert time.monotonic() - started < 1.0
        publisher.close()
        wait_until(lambda: camera._ros is not None and camera._ros.node.count_publishers(camera.topic) == 0, 5.0,
                   "the publisher to leave the graph")
        with pytest.raises(SourceError, match="camera lost"):
            camera.read(timeout_s=0.3)
        camera.close()
        with pytest.raises(SourceError, match="closed"):
            camera.read(timeout_s=0.1)
        camera.close()  # idempotent
    finally:
        camera.close()
        publisher.close()


def test_open_source_dispatches_ros2_topics_and_keeps_the_newest_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    from perception.sources import open_source

    topic = unique_namespace("spec") + "/image"
    publisher = Ros2ImagePublisher(topic, "bgr8", domain_id=DOMAIN_ID)
    with pytest.raises(SourceError, match="must start with '/'"):
        open_source("ros2:camera")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN_ID))  # open_source takes the domain from the environment
    camera = open_source(f"ros2:{topic}")
    try:
        assert isinstance(camera, Ros2ImageSource) and camera.name == f"ros2:{topic}"
        wait_until(lambda: publisher.subscribers() > 0, 5.0, "the subscription to match")
        for value in range(8):  # more than the buffer of 4
            publisher.publish(np.full((2, 2, 3), value, np.uint8))
            time.sleep(0.02)
        time.sleep(0.2)
        values = [int(camera.read(timeout_s=1.0).image[0, 0, 0]) for _ in range(4)]
        assert values == [4, 5, 6, 7]
    finally:
        camera.close()
        publisher.close()
