"""Recording size and CPU of a session's Rerun recording (goal: 10 min of full video at 15 fps
<= 300 MB and <= 15% of one core), and the same with landmarks only.

A pool of real frames is made first (perception's synthetic camera at 640x480 and the real
GesturePipeline, gestures changing every ~0.7 s) together with the steps of a behaviour-level
loop; then a whole session of ``--minutes`` at 30 camera fps and 8 steps/s is written through
SessionRecording as fast as possible (cycling the pool), so 10 minutes take well under 10
minutes; flushes fall due on the session clock, as in a real-time session, so the chunking
(and so the size as written) is that of a live run. CPU is the process CPU time of the
writing (all threads, including the SDK's own) plus the one compaction at close (``rerun
rrd optimize``, a child process), divided by the session's length: the fraction of one
core a real-time session needs.
Figures taken on a loaded machine are indicative.

    python benchmarks/study_recording_cost.py [--minutes 10] [--pool 240]
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sessions.embedded import build_behaviour_loop, calibrate_synthetic_person
from sessions.recording import SessionRecording
from sessions.recovery import optimize_recording
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord

FRAME_RATE, STEP_RATE = 30.0, 8.0


def frame_pool(n: int, seed: int = 3) -> list[tuple[np.ndarray, object]]:
    """(image, PerceptionResult) of ``n`` consecutive frames of a synthetic person."""
    from perception.person import PersonAppearance
    from perception.pipeline import GesturePipeline
    from perception.synthetic import SyntheticCamera

    from perception.exceptions import PerceptionError

    person = PersonAppearance.random(np.random.default_rng([seed, 21]))
    try:
        pipeline = GesturePipeline(calibrate_synthetic_person(person, seed, FRAME_RATE, (640, 480)))
    except PerceptionError as error:  # the same fields, so the recording does the same work
        print(f"perception calibration failed ({error}); overlay points and probabilities are synthetic")
        pipeline = None
    camera = SyntheticCamera(person, seed=seed, width=640, height=480, fps=FRAME_RATE)
    rng = np.random.default_rng(seed)
    pool = []
    for i in range(n):
        if i % 20 == 0:
            camera.set_gesture(BEHAVIOURS[int(rng.integers(3))])
        packet = camera.read(2.0)
        if pipeline is not None:
            result = pipeline.process(packet.image)
        else:
            xy = rng.uniform(100, 400, size=(4, 2))
            result = SimpleNamespace(wrist=xy[0], hand_centre=xy[1], fingertip1=xy[2], fingertip2=xy[3],
                                     probabilities=rng.dirichlet(np.ones(3)), label=packet.truth)
        pool.append((packet.image, result))
    return pool


def steps_of(n: int) -> list[StepRecord]:
    loop = build_behaviour_loop(seed=1)
    return loop.run_steps(n)


def record(path: Path, consent: str, minutes: float, pool: list, steps: list[StepRecord]) -> dict[str, float]:
    n_frames = int(minutes * 60 * FRAME_RATE)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(64, 4))
    frames = [FrameRecord(i, i / FRAME_RATE, i * 8 // 30, pool[i % len(pool)][0], pool[i % len(pool)][1], None, q[i % 64], q[(i + 1) % 64])
              for i in range(min(n_frames, len(pool)))]  # the records themselves are cheap; images are shared
    now = [0.0]  # [s] session time: flushes fall due as they would in a real-time session
    cpu0, wall0 = time.process_time(), time.perf_counter()
    recording = SessionRecording(path, f"bench-{consent}", consent, video_fps=15.0, clock=lambda: now[0])
    recording.log_model(["j1", "j2", "j3", "j4"], None, "wam4")
    step_index = 0
    for i in range(n_frames):
        now[0] = i / FRAME_RATE
        template = frames[i % len(frames)]
        frame = FrameRecord(i, i / FRAME_RATE, step_index, template.image, template.perception, None,
                            template.robot_q_commanded, template.robot_q_measured)
        recording.log_frame(frame)
        if int((i + 1) * STEP_RATE / FRAME_RATE) > step_index:
            s = steps[step_index % len(steps)]
            recording.log_step(StepRecord(step_index, (i + 1) / FRAME_RATE, s.phase, s.robot_behaviour, s.person_behaviour,
                                          s.measured_robot_behaviour, s.action, s.observation, s.origin, s.stage,
                                          s.exploration_probability, s.predicted_observation, s.naive_observation,
                                          s.core_test_predictions))
            step_index += 1
    recording.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    written_mb = path.stat().st_size / 1e6
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    compact_wall0 = time.perf_counter()
    optimize_recording(path)  # what Session.close does once at the end
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    compact_cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    session_s = n_frames / FRAME_RATE
    size_mb = path.stat().st_size / 1e6
    return {"frames": n_frames, "steps": step_index, "images": recording.counts["camera/image"],
            "written_mb": written_mb, "size_mb": size_mb, "cpu_s": cpu, "wall_s": wall, "compact_cpu_s": compact_cpu,
            "compact_wall_s": time.perf_counter() - compact_wall0,
            "core_fraction": (cpu + compact_cpu) / session_s, "mb_per_10min": size_mb * 600 / session_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--pool", type=int, default=240, help="distinct rendered frames to cycle through")
    args = parser.parse_args()
    t = time.perf_counter()
    pool = frame_pool(args.pool)
    steps = steps_of(600)
    print(f"pool of {len(pool)} frames and {len(steps)} steps made in {time.perf_counter() - t:.1f} s")
    with tempfile.TemporaryDirectory() as folder:
        for consent in ("full-video", "landmarks", "no-video"):
            r = record(Path(folder) / f"{consent}.rrd", consent, args.minutes, pool, steps)
            print(f"{consent:10}: {args.minutes:g} min = {r['frames']} frames, {r['steps']} steps, {r['images']} JPEG frames; "
                  f"{r['written_mb']:.1f} MB as written, {r['size_mb']:.1f} MB compacted (goal <= 300 MB per 10 min: "
                  f"{r['mb_per_10min']:.1f}); CPU {r['cpu_s']:.1f} s writing + {r['compact_cpu_s']:.1f} s compacting = "
                  f"{100 * r['core_fraction']:.1f}% of one core in real time (goal <= 15%); "
                  f"wall {r['wall_s']:.1f} s + {r['compact_wall_s']:.1f} s")


if __name__ == "__main__":
    main()
