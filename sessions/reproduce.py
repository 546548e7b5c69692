"""Paper section III reproduced on simulated human-human pairs (``shadowpsr reproduce``).

Six simulated pairs (by default pairs *with memory*, sessions.pair_memory; ``model="fig2"``
for the paper's two-state model), ~1000 steps each. Every predictor runs strictly online
(III-C) and its one-step 0/1 error (1 when Pr(o_t) <= 0.5) is measured on the second half:

- the PSR: by default :class:`psr.suffix.SuffixHistoryPSR`, which chooses its core tests and
  the suffix length it needs from the data; ``learner="gradient"`` (or ``paper_exact``) the
  paper's gradient PSR with all tests of length <= k, discovery half-way (II-B, QR);
- the paper's PSR (gradient, length <= 2, discovery half-way) as a reference column;
- the naive predictor ("the next observation equals the last one", III-C);
- order-1 and order-2 Markov predictors fitted online (psr.markov: the last one or two pairs);
- the floor: the exact Bayes filter of the generating model.

``learner="shuffled"`` feeds the default PSR the pair's actions in shuffled order: a broken
learner, run through the same report so that the report can be seen to fail.
``paper_exact`` runs the paper as written (docs/paper-departures.md): the gradient PSR, its
Pr(o_t) read unnormalised from the clipped linear prediction p^T m_ao.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import binomtest

from psr.evaluation import LOG_FLOOR, online_predictions
from psr.gradient import GradientPSR
from psr.markov import MarkovPredictor
from psr.naive import NaivePredictor
from psr.suffix import SuffixHistoryPSR
from psr.sequences import format_test
from sessions.exceptions import SessionError
from sessions.participants import BehaviourStream, HumanHumanPair, MemoryHumanPair, load_behaviour_csv

Progress = Callable[[str], None]
MODELS = ("memory", "fig2")
LEARNERS = ("suffix", "gradient", "shuffled")
PREDICTORS = ("psr", "paper_psr", "naive", "order1", "order2", "floor")
CLEARLY_ABOVE = 0.02  # order-1 "clearly above the floor": at least this much and McNemar p < 0.05
NEAR_FLOOR = 0.03  # the goal: the PSR within this of the floor


@dataclass(frozen=True)
class ReproduceConfig:
    """What to run. Defaults: pairs with memory and the data-driven PSR; ``paper_exact``: the paper's learner."""

    seed: int = 0
    n_pairs: int = 6
    n_steps: int | None = None  # None: 2000 for pairs with memory, 1000 (the paper's) otherwise
    model: str = "memory"
    learner: str = "suffix"
    max_lengths: tuple[int, ...] = (2,)  # longest initial test of the gradient PSR (one table each)
    discover_at: float = 0.5  # fraction of the sequence (gradient PSR)
    discovery_method: str = "qr"
    csv_paths: tuple[str, ...] = ()  # recorded streams (x,y per step) instead of simulated pairs
    misread: float = 0.0  # Fig. 2 pairs: per player and step, the recogniser reports another behaviour
    paper_exact: bool = False
    window: int = 100  # [steps] moving-error window of the figure

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 2**63:
            raise SessionError(f"seed must be a whole number from 0 to 2**63 - 1, got {self.seed}")
        if self.n_pairs < 1:
            raise SessionError(f"n_pairs must be at least 1, got {self.n_pairs}")
        if self.n_steps is not None and self.n_steps < 20:
            raise SessionError(f"n_steps must be at least 20, got {self.n_steps}")
        if not self.max_lengths or any(k < 1 or k > 4 for k in self.max_lengths):  # 5: 1364 tests, too slow online
            raise SessionError(f"max_lengths must be in 1..4, got {self.max_lengths}")
        if self.model not in MODELS:
            raise SessionError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.learner not in LEARNERS:
            raise SessionError(f"learner must be one of {', '.join(LEARNERS)}, got {self.learner!r}")
        if self.paper_exact and self.learner not in ("suffix", "gradient"):
            raise SessionError(f"paper_exact runs the paper's gradient PSR; it cannot be combined with learner {self.learner!r}")
        if not 0.0 <= self.misread < 2.0 / 3.0:
            raise SessionError(f"misread must be in [0, 2/3), got {self.misread}")
        if self.misread and self.model != "fig2":
            raise SessionError("misread applies to Fig. 2 pairs (model 'fig2'); pairs with memory draw their own recogniser errors")
        if not 0.0 < self.discover_at < 1.0:
            raise SessionError(f"discover_at must be in (0, 1), got {self.discover_at}")
        if self.window < 1:
            raise SessionError(f"window must be at least 1 step, got {self.window}")

    @property
    def steps(self) -> int:
        """Steps per pair: as given, else 2000 for pairs with memory (more to learn; measured in
        docs/paper-departures.md) and the paper's 1000 for Fig. 2 pairs and ``paper_exact``."""
        if self.n_steps is not None:
            return self.n_steps
        return 2000 if self.model == "memory" and not self.paper_exact else 1000

    @property
    def psr_learner(self) -> str:
        """The learner of the PSR column: the gradient PSR under ``paper_exact``."""
        return "gradient" if self.paper_exact else self.learner


