"""Online gradient PSR speed: update steps per second with the paper's 20 tests, one core.

Goal (issue 2): >= 100,000 steps/s. Prints steps/s for ``GradientPSR.fit`` (the batch
entry point; same result as calling ``update`` step by step) and for the per-step
``predict`` + ``update`` pair the interaction loop calls, by CPU time of this process
(``time.process_time``, less sensitive to other processes than wall time) and by wall
time. Figures taken on a shared or loaded machine are indicative; rerun on a quiet one.

    python benchmarks/psr_gradient_speed.py [--steps 200000] [--max-length 2] [--repeat 1]

With ``--repeat N`` each figure is measured N times and the best and the median are printed
(the best is the least disturbed by other processes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as the goal is stated
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from psr.gradient import GradientPSR  # noqa: E402


def timed(fn) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one call."""
    cpu, wall = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - cpu, time.perf_counter() - wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--max-length", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1, help="measure each figure this many times")
    args = parser.parse_args()
    runs = [measure(args) for _ in range(max(1, args.repeat))]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"gradient PSR, {runs[0][0]} tests (max length {args.max_length}), {args.steps} steps, load average {load:.2f}")
    columns = "CPU best   CPU median  wall best  wall median" if len(runs) > 1 else "CPU time      wall time"
    print(f"  {'':34} {columns}")
    for i, label in enumerate(("fit (uniform policy)", "fit (behaviour probabilities)", "predict + update per step")):
        cpu = [run[1][i][0] for run in runs]
        wall = [run[1][i][1] for run in runs]
        if len(runs) > 1:
            print(f"  {label:34} {max(cpu):8,.0f} /s {statistics.median(cpu):8,.0f} /s {max(wall):8,.0f} /s {statistics.median(wall):8,.0f} /s")
        else:
            print(f"  {label:34} {cpu[0]:10,.0f} /s {wall[0]:10,.0f} /s")
    print(f"  final Pr(o = a | a) = {runs[0][2][0]:.3f}, {runs[0][2][1]:.3f} (truth 0.9)")


def measure(args: argparse.Namespace) -> tuple[int, list[tuple[float, float]], tuple[float, float]]:
    """One measurement: (n tests, [(CPU steps/s, wall steps/s)] per figure, final predictions)."""
    rng = np.random.default_rng(args.seed)
    actions = rng.integers(0, 2, args.steps)
    observations = np.where(rng.random(args.steps) < 0.9, actions, 1 - actions)
    learner = GradientPSR(max_length=args.max_length)
    fit = timed(lambda: learner.fit(actions, observations))
    weighted = GradientPSR(max_length=args.max_length)
    fit_weighted = timed(lambda: weighted.fit(actions, observations, np.full(args.steps, 0.5 + 1e-9)))
    loop = GradientPSR(max_length=args.max_length)
    n_loop = min(args.steps, 50_000)

    def per_step() -> None:
        for a, o in zip(actions[:n_loop].tolist(), observations[:n_loop].tolist()):
            loop.predict(a)
            loop.update(a, o)

    stepped = timed(per_step)
    rates = [(n / cpu, n / wall) for (cpu, wall), n in ((fit, args.steps), (fit_weighted, args.steps), (stepped, n_loop))]
    return len(learner.tests_), rates, (float(learner.predict(0)[0]), float(learner.predict(1)[1]))


if __name__ == "__main__":
    main()
