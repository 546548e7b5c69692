"""Latency from a frame arriving on the ROS 2 image topic to the trajectory message leaving for the arm.

The lab side runs in a child process (benchmarks/ros2_lab.py): a camera node publishing a
synthetic person's 640x480 frames (bgr8, reliable) at ``--fps`` and the fake
joint_trajectory_controller. This process runs the project's chain for every frame:
perception.Ros2ImageSource.read -> perception.GesturePipeline.process (calibrated on the
same synthetic person) -> robot.GesturePlayer.step -> Ros2TrajectoryDriver.command, which
publishes the JointTrajectory; every 30 frames the arm's behaviour follows the majority
label (the loop's step, roughly). DDS is confined to loopback.

Printed, p50 / p99 / max [ms]:
- arrival -> sent: the image callback's receipt to the trajectory's ``publish()`` returning
  (queueing in the source, the pipeline, the player, the checks, the publish);
- camera stamp -> sent: from the camera node's header stamp (adds the image transport);
- sent -> controller: the trajectory's stamp to its receipt by the controller node;
- the pipeline alone; and how many frames the source dropped (it keeps the newest).
Timings on a shared machine: report the load average with them.

    python benchmarks/ros2_latency.py [--frames 900] [--fps 30]
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ros2_lab import LabProcess  # noqa: E402  (benchmarks/ros2_lab.py, beside this file)


def percentiles(values: list[float]) -> str:
    array = np.array(values) * 1000
    return f"p50 {np.percentile(array, 50):6.2f}  p99 {np.percentile(array, 99):6.2f}  max {array.max():6.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--fps", type=float, default=30.0)
    args = parser.parse_args()
    from perception.person import PersonAppearance
    from perception.pipeline import GesturePipeline
    from perception.ros2_source import Ros2ImageSource
    from robot.drivers import DriverStateError
    from robot.gestures import GesturePlayer
    from robot.model import RobotModel
    from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver
    from sessions.embedded import calibrate_synthetic_person

    model = RobotModel.load("wam4")
    person = PersonAppearance.random(np.random.default_rng(7))  # the lab camera's person
    calibration = calibrate_synthetic_person(person, 7, args.fps, (640, 480))
    pipeline = GesturePipeline(calibration)
    domain_id = random.Random(os.getpid()).randrange(11, 200)
    namespace = f"/latency{os.getpid()}"
    lab = LabProcess(namespace, domain_id, camera_fps=args.fps)
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=domain_id))
    camera = None
    arrival_to_sent, stamp_to_sent, pipeline_times = [], [], []
    labels: Counter = Counter()
    indices: list[int] = []
    faults: list[str] = []
    try:
        driver.connect()
        camera = Ros2ImageSource(namespace + "/image_raw", domain_id=domain_id)
        player = GesturePlayer(model)
        dt = 1.0 / args.fps
        print(f"load before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        for frame in range(args.frames):
            packet = camera.read(timeout_s=2.0)
            began = time.monotonic()
            result = pipeline.process(packet.image)
            processed = time.monotonic()
            labels[result.label] += 1
            if frame % 30 == 29:
                label, _ = max(labels.items(), key=lambda item: item[1])
                player.set_behaviour(label or "None")
                labels.clear()
            try:
                driver.command(player.step(dt), (frame + 1) * dt)
            except DriverStateError:  # the watchdog stopped the arm (joint states paused): count, re-arm, go on
                faults.append(driver.fault or "refused")
                driver.resume()
                continue
            sent_monotonic = driver.last_sent()[0]
            sent_wall = time.time() - (time.monotonic() - sent_monotonic)  # system (= ROS) time of the publish
            arrival = camera.opened_monotonic_s + packet.timestamp_s
            arrival_to_sent.append(sent_monotonic - arrival)
            stamp = camera.header_stamp(packet.index)
            if stamp is not None:
                stamp_to_sent.append(sent_wall - stamp)
            pipeline_times.append(processed - began)
            indices.append(packet.index)
        print(f"load after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    finally:
        if camera is not None:
            camera.close()
        driver.close()
        report = lab.stop()
    dropped = int(np.sum(np.diff(indices) - 1))
    transit = [arrived - stamp for arrived, stamp in report["arrivals"]]
    print(f"{args.frames} frames at {args.fps:g} fps, 640x480 bgr8; {dropped} dropped by the source; "
          f"{report['received']} trajectories at the controller, {len(report['rejected'])} rejected")
    for fault in faults:
        print(f"  (the driver's watchdog stopped the arm once: {fault})")
    print(f"  arrival -> trajectory sent:      {percentiles(arrival_to_sent)}")
    print(f"  camera stamp -> trajectory sent: {percentiles(stamp_to_sent)}")
    print(f"  trajectory sent -> controller:   {percentiles(transit)}")
    print(f"  GesturePipeline.process alone:   {percentiles(pipeline_times)}")


if __name__ == "__main__":
    main()
