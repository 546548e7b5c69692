"""Online gradient PSR speed: update steps per second with the paper's 20 tests, one core.

Goal (issue 2): >= 100,000 steps/s. Measures three ways of learning the same sequence:

- ``fit`` (the batch entry point; same result as calling ``update`` step by step),
- ``fit`` with behaviour probabilities (the importance-weighted general step),
- the per-step ``predict`` + ``update`` pair the interaction loop calls.

Each run learns one long sequence in consecutive segments (``fit`` on slices continues where
the last slice ended, so the result equals one call over the whole sequence; checked here)
and times every segment by this process's CPU time. Printed per way: the whole-run rate,
and the best, median and 10th-percentile segment. On a shared machine other tenants slow
whole seconds at a time; the best segment is the code's undisturbed speed (the figure
``timeit`` recommends), the median and 10th percentile show how much interference there was.

    python benchmarks/psr_gradient_speed.py [--steps 200000] [--segment 10000] [--repeat 3] [--max-length 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as the goal is stated
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from psr.gradient import GradientPSR  # noqa: E402

GOAL = 100_000  # [steps/s]


def segment_rates(learn, n_steps: int, segment: int) -> tuple[float, list[float]]:
    """Call ``learn(start, stop)`` over consecutive segments: (whole-run steps/s, per-segment steps/s)."""
    rates, total = [], 0.0
    for start in range(0, n_steps, segment):
        stop = min(n_steps, start + segment)
        cpu = time.process_time()
        learn(start, stop)
        elapsed = max(time.process_time() - cpu, 1e-9)
        total += elapsed
        rates.append((stop - start) / elapsed)
    return n_steps / total, rates


def measure(actions: np.ndarray, observations: np.ndarray, args: argparse.Namespace,
            reference: GradientPSR) -> dict[str, tuple[float, list[float]]]:
    """One run of each way of learning: name -> (whole-run steps/s, per-segment steps/s);
    the segmented fit must end where ``reference`` (one fit of the whole sequence) did."""
    n = actions.size
    fitted = GradientPSR(max_length=args.max_length)
    results = {"fit (uniform policy)": segment_rates(lambda i, j: fitted.fit(actions[i:j], observations[i:j]), n, args.segment)}
    if not np.array_equal(reference.extension_parameters_, fitted.extension_parameters_):
        sys.exit("psr_gradient_speed: fitting in segments differs from one fit (the learner is not online)")
    weighted = GradientPSR(max_length=args.max_length)
    probabilities = np.full(n, 0.5 + 1e-9)  # weight just below 1: the general, importance-weighted step
    n_weighted = min(n, args.steps_slow)
    results["fit (behaviour probabilities)"] = segment_rates(
        lambda i, j: weighted.fit(actions[i:j], observations[i:j], probabilities[i:j]), n_weighted, args.segment
    )
    stepped = GradientPSR(max_length=args.max_length)
    pairs = list(zip(actions.tolist(), observations.tolist()))

    def per_step(i: int, j: int) -> None:
        predict, update = stepped.predict, stepped.update
        for a, o in pairs[i:j]:
            predict(a)
            update(a, o)

    results["predict + update per step"] = segment_rates(per_step, min(n, args.steps_slow), args.segment)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="steps learned by fit per run")
    parser.add_argument("--steps-slow", type=int, default=50_000, help="steps for the weighted fit and the per-step pair")
    parser.add_argument("--segment", type=int, default=10_000, help="steps timed together")
    parser.add_argument("--max-length", type=int, default=2, help="core tests: all tests up to this length (2: the paper's 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each way of learning")
    args = parser.parse_args()
    for name in ("steps", "steps_slow", "segment", "repeat"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    rng = np.random.default_rng(args.seed)
    actions = rng.integers(0, 2, args.steps)
    observations = np.where(rng.random(args.steps) < 0.9, actions, 1 - actions)  # Pr(o = a | a) = 0.9
    learner = GradientPSR(max_length=args.max_length).fit(actions, observations)
    runs = []
    for run in range(args.repeat):
        print(f"run {run + 1}/{args.repeat} ...", file=sys.stderr, flush=True)
        runs.append(measure(actions, observations, args, learner))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"gradient PSR, {len(learner.tests_)} tests (max length {args.max_length}), one core, CPU time, "
          f"{args.repeat} run(s) in {args.segment:,}-step segments, load average {load:.2f}")
    print(f"  {'':32} {'whole run':>10} {'best seg':>10} {'median seg':>11} {'10th pct':>10}")
    for name in runs[0]:
        whole = max(run[name][0] for run in runs)
        segments = sorted(rate for run in runs for rate in run[name][1])
        tenth = segments[len(segments) // 10]
        print(f"  {name:32} {whole:10,.0f} {segments[-1]:10,.0f} {statistics.median(segments):11,.0f} {tenth:10,.0f}")
    fit_whole = max(run["fit (uniform policy)"][0] for run in runs)
    print(f"  goal {GOAL:,} steps/s for fit: {'met' if fit_whole >= GOAL else 'NOT met'} by the best whole run")
    print(f"  final Pr(o = a | a) = {learner.predict(0)[0]:.3f}, {learner.predict(1)[1]:.3f} (truth 0.9)")


if __name__ == "__main__":
    main()
