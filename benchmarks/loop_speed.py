"""Speed of the loop and of `shadowpsr reproduce` (figures printed; not a timed test).

- `shadowpsr reproduce` as a user runs it (its defaults: 6 pairs with memory x 2000 steps, six
  predictors, the report and its figures written), in a subprocess, median of --runs;
- one two-phase headless run with pixels, exactly as a user runs it (`shadowpsr session run
  --headless`: calibration, 2 x 5 min of synthetic camera + GesturePipeline + simulated WAM at
  the embodied rate, SQLite + Rerun recording), in a subprocess: wall and CPU (the command and
  its rendering process), median of --runs; each run in a fresh data folder (the calibration
  is fitted), or with --warm in one folder whose calibration cache the first run filled;
- a headless two-phase run of 2 x 5 minutes of simulated interaction (18000 camera frames),
  behaviour level, with the quick arm at 8 Hz (4800 steps) and with the simulated WAM at
  its embodied rate (sessions.embedded.EMBODIED_STEP_RATE_HZ; goal < 30 s each);
- the embedded loop with real pixels (synthetic camera + GesturePipeline + simulated WAM):
  frames per second, over a short run (set --pixel-seconds).

Run: python benchmarks/loop_speed.py [--skip-reproduce] [--skip-session] [--runs 3] [--warm] [--pixel-seconds 10]
Timings on a shared machine are indicative (the load average is printed); rerun on a quiet one.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
import time

from sessions.embedded import build_behaviour_loop, build_embedded_loop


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


def _load() -> str:
    with open("/proc/loadavg") as handle:
        return handle.read().split()[0]


def _timed_command(arguments: list[str], folder: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of `shadowpsr ARGUMENTS` in a subprocess, as a user runs it (app.cli, with its
    one BLAS thread); CPU is user + system of the command and every process it waited for."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "app.cli", *arguments], check=True, stdout=subprocess.DEVNULL,
                   env=dict(os.environ, HOME=str(folder / "home")), cwd=Path(__file__).resolve().parent.parent)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def headless_session_run(data_dir: Path, seed: int = 0, phase_seconds: float = 300.0) -> tuple[float, float]:
    """(wall, CPU) seconds of `shadowpsr session run --headless` (pixels, defaults; the rendering process included)."""
    return _timed_command(["session", "run", "--headless", "--seed", str(seed), "--data-dir", str(data_dir),
                           "--phase-seconds", str(phase_seconds)], data_dir.parent)


def _median_line(label: str, runs: list[tuple[float, float]]) -> str:
    walls, cpus = [w for w, _ in runs], [c for _, c in runs]
    each = ", ".join(f"{w:.1f}/{c:.1f}" for w, c in runs)
    return (f"{label}: median {statistics.median(walls):.1f} s wall, {statistics.median(cpus):.1f} s CPU "
            f"over {len(runs)} runs (wall/CPU each: {each}; goal < 30 s wall)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-reproduce", action="store_true")
    parser.add_argument("--skip-session", action="store_true", help="skip the two-phase headless run with pixels")
    parser.add_argument("--runs", type=int, default=3, help="runs of reproduce and of the headless session (median)")
    parser.add_argument("--warm", action="store_true", help="headless runs share a data folder (calibration cached after the first)")
    parser.add_argument("--seed", type=int, default=5, help="seed of the headless session's simulated participant")
    parser.add_argument("--phase-seconds", type=float, default=300.0, help="length of each phase of the headless run (paper: 300)")
    parser.add_argument("--pixel-seconds", type=float, default=10.0, help="simulated seconds of the pixel run (0: skip)")
    args = parser.parse_args()
    print(f"load average {_load()} on {os.cpu_count()} cores", flush=True)
    if not args.skip_reproduce:
        with tempfile.TemporaryDirectory(prefix="shadowpsr-loop-speed-") as folder:
            runs = [_timed_command(["reproduce", "--out", str(Path(folder) / f"out-{index}")], Path(folder))
                    for index in range(args.runs)]
        print(_median_line("shadowpsr reproduce (defaults: 6 pairs with memory x 2000 steps, report and figures written)", runs)
              + f"; load {_load()}", flush=True)
    if not args.skip_session:
        with tempfile.TemporaryDirectory(prefix="shadowpsr-loop-speed-") as folder:
            runs = []
            for index in range(args.runs):
                data = Path(folder) / ("data" if args.warm else f"data-{index}")
                runs.append(headless_session_run(data, seed=args.seed, phase_seconds=args.phase_seconds))
                print(f"  headless run {index + 1}: {runs[-1][0]:.1f} s wall, {runs[-1][1]:.1f} s CPU, load {_load()}", flush=True)
        cache = "warm calibration cache after the first run" if args.warm else "calibration fitted in every run"
        print(_median_line(f"headless two-phase run with pixels, 2 x {args.phase_seconds:g} s, seed {args.seed} ({cache})", runs)
              + f"; load {_load()}", flush=True)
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
