"""Speed of the loop and of `shadowpsr reproduce` (figures printed; not a timed test).

- the whole reproduce run (its defaults: 6 pairs with memory x 2000 steps, six predictors);
- a headless two-phase run of 2 x 5 minutes of simulated interaction (18000 camera frames),
  behaviour level, with the quick arm at 8 Hz (4800 steps) and with the simulated WAM at
  its embodied rate (sessions.embedded.EMBODIED_STEP_RATE_HZ; goal < 30 s each);
- the embedded loop with real pixels (synthetic camera + GesturePipeline + simulated WAM):
  frames per second, over a short run (set --pixel-seconds).

Run: python benchmarks/loop_speed.py [--skip-reproduce] [--pixel-seconds 10]
Timings on a shared machine are indicative; rerun on a quiet one.
"""

from __future__ import annotations

import argparse
import time

from sessions.embedded import build_behaviour_loop, build_embedded_loop
from sessions.reproduce import ReproduceConfig, run_reproduce


def two_phase_behaviour_run(seed: int = 0, minutes: float = 5.0, robot: str | None = None) -> tuple[float, float, float, int]:
    """(wall, CPU) seconds, step rate [Hz] and steps of imitate + non-imitate phases of ``minutes`` each."""
    loop = build_behaviour_loop(seed=seed, intent="imitate", robot=robot)
    steps = int(minutes * 60 * loop.config.step_rate_hz)
    started, cpu = time.perf_counter(), time.process_time()
    loop.run_steps(steps)
    loop.set_phase("non-imitate")
    loop.run_steps(steps)
    return time.perf_counter() - started, time.process_time() - cpu, loop.config.step_rate_hz, 2 * steps


def pixel_run(seconds: float, seed: int = 0) -> tuple[float, float, int]:
    built = time.perf_counter()
    loop = build_embedded_loop(seed=seed, intent="imitate")
    build_seconds = time.perf_counter() - built
    steps = int(seconds * loop.config.step_rate_hz)
    started = time.perf_counter()
    loop.run_steps(steps)
    elapsed = time.perf_counter() - started
    return build_seconds, elapsed, loop.frame_index


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-reproduce", action="store_true")
    parser.add_argument("--pixel-seconds", type=float, default=10.0, help="simulated seconds of the pixel run (0: skip)")
    args = parser.parse_args()
    if not args.skip_reproduce:
        started, cpu = time.perf_counter(), time.process_time()
        run_reproduce(ReproduceConfig())
        print(
            f"reproduce (defaults: 6 pairs with memory x 2000 steps): {time.perf_counter() - started:.1f} s wall, "
            f"{time.process_time() - cpu:.1f} s CPU (goal < 30 s)"
        )
    for robot, label in ((None, "quick behaviour-level arm"), ("wam4", "simulated WAM (player, driver, recognition)")):
        wall, cpu, rate, steps = two_phase_behaviour_run(robot=robot)
        print(
            f"headless two-phase 2 x 5 min at {rate:g} Hz, behaviour-level perception, {label} "
            f"({steps} steps, 18000 frames): {wall:.1f} s wall, {cpu:.1f} s CPU (goal < 30 s)"
        )
    if args.pixel_seconds > 0:
        build_seconds, elapsed, frames = pixel_run(args.pixel_seconds)
        print(
            f"embedded loop with pixels: build (incl. calibration) {build_seconds:.1f} s; {frames} frames "
            f"({args.pixel_seconds:.0f} s simulated) in {elapsed:.1f} s = {frames / elapsed:.0f} frames/s "
            f"(real time needs 30); 2 x 5 min would take ~{18000 / (frames / elapsed):.0f} s"
        )


if __name__ == "__main__":
    main()