@dataclass
class PairRun:
    """One pair at one maximum test length: per-step errors of every predictor."""

    pair_index: int
    pair_seed: int | None  # None for a recorded stream
    parameters: Any  # the generating model's parameters; None for a recorded stream
    max_length: int
    discovery_step: int  # the second half starts here (the gradient PSR's discovery)
    errors: dict[str, np.ndarray]  # predictor -> (T,) 0/1; "floor" missing without a model
    psr_log_loss: np.ndarray  # (T,) -ln Pr(o_t) under the PSR
    bayes_log_loss: np.ndarray | None  # (T,) -ln Pr(o_t) under the Bayes filter
    n_initial_tests: int
    kept_tests: list[str]
    linear_dimension: int | None
    learn_seconds: float
    no_discovery_errors: np.ndarray | None = None  # (T,) the gradient PSR never reduced
    source: str = ""
    notes: dict[str, object] = field(default_factory=dict)

    @property
    def psr_errors(self) -> np.ndarray:
        return self.errors["psr"]

    @property
    def naive_errors(self) -> np.ndarray:
        return self.errors["naive"]

    @property
    def bayes_errors(self) -> np.ndarray | None:
        return self.errors.get("floor")

    def second_half(self, errors: np.ndarray | None) -> float:
        """Mean over the steps from the half-way point on (NaN when there is no such series)."""
        return float("nan") if errors is None else float(errors[self.discovery_step :].mean())

    def mcnemar(self, first: str, second: str) -> float:
        """Exact McNemar p-value of two predictors' second-half errors (1 when they never differ)."""
        if first not in self.errors or second not in self.errors:
            return float("nan")
        return mcnemar_p(self.errors[first][self.discovery_step :], self.errors[second][self.discovery_step :])

    @property
    def discovery_p_value(self) -> float:
        """Exact McNemar test on the second half: with vs without discovery (gradient PSR)."""
        if self.no_discovery_errors is None:
            return float("nan")
        return mcnemar_p(self.psr_errors[self.discovery_step :], self.no_discovery_errors[self.discovery_step :])


def mcnemar_p(first: np.ndarray, second: np.ndarray) -> float:
    """Exact (binomial) McNemar test of paired 0/1 errors."""
    worse, better = int(np.sum((first == 1) & (second == 0))), int(np.sum((first == 0) & (second == 1)))
    return 1.0 if worse + better == 0 else float(binomtest(worse, worse + better, 0.5).pvalue)


@dataclass
class ReproduceResult:
    """Everything the report shows."""

    config: ReproduceConfig
    runs: dict[int, list[PairRun]] = field(default_factory=dict)  # max_length -> one run per pair
    streams: list[BehaviourStream] = field(default_factory=list)
    seconds: float = 0.0

    def kept_in_all(self, max_length: int, allow_missing: int = 0) -> list[str]:
        """Tests kept in all pairs (or all but ``allow_missing``), shortest first."""
        runs = self.runs[max_length]
        counts: dict[str, int] = {}
        for run in runs:
            for name in run.kept_tests:
                counts[name] = counts.get(name, 0) + 1
        order = {name: i for run in runs for i, name in enumerate(run.kept_tests)}
        return sorted((n for n, c in counts.items() if c >= len(runs) - allow_missing), key=lambda n: (len(n), order[n]))


# ----------------------------------------------------------------------------- learners
class ShuffledActions:
    """A broken learner: ``learner`` sees the pair's actions in a shuffled order (same
    observations), so whatever it learns about responses to actions is wrong."""

    def __init__(self, learner: Any, actions: np.ndarray, seed: int) -> None:
        self.learner = learner
        self.n_observations = learner.n_observations
        self._actions = np.random.default_rng([seed, 41]).permutation(np.asarray(actions)).tolist()
        self._t = 0

    def predict(self, action: int) -> np.ndarray:
        return self.learner.predict(self._actions[self._t])

    def update(self, action: int, observation: int) -> None:
        self.learner.update(self._actions[self._t], observation)
        self._t += 1

    @property
    def core_tests_(self) -> list:
        return self.learner.core_tests_


