"""The lab side of the ROS 2 benchmarks, in its own process: a fake arm controller and a camera node.

``python benchmarks/ros2_lab.py --namespace /bench --domain-id 42 [--camera-fps 30]`` starts
robot.ros2_fake_controller.FakeTrajectoryController for an arm (--robot, default wam4; and, with --camera-fps,
a node publishing synthetic 640x480 frames on <namespace>/image_raw), prints "ready",
runs until its standard input closes, then prints one JSON line: the controller's message
arrivals (ROS time, header stamp), rejections, and its arm history when --history is given.
``LabProcess`` starts and stops it from a benchmark.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class LabProcess:
    """The lab side as a child process (see the module docstring)."""

    def __init__(self, namespace: str, domain_id: int, camera_fps: float = 0.0, servo_time_constant_s: float = 0.02,
                 rate_hz: float = 200.0, robot: str = "wam4") -> None:
        command = [sys.executable, str(Path(__file__).resolve()), "--namespace", namespace, "--domain-id", str(domain_id),
                   "--camera-fps", str(camera_fps), "--servo", str(servo_time_constant_s), "--rate", str(rate_hz),
                   "--robot", robot]
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = self.process.stdout.readline().strip()  # type: ignore[union-attr]
        if line != "ready":
            raise RuntimeError(f"the lab process did not start: {line!r}")

    def stop(self) -> dict[str, Any]:
        """Close its input and return its JSON report."""
        out, _ = self.process.communicate(timeout=60)
        return json.loads(out.strip().splitlines()[-1])


def camera_loop(topic: str, domain_id: int, fps: float, stop: threading.Event) -> None:
    """Publish pre-rendered synthetic frames (a person doing Nod, Talk and None) at ``fps``."""
    import numpy as np

    from perception.person import PersonAppearance
    from perception.ros2_source import Ros2ImagePublisher
    from perception.synthetic import SyntheticCamera
    from perception.timeline import Timeline

    timeline = Timeline.random(np.random.default_rng(7), 240, min_frames=30, max_frames=90)
    camera = SyntheticCamera(PersonAppearance.random(np.random.default_rng(7)), seed=7, timeline=timeline, n_frames=240)
    frames = [packet.image for packet in camera]
    publisher = Ros2ImagePublisher(topic, "bgr8", domain_id=domain_id, reliable=True)
    start, index = time.monotonic(), 0
    try:
        while not stop.is_set():
            publisher.publish(frames[index % len(frames)])
            index += 1
            delay = start + index / fps - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        publisher.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--domain-id", type=int, required=True)
    parser.add_argument("--camera-fps", type=float, default=0.0)
    parser.add_argument("--servo", type=float, default=0.02)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--robot", default="wam4")
    args = parser.parse_args()
    from robot.model import RobotModel
    from robot.ros2_fake_controller import FakeTrajectoryController

    model = RobotModel.load(args.robot)
    fake = FakeTrajectoryController(model.joint_names, model.rest, namespace=args.namespace, domain_id=args.domain_id,
                                    servo_time_constant_s=args.servo, rate_hz=args.rate, robot_description=model.urdf_xml)
    stop = threading.Event()
    camera = None
    if args.camera_fps > 0:
        camera = threading.Thread(target=camera_loop, args=(args.namespace + "/image_raw", args.domain_id, args.camera_fps, stop))
        camera.start()
    print("ready", flush=True)
    sys.stdin.read()
    stop.set()
    if camera is not None:
        camera.join()
    fake.close()
    print(json.dumps({"arrivals": fake.arrivals, "rejected": fake.rejected, "received": fake.received}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
