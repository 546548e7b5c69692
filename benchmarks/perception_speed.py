"""Frames per second of the gesture pipeline and of the synthetic camera, 640x480, one core.

The process is pinned to one CPU and OpenCV to one thread. Frames are rendered into memory
first, so the pipeline figure is GesturePipeline.process alone (segmentation, hand model,
n = 7 dispersion features, Gaussian classification). Goal (issue 3): >= 300 fps; the
camera delivers 30. On a shared, loaded machine the figures are indicative only.

    python benchmarks/perception_speed.py [--frames 900] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline
from perception.person import PersonAppearance
from perception.pipeline import GesturePipeline
from perception.synthetic import SyntheticCamera
from perception.timeline import Timeline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)
    person = PersonAppearance.random(np.random.default_rng(args.seed))

    timeline = calibration_timeline(repeats=2, frames_per_gesture=60)
    camera = SyntheticCamera(person, seed=args.seed, timeline=timeline, n_frames=timeline.n_frames)
    calibration = fit_calibration([packet.image for packet in camera], timeline.labels())

    test = Timeline.random(np.random.default_rng(args.seed), args.frames)
    render_fps = []
    frames: list[np.ndarray] = []
    for _ in range(args.repeats):
        camera = SyntheticCamera(person, seed=args.seed + 1, timeline=test, n_frames=args.frames)
        started = time.perf_counter()
        frames = [packet.image for packet in camera]
        render_fps.append(len(frames) / (time.perf_counter() - started))

    pipeline_fps, pipeline_cpu_fps = [], []
    labelled = 0
    for _ in range(args.repeats):
        pipeline = GesturePipeline(calibration)
        started, started_cpu = time.perf_counter(), time.process_time()
        for image in frames:
            labelled += pipeline.process(image).label is not None
        pipeline_fps.append(len(frames) / (time.perf_counter() - started))
        pipeline_cpu_fps.append(len(frames) / (time.process_time() - started_cpu))

    print(f"one core, cv2 threads {cv2.getNumThreads()}, {frames[0].shape[1]}x{frames[0].shape[0]}, "
          f"{len(frames)} frames x {args.repeats} repeats")
    print(f"pipeline (GesturePipeline.process): best {max(pipeline_fps):.0f} fps, median {np.median(pipeline_fps):.0f} fps "
          f"({1000 / max(pipeline_fps):.2f} ms/frame; goal >= 300 fps)")
    print(f"pipeline per CPU second (process time, less sensitive to other load): best {max(pipeline_cpu_fps):.0f} fps")
    print(f"synthetic camera (render):          best {max(render_fps):.0f} fps, median {np.median(render_fps):.0f} fps "
          f"({1000 / max(render_fps):.2f} ms/frame)")
    print(f"frames with a label: {labelled / (len(frames) * args.repeats):.3f}")


if __name__ == "__main__":
    main()