class UnnormalisedGradient:
    """The paper's Pr(o_t): the clipped linear prediction p^T m_ao of the gradient PSR, not
    renormalised over o (paper-exact; ``GradientPSR.predict`` renormalises)."""

    def __init__(self, learner: GradientPSR) -> None:
        self.learner = learner
        self.n_observations = learner.n_observations

    def predict(self, action: int) -> np.ndarray:
        return np.array([self.learner.predict_test(((action, o),)) for o in range(self.n_observations)])

    def update(self, action: int, observation: int) -> None:
        self.learner.update(action, observation)

    def discover(self, method: str) -> object:
        return self.learner.discover(method)

    @property
    def core_tests_(self) -> list:
        return self.learner.core_tests_


def default_psr() -> SuffixHistoryPSR:
    """The reproduction's PSR: tests of length <= 2 as candidates, suffixes chosen from the data."""
    return SuffixHistoryPSR(n_actions=2, n_observations=2)


def _errors_of(learner: Any, actions: np.ndarray, observations: np.ndarray, discover_step: int | None = None,
               method: str = "qr") -> tuple[np.ndarray, np.ndarray]:
    """Online 0/1 errors (T,) and log-losses -ln Pr(o_t) (T,) of ``learner``; discovery before
    step ``discover_step``."""
    def before(t: int) -> None:
        if t == discover_step:
            learner.discover(method)

    predictions = online_predictions(learner, actions, observations, before=before)  # (T, 2)
    observed = predictions[np.arange(actions.size), observations]  # (T,) Pr(o_t)
    errors = (observed <= 0.5).astype(np.int8)  # III-C: an error when Pr(o_t) <= 0.5
    losses = -np.log(np.maximum(observed, LOG_FLOOR))
    return errors, losses


def run_pair(
    pair: HumanHumanPair | MemoryHumanPair | None,
    stream: BehaviourStream,
    pair_index: int,
    max_length: int,
    config: ReproduceConfig,
) -> PairRun:
    """The III-C protocol on one stream (``pair`` None: a recorded stream, no generating model
    and so no floor)."""
    actions, observations = stream.actions, stream.observations
    if actions.size < 20:
        raise SessionError(f"{stream.source}: {actions.size} steps; need at least 20")
    half = int(round(config.discover_at * actions.size))
    seed = pair.seed if pair is not None else pair_index
    errors: dict[str, np.ndarray] = {}
    started = time.perf_counter()
    learner_name = config.psr_learner
    no_discovery = None
    if learner_name == "gradient":
        gradient = GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
        learner: Any = UnnormalisedGradient(gradient) if config.paper_exact else gradient
        n_initial = len(gradient.core_tests_)
        errors["psr"], psr_losses = _errors_of(learner, actions, observations, half, config.discovery_method)
        control: Any = GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
        no_discovery, _ = _errors_of(UnnormalisedGradient(control) if config.paper_exact else control, actions, observations)
    else:
        learner = default_psr()
        n_initial = len(learner.candidate_tests)
        if learner_name == "shuffled":
            learner = ShuffledActions(learner, actions, seed)
        errors["psr"], psr_losses = _errors_of(learner, actions, observations)
    kept = [format_test(q) for q in learner.core_tests_]
    learn_seconds = time.perf_counter() - started
    notes: dict[str, object] = {}
    if learner_name != "gradient":
        inner = learner.learner if isinstance(learner, ShuffledActions) else learner
        notes = {"history_length": inner.chosen_history_length_, "histories": inner.n_histories_}
        paper = GradientPSR(n_actions=2, n_observations=2, max_length=2)
        errors["paper_psr"], _ = _errors_of(paper, actions, observations, half, config.discovery_method)
    errors["naive"], _ = _errors_of(NaivePredictor(n_actions=2, n_observations=2), actions, observations)
    errors["order1"], _ = _errors_of(MarkovPredictor(order=1), actions, observations)
    errors["order2"], _ = _errors_of(MarkovPredictor(order=2), actions, observations)
    bayes_losses = None
    dimension = None
    if pair is not None:
        errors["floor"], bayes_losses = _errors_of(pair.bayes_predictor(), actions, observations)
        if isinstance(pair, MemoryHumanPair):
            dimension = pair.linear_dimension()
        elif not pair.misread:
            from psr.exact import linear_dimension

            dimension = linear_dimension(pair.parameters.to_pomdp()).rank
    return PairRun(
        pair_index=pair_index,
        pair_seed=None if pair is None else pair.seed,
        parameters=None if pair is None else pair.parameters,
        max_length=max_length,
        discovery_step=half,
        errors=errors,
        psr_log_loss=psr_losses,
        bayes_log_loss=bayes_losses,
        n_initial_tests=n_initial,
        kept_tests=kept,
        linear_dimension=dimension,
        learn_seconds=learn_seconds,
        no_discovery_errors=no_discovery,
        source=stream.source,
        notes=notes,
    )


