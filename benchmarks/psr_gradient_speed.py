"""Online gradient PSR speed: update steps per second with the paper's 20 tests, one core.

Goal (issue 2): >= 100,000 steps/s. Prints steps/s for ``GradientPSR.fit`` (the batch
entry point; same result as calling ``update`` step by step) and for the per-step
``predict`` + ``update`` pair the interaction loop calls, by CPU time of this process
(``time.process_time``, less sensitive to other processes than wall time) and by wall
time. Figures taken on a shared or loaded machine are indicative; rerun on a quiet one.

    python benchmarks/psr_gradient_speed.py [--steps 200000] [--max-length 2]
"""

from __future__ import annotations

import argparse
import os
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
    args = parser.parse_args()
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
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"gradient PSR, {len(learner.tests_)} tests (max length {args.max_length}), {args.steps} steps, load average {load:.2f}")
    print(f"  {'':34} {'CPU time':>14} {'wall time':>14}")
    for label, (cpu, wall), n in (
        ("fit (uniform policy)", fit, args.steps),
        ("fit (behaviour probabilities)", fit_weighted, args.steps),
        ("predict + update per step", stepped, n_loop),
    ):
        print(f"  {label:34} {n / cpu:10,.0f} /s {n / wall:10,.0f} /s")
    print(f"  final Pr(o = a | a) = {learner.predict(0)[0]:.3f}, {learner.predict(1)[1]:.3f} (truth 0.9)")


if __name__ == "__main__":
    main()
