"""Discovery speed over all tests up to length 2, 3, 4 and 5 (paper II-B, III-C).

Goal (issue 2): length 4 (340 tests, the paper's "intractable" case) <= 50 ms, length 5
(1364 tests) <= 2 s. D is estimated from counts over suffix histories of one trajectory of
the paper's Fig. 2 pattern (uniform random actions); histories are all those up to the
test length (so D is about square). Prints, per length, the time to build D from counts
and the time of each discovery method on it, with the rank found. Figures on a loaded
machine are indicative.

    python benchmarks/psr_discovery_speed.py [--steps 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as the goal is stated
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from psr.discovery import METHODS, discover_core_tests, dynamics_matrix_from_counts  # noqa: E402
from psr.sequences import enumerate_tests  # noqa: E402


def imitation_pattern(steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two states [0 0] / [1 1]: the same action keeps the observation (0.95), the other flips it (0.9)."""
    actions = rng.integers(0, 2, steps)
    u = rng.random(steps)
    observations = np.empty(steps, dtype=np.int64)
    state = 0
    for t in range(steps):
        keep = u[t] < (0.95 if actions[t] == state else 0.1)
        state = state if keep else 1 - state
        observations[t] = state
    return actions, observations


def best_of(repeat: int, fn) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    actions, observations = imitation_pattern(args.steps, np.random.default_rng(args.seed))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"discovery on D from counts of one {args.steps}-step trajectory (Fig. 2 pattern, rank 2), load average {load:.2f}")
    print(f"{'length':>6} {'tests':>6} {'D shape':>12} {'build D':>9}  " + "  ".join(f"{m:>16}" for m in METHODS))
    for length in (2, 3, 4, 5):
        tests = enumerate_tests(2, 2, length)
        build, matrix = best_of(1, lambda tests=tests, length=length: dynamics_matrix_from_counts(
            actions, observations, tests, 2, 2, max_history_length=length, min_count=1))
        cells = []
        for method in METHODS:
            seconds, result = best_of(args.repeat, lambda matrix=matrix, tests=tests, method=method: discover_core_tests(
                matrix.estimate, tests, method, matrix.standard_error))
            cells.append(f"{seconds * 1e3:9.1f} ms r={result.rank:<3}")
        shape = f"{matrix.estimate.shape[0]}x{matrix.estimate.shape[1]}"
        print(f"{length:>6} {len(tests):>6} {shape:>12} {build * 1e3:7.0f}ms  " + "  ".join(cells))


if __name__ == "__main__":
    main()