def simulated_pairs(seed: int, n_pairs: int, model: str = "memory", misread: float = 0.0) -> list[HumanHumanPair | MemoryHumanPair]:
    """The pairs of one reproduce run: pair i has seed 1000 * seed + i (reproducible, distinct)."""
    if model == "memory":
        return [MemoryHumanPair(seed=1000 * int(seed) + i) for i in range(n_pairs)]
    return [HumanHumanPair(seed=1000 * int(seed) + i, misread=misread) for i in range(n_pairs)]


def run_reproduce(config: ReproduceConfig, progress: Progress | None = None) -> ReproduceResult:
    """Every pair at every maximum test length; ``progress`` gets one line per run."""
    say = progress or (lambda message: None)
    started = time.perf_counter()
    if config.csv_paths:
        pairs: list[HumanHumanPair | MemoryHumanPair | None] = [None] * len(config.csv_paths)
        streams = [load_behaviour_csv(path) for path in config.csv_paths]
    else:
        pairs = list(simulated_pairs(config.seed, config.n_pairs, config.model, config.misread))
        streams = [pair.generate(config.steps) for pair in pairs if pair is not None]
    result = ReproduceResult(config=config, streams=streams)
    lengths = config.max_lengths if config.psr_learner == "gradient" else (2,)
    total, done = len(lengths) * len(pairs), 0
    for max_length in lengths:
        result.runs[max_length] = []
        for index, (pair, stream) in enumerate(zip(pairs, result.streams)):
            run = run_pair(pair, stream, index + 1, max_length, config)
            result.runs[max_length].append(run)
            done += 1
            say(
                f"[{done}/{total}] length <= {max_length}, pair {index + 1}: PSR {run.second_half(run.psr_errors):.3f} "
                f"naive {run.second_half(run.naive_errors):.3f} order-1 {run.second_half(run.errors['order1']):.3f} "
                f"floor {run.second_half(run.bayes_errors):.3f} kept {len(run.kept_tests)}/{run.n_initial_tests} "
                f"({run.learn_seconds:.2f} s)"
            )
    result.seconds = time.perf_counter() - started
    return result


def summary_rows(result: ReproduceResult, max_length: int) -> list[dict[str, Any]]:
    """One row per pair for the report table (and for tests): second-half errors and verdicts."""
    rows = []
    for run in result.runs[max_length]:
        row: dict[str, Any] = {name: run.second_half(run.errors.get(name)) for name in PREDICTORS}
        floor = row["floor"]
        row.update(
            pair=run.pair_index,
            psr_without_discovery=run.second_half(run.no_discovery_errors),
            psr_first_half=float(run.psr_errors[: run.discovery_step].mean()),
            psr_log_loss=run.second_half(run.psr_log_loss),
            floor_log_loss=run.second_half(run.bayes_log_loss),
            kept=len(run.kept_tests),
            initial=run.n_initial_tests,
            linear_dimension=run.linear_dimension,
            discovery_p=run.discovery_p_value,
            order1_vs_floor_p=run.mcnemar("order1", "floor"),
            psr_vs_order1_p=run.mcnemar("psr", "order1"),
        )
        row["below_naive"] = bool(row["psr"] < row["naive"])
        row["below_order1"] = bool(row["psr"] < row["order1"])
        row["near_floor"] = bool(row["psr"] - floor <= NEAR_FLOOR)  # NaN floors never count
        row["order1_clearly_above"] = bool(row["order1"] - floor >= CLEARLY_ABOVE and row["order1_vs_floor_p"] < 0.05)
        rows.append(row)
    return rows


def running_average(errors: Sequence[int] | np.ndarray) -> np.ndarray:
    """Cumulative mean error up to each step (the Fig. 3 curves).  # (T,)"""
    values = np.asarray(errors, dtype=float)
    return np.cumsum(values) / np.arange(1, values.size + 1)


def moving_average(errors: Sequence[int] | np.ndarray, window: int) -> np.ndarray:
    """Mean error over the last ``window`` steps (fewer at the start).  # (T,)"""
    values = np.asarray(errors, dtype=float)
    sums = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, values.size + 1)
    starts = np.maximum(0, ends - window)
    return (sums[ends] - sums[starts]) / (ends - starts)
