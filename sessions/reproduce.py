"""Paper section III reproduced on simulated human-human pairs (``shadowpsr reproduce``).

For each of six simulated pairs (Fig. 2 model, parameters varying per pair, ~1000 steps):
the gradient PSR with all tests of length <= k as its initial core set learns online
(III-C: uniform start, rate 10 / (100 + t), probabilities in [1e-4, 1]); at the half-way
point discovery (II-B, rank-revealing QR) reduces the core set and learning continues.
Its one-step 0/1 error (1 when Pr(o_t) <= 0.5) is compared step by step with the naive
predictor ("the next observation equals the last one") and with the Bayes-optimal filter of
the generating model (the floor). A second PSR that never runs discovery measures the
effect of discovery on the second half. Repeated for k = 2, 3, 4.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import binomtest

from psr.gradient import GradientPSR
from psr.naive import NaivePredictor
from psr.tests import format_test
from sessions.exceptions import SessionError
from sessions.pair_model import PairParameters
from sessions.participants import BehaviourStream, HumanHumanPair, load_behaviour_csv

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ReproduceConfig:
    """What to run; the defaults are the paper's."""

    seed: int = 0
    n_pairs: int = 6
    n_steps: int = 1000
    max_lengths: tuple[int, ...] = (2, 3, 4)
    discover_at: float = 0.5  # fraction of the sequence
    discovery_method: str = "qr"
    csv_paths: tuple[str, ...] = ()  # recorded streams (x,y per step) instead of simulated pairs
    misread: float = 0.0  # per player and step, the recogniser reports another behaviour (sessions.pair_noise)

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 2**63:
            raise SessionError(f"seed must be a whole number from 0 to 2**63 - 1, got {self.seed}")
        if self.n_pairs < 1:
            raise SessionError(f"n_pairs must be at least 1, got {self.n_pairs}")
        if self.n_steps < 20:
            raise SessionError(f"n_steps must be at least 20, got {self.n_steps}")
        if not self.max_lengths or any(k < 1 or k > 4 for k in self.max_lengths):  # 5: 1364 tests, too slow online
            raise SessionError(f"max_lengths must be in 1..4, got {self.max_lengths}")
        if not 0.0 <= self.misread < 2.0 / 3.0:
            raise SessionError(f"misread must be in [0, 2/3), got {self.misread}")
        if not 0.0 < self.discover_at < 1.0:
            raise SessionError(f"discover_at must be in (0, 1), got {self.discover_at}")


@dataclass
class PairRun:
    """One pair at one maximum test length: per-step errors of every predictor."""

    pair_index: int
    pair_seed: int | None  # None for a recorded stream
    parameters: PairParameters | None  # the generating model; None for a recorded stream
    max_length: int
    discovery_step: int
    psr_errors: np.ndarray  # (T,) 0/1, with discovery at discovery_step
    no_discovery_errors: np.ndarray  # (T,) 0/1, the same learner never reduced
    naive_errors: np.ndarray  # (T,) 0/1
    bayes_errors: np.ndarray | None  # (T,) 0/1, the generating model's Bayes filter (None: unknown model)
    psr_log_loss: np.ndarray  # (T,) -ln Pr(o_t) under the PSR (with discovery)
    bayes_log_loss: np.ndarray | None  # (T,) -ln Pr(o_t) under the Bayes filter
    n_initial_tests: int
    kept_tests: list[str]
    learn_seconds: float

    source: str = ""

    def second_half(self, errors: np.ndarray | None) -> float:
        """Mean over the steps from discovery on (NaN when there is no such series)."""
        return float("nan") if errors is None else float(errors[self.discovery_step :].mean())

    @property
    def discovery_p_value(self) -> float:
        """Exact McNemar test on the second half: with vs without discovery."""
        with_d = self.psr_errors[self.discovery_step :]
        without = self.no_discovery_errors[self.discovery_step :]
        worse, better = int(np.sum((with_d == 1) & (without == 0))), int(np.sum((with_d == 0) & (without == 1)))
        if worse + better == 0:
            return 1.0
        return float(binomtest(worse, worse + better, 0.5).pvalue)


@dataclass
class ReproduceResult:
    """Everything the report shows."""

    config: ReproduceConfig
    runs: dict[int, list[PairRun]] = field(default_factory=dict)  # max_length -> one run per pair
    streams: list[BehaviourStream] = field(default_factory=list)
    seconds: float = 0.0

    def kept_in_all(self, max_length: int, allow_missing: int = 0) -> list[str]:
        """Tests kept in all pairs (or all but ``allow_missing``), in enumeration order."""
        runs = self.runs[max_length]
        counts: dict[str, int] = {}
        for run in runs:
            for name in run.kept_tests:
                counts[name] = counts.get(name, 0) + 1
        order = {name: i for run in runs for i, name in enumerate(run.kept_tests)}
        return sorted((n for n, c in counts.items() if c >= len(runs) - allow_missing), key=lambda n: (len(n), order[n]))


