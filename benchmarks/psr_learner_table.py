"""Learner table: MSE of Pr(o | h, a) against the exact model on standard POMDPs.

For tiger.95, paint.95, network, shuttle.95, 4x3.95 and cheese.95 with the uniform random
policy: every learner (gradient, spectral, refined, naive, exact) is trained on the first 10^3, 10^4,
10^5 and 10^6 steps of one sampled trajectory (seed 1), then measured without learning on a
separate 10^4-step trajectory (seed 2) from the start distribution: the mean over steps and
observations of (p_hat(o) - p(o))^2 with p from the belief filter. Printed as one Markdown
table (stdout); timings go to stderr.

Settings (documented here because they matter):
- gradient (paper III-C): all tests up to length 2 everywhere: GradientPSR where the alphabet
  has at most 8 action-observation pairs (tiger, paint, network), else SparseGradientPSR
  (shuttle, 4x3, cheese: the same rule over the co-executed tests, psr/gradient_sparse.py).
  Trained incrementally (the 10^4 model continues the 10^3 one); no discovery.
- spectral: SpectralPSR with its rank, test, history and observation-window lengths chosen
  by held-out likelihood on the tail of its own training data (nothing from the file),
  fitted in one batch; the choice is printed beside the file's linear dimension.
- refined: RefinedPSR, the spectral model refined by EM (psr/refined.py).
- naive: the last observation repeats (no training). exact: the exact linear PSR.

    python benchmarks/psr_learner_table.py            # full table (minutes)
    python benchmarks/psr_learner_table.py --quick    # up to 10^4 steps (seconds)
    python benchmarks/psr_learner_table.py --learners refined --sizes 1000 10000 100000
"""

from __future__ import annotations

import argparse
import os
import copy
import sys
import time
from pathlib import Path

import numpy as np

from psr.evaluation import evaluate_online
from psr.exact import ExactPSR, belief_predictions, linear_dimension
from psr.gradient import GradientPSR
from psr.gradient_sparse import SparseGradientPSR
from psr.naive import NaivePredictor
from psr.refined import RefinedPSR
from psr.pomdp import parse_pomdp
from psr.sampling import sample_trajectory
from psr.spectral import SpectralPSR

DATA = next((folder for folder in (Path(os.environ.get("SHADOWPSR_SHARED", "/nonexistent")) / "data" / "pomdp",
                                    Path(__file__).resolve().parents[2] / "shared" / "data" / "pomdp",
                                    Path("/work/shared/data/pomdp")) if folder.is_dir()),
            Path(__file__).resolve().parents[2] / "shared" / "data" / "pomdp")
DOMAINS = ("tiger.95", "paint.95", "network", "shuttle.95", "4x3.95", "cheese.95")
LEARNERS = ("gradient", "spectral", "refined", "naive", "exact")
TEST_STEPS = 10_000
CHOICES: list[str] = []  # the spectral learner's choices, printed after the table


def held_out_mse(learner, test, truth) -> float:
    """MSE on the test sequence without learning, from the empty history."""
    frozen = copy.deepcopy(learner)
    frozen.reset_history()
    return float(evaluate_online(frozen, test.actions, test.observations, truth, learn=False).mse)


def domain_rows(name: str, sizes: list[int], data_dir: Path, learners: list[str]) -> dict[str, list[float]]:
    pomdp = parse_pomdp((data_dir / f"{name}.POMDP").read_text(), name)
    train = sample_trajectory(pomdp, max(sizes), seed=1)
    test = sample_trajectory(pomdp, TEST_STEPS, seed=2)
    truth = belief_predictions(pomdp, test.actions, test.observations)
    rank = linear_dimension(pomdp).rank
    n_a, n_o = pomdp.n_actions, pomdp.n_observations
    rows: dict[str, list[float]] = {learner: [] for learner in learners}
    gradient = GradientPSR(n_a, n_o, max_length=2) if n_a * n_o <= 8 else SparseGradientPSR(n_a, n_o, max_length=2)
    trained = 0
    for size in sizes:
        start = time.perf_counter()
        if "gradient" in learners:
            gradient.fit(train.actions[trained:size], train.observations[trained:size])
            trained = size
            rows["gradient"].append(held_out_mse(gradient, test, truth))
        middle = time.perf_counter()
        if "spectral" in learners:
            spectral = SpectralPSR(n_a, n_o)
            spectral.fit(train.actions[:size], train.observations[:size])
            rows["spectral"].append(held_out_mse(spectral, test, truth))
            config = spectral.config_
            CHOICES.append(f"| {name} | {size:,} | {rank} | {spectral.rank_} | {config.test_length} | "
                           f"{config.history_length} | {config.observation_history_length} |")
        if "refined" in learners:
            refined = RefinedPSR(n_a, n_o).fit(train.actions[:size], train.observations[:size])
            rows["refined"].append(held_out_mse(refined, test, truth))
        end = time.perf_counter()
        print(f"{name} {size}: gradient {middle - start:.1f} s, spectral+refined {end - middle:.1f} s",
              file=sys.stderr, flush=True)
        if "naive" in learners:
            rows["naive"].append(held_out_mse(NaivePredictor(n_a, n_o), test, truth))
        if "exact" in learners:
            rows["exact"].append(held_out_mse(ExactPSR(pomdp), test, truth))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="train on 10^3 and 10^4 steps only")
    parser.add_argument("--sizes", type=int, nargs="*", help="training sizes (default 10^3 .. 10^6)")
    parser.add_argument("--data-dir", type=Path, default=DATA, help="folder of the .POMDP files")
    parser.add_argument("--domains", nargs="*", default=list(DOMAINS), help="subset of the six")
    parser.add_argument("--learners", nargs="*", default=list(LEARNERS), choices=LEARNERS, help="subset of the four")
    args = parser.parse_args(argv)
    sizes = args.sizes or ([10**3, 10**4] if args.quick else [10**3, 10**4, 10**5, 10**6])
    header = "| system | learner | " + " | ".join(f"10^{int(np.log10(s))}" for s in sizes) + " |"
    lines = [header, "|" + "---|" * (len(sizes) + 2)]
    for name in args.domains:
        rows = domain_rows(name, sizes, args.data_dir, args.learners)
        for learner in args.learners:
            lines.append(f"| {name} | {learner} | " + " | ".join(f"{v:.2e}" for v in rows[learner]) + " |")
        print("\n".join(lines[-len(args.learners):]), file=sys.stderr, flush=True)
    print(f"MSE of Pr(o | h, a) vs the exact model on a separate {TEST_STEPS}-step sequence "
          "(mean over steps and observations), uniform random policy; columns: training steps.\n")
    print("\n".join(lines))
    if CHOICES:
        print("\nSpectral model selection (from the training data) beside the true linear dimension:\n")
        print("| system | steps | linear dimension | chosen rank | test length | history length | observation window |")
        print("|---|---|---|---|---|---|---|")
        print("\n".join(CHOICES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