def _errors_of(learner, actions: np.ndarray, observations: np.ndarray, discover_step: int | None, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Online 0/1 errors (T,) and log-losses -ln Pr(o_t) (T,) of ``learner``; discovery before
    step ``discover_step``."""
    errors = np.zeros(actions.size, dtype=np.int8)
    losses = np.zeros(actions.size)
    for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())):
        if discover_step is not None and t == discover_step:
            learner.discover(method)
        probability = float(learner.predict(a)[o])
        errors[t] = probability <= 0.5
        losses[t] = -np.log(max(probability, 1e-12))
        learner.update(a, o)
    return errors, losses


def run_pair(
    pair: HumanHumanPair | None,
    stream: BehaviourStream,
    pair_index: int,
    max_length: int,
    discover_at: float = 0.5,
    method: str = "qr",
) -> PairRun:
    """The III-C protocol on one stream for one initial test length (``pair`` None: a recorded
    stream, no generating model and so no floor)."""
    actions, observations = stream.actions, stream.observations
    if actions.size < 20:
        raise SessionError(f"{stream.source}: {actions.size} steps; need at least 20")
    discovery_step = int(round(discover_at * actions.size))
    started = time.perf_counter()
    learner = GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
    n_initial = len(learner.core_tests_)
    psr_errors, psr_losses = _errors_of(learner, actions, observations, discovery_step, method)
    kept = [format_test(q) for q in learner.core_tests_]
    learn_seconds = time.perf_counter() - started
    control = GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
    no_discovery_errors, _ = _errors_of(control, actions, observations, None, method)
    naive_errors, _ = _errors_of(NaivePredictor(n_actions=2, n_observations=2), actions, observations, None, method)
    bayes_errors = bayes_losses = None
    if pair is not None:
        bayes_errors, bayes_losses = _errors_of(pair.bayes_predictor(), actions, observations, None, method)
    return PairRun(
        pair_index=pair_index,
        pair_seed=None if pair is None else pair.seed,
        parameters=None if pair is None else pair.parameters,
        max_length=max_length,
        discovery_step=discovery_step,
        psr_errors=psr_errors,
        no_discovery_errors=no_discovery_errors,
        naive_errors=naive_errors,
        bayes_errors=bayes_errors,
        psr_log_loss=psr_losses,
        bayes_log_loss=bayes_losses,
        n_initial_tests=n_initial,
        kept_tests=kept,
        learn_seconds=learn_seconds,
        source=stream.source,
    )


def simulated_pairs(seed: int, n_pairs: int, misread: float = 0.0) -> list[HumanHumanPair]:
    """The pairs of one reproduce run: pair i has seed 1000 * seed + i (reproducible, distinct)."""
    return [HumanHumanPair(seed=1000 * int(seed) + i, misread=misread) for i in range(n_pairs)]


def run_reproduce(config: ReproduceConfig, progress: Progress | None = None) -> ReproduceResult:
    """Every pair at every maximum test length; ``progress`` gets one line per run."""
    say = progress or (lambda message: None)
    started = time.perf_counter()
    if config.csv_paths:
        pairs: list[HumanHumanPair | None] = [None] * len(config.csv_paths)
        streams = [load_behaviour_csv(path) for path in config.csv_paths]
    else:
        pairs = list(simulated_pairs(config.seed, config.n_pairs, config.misread))
        streams = [pair.generate(config.n_steps) for pair in pairs if pair is not None]
    result = ReproduceResult(config=config, streams=streams)
    total, done = len(config.max_lengths) * len(pairs), 0
    for max_length in config.max_lengths:
        result.runs[max_length] = []
        for index, (pair, stream) in enumerate(zip(pairs, result.streams)):
            run = run_pair(pair, stream, index + 1, max_length, config.discover_at, config.discovery_method)
            result.runs[max_length].append(run)
            done += 1
            say(
                f"[{done}/{total}] length <= {max_length}, pair {index + 1}: PSR {run.second_half(run.psr_errors):.3f} "
                f"naive {run.second_half(run.naive_errors):.3f} floor {run.second_half(run.bayes_errors):.3f} "
                f"kept {len(run.kept_tests)}/{run.n_initial_tests} ({run.learn_seconds:.2f} s)"
            )
    result.seconds = time.perf_counter() - started
    return result


def summary_rows(result: ReproduceResult, max_length: int) -> list[dict[str, float]]:
    """One row per pair for the report table (and for tests)."""
    rows = []
    for run in result.runs[max_length]:
        rows.append(
            {
                "pair": run.pair_index,
                "psr": run.second_half(run.psr_errors),
                "psr_without_discovery": run.second_half(run.no_discovery_errors),
                "naive": run.second_half(run.naive_errors),
                "floor": run.second_half(run.bayes_errors),
                "psr_first_half": float(run.psr_errors[: run.discovery_step].mean()),
                "psr_log_loss": run.second_half(run.psr_log_loss),
                "floor_log_loss": run.second_half(run.bayes_log_loss),
                "kept": len(run.kept_tests),
                "initial": run.n_initial_tests,
                "discovery_p": run.discovery_p_value,
            }
        )
    return rows


def running_average(errors: Sequence[int] | np.ndarray) -> np.ndarray:
    """Cumulative mean error up to each step (the Fig. 3 curves).  # (T,)"""
    values = np.asarray(errors, dtype=float)
    return np.cumsum(values) / np.arange(1, values.size + 1)
