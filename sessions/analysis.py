"""Pure computations over stored study data: Table I (IV-B), Table II (IV-C), match rates
(hypothesis 1 of IV-B), Fig. 3-style online errors, and counterfactual re-runs of a learner
over a recorded a/o stream. No I/O here; sessions.report writes the results.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from psr.evaluation import online_predictions
from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.learner import OnlineLearner
from psr.table2 import ExtensionRow, Table2Inputs, extension_table, most_likely_overall, phase_verdict
from sessions.exceptions import SessionError
from sessions.records import StepRecord

GROUPS = ("real", "simulated")
LEARNERS = ("gradient", "spectral", "naive")


# ---- Table I ------------------------------------------------------------------------------

@dataclass(frozen=True)
class RatingStats:
    """Mean, sample variance (n - 1) and standard deviation of one rating; the variance and
    standard deviation are NaN for fewer than two answers (undefined, not 0).

    Sample variance is what the paper's Table I reports: phase 2's figures are reproduced
    exactly by seven whole-number ratings (Q1: mean 4.43, variance 3.29, sd 1.81, e.g.
    1, 3, 5, 5, 5, 6, 6; Q2: 3.86, 3.48, 1.86, e.g. 1, 2, 3, 5, 5, 5, 6), which the
    population variance (n) cannot give."""

    n: int
    mean: float
    variance: float
    std: float


def rating_stats(values: Sequence[int]) -> RatingStats:
    """Table I statistics of one question's answers (see :class:`RatingStats`)."""
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return RatingStats(0, float("nan"), float("nan"), float("nan"))
    variance = float(array.var(ddof=1)) if array.size > 1 else float("nan")
    return RatingStats(int(array.size), float(array.mean()), variance, float(np.sqrt(variance)))


def table1(surveys: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, RatingStats]]]:
    """Paper Table I: group ("real" / "simulated") -> phase -> "q1" / "q2" -> statistics.

    ``surveys`` are rows with keys phase, q1, q2, simulated (sessions.storage.Store.surveys).
    Phases are grouped by name (imitate / non-imitate), so counterbalanced orders pool correctly.
    """
    table: dict[str, dict[str, dict[str, RatingStats]]] = {}
    for group in GROUPS:
        rows = [r for r in surveys if bool(r["simulated"]) == (group == "simulated")]
        phases = sorted({r["phase"] for r in rows}, key=_phase_order)
        table[group] = {
            phase: {q: rating_stats([r[q] for r in rows if r["phase"] == phase]) for q in ("q1", "q2")} for phase in phases
        }
    return table


def _phase_order(name: str) -> tuple[int, str]:
    return ({"imitate": 0, "non-imitate": 1}.get(name, 2), name)


# ---- hypothesis 1: does the robot act by the person's intent? -------------------------------

def match_rate(steps: Sequence[StepRecord]) -> float:
    """Fraction of steps on which the robot did what the person did (X_t = Y_t, i.e. O_t = 0)."""
    return float(np.mean([s.observation == 0 for s in steps])) if steps else float("nan")


def copy_rate(steps: Sequence[StepRecord]) -> float:
    """Fraction of steps on which the robot copied the person's previous behaviour (A_t = 0)."""
    return float(np.mean([s.action == 0 for s in steps])) if steps else float("nan")


# ---- Fig. 3 style errors --------------------------------------------------------------------

def recorded_errors(steps: Sequence[StepRecord]) -> np.ndarray:
    """The online PSR's 0/1 prediction error per step as it ran (III-C).  # (n_steps,)"""
    return np.array([s.prediction_error for s in steps], dtype=float)


def naive_errors(steps: Sequence[StepRecord]) -> np.ndarray:
    """The naive predictor's error per step: it predicts O_t = O_{t-1} (counted wrong at t = 0)."""
    return np.array([float(s.naive_observation is None or s.naive_observation != s.observation) for s in steps])


def running_average(errors: np.ndarray) -> np.ndarray:
    """Cumulative mean error per time-step, as plotted in Fig. 3.  # (n_steps,)"""
    return np.cumsum(errors) / np.arange(1, errors.size + 1) if errors.size else errors


def second_half(errors: np.ndarray) -> float:
    return float(errors[errors.size // 2:].mean()) if errors.size else float("nan")


# ---- counterfactual re-runs -----------------------------------------------------------------

def make_learner(name: str, max_length: int = 2) -> OnlineLearner:
    """A fresh online learner by name (psr's OnlineLearner interface)."""
    if name == "gradient":
        return GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
    if name == "naive":
        from psr.naive import NaivePredictor

        return NaivePredictor(n_actions=2, n_observations=2)
    if name == "spectral":
        from psr.spectral import SpectralPSR

        return SpectralPSR(n_actions=2, n_observations=2, test_length=max_length, history_length=max_length)
    raise SessionError(f"unknown learner {name!r}; use one of {', '.join(LEARNERS)}")


def online_errors(learner: OnlineLearner, pairs: Sequence[tuple[int, int]], discover_step: int | None = None) -> np.ndarray:
    """0/1 errors of ``learner`` run online over (a, o) pairs; discovery before ``discover_step``."""
    actions = np.array([a for a, _ in pairs], dtype=np.int64)  # (T,)
    observations = np.array([o for _, o in pairs], dtype=np.int64)  # (T,)

    def before(t: int) -> None:
        if t == discover_step and isinstance(learner, GradientPSR):
            try:
                learner.discover("qr")
            except PSRError:  # too little or too uniform data to find core tests: keep them all
                pass

    predictions = online_predictions(learner, actions, observations, before=before)  # (T, 2)
    return (predictions[np.arange(len(pairs)), observations] <= 0.5).astype(float)


@dataclass(frozen=True)
class Reanalysis:
    """One phase re-run with another learner; errors are second-half means (after discovery)."""

    phase: str
    n_steps: int
    recorded_error: float
    rerun_error: float
    naive_error: float
    recorded: np.ndarray  # (n_steps,) 0/1
    rerun: np.ndarray  # (n_steps,) 0/1
    naive: np.ndarray  # (n_steps,) 0/1


def phases_of(steps: Sequence[StepRecord]) -> dict[str, list[StepRecord]]:
    """Steps grouped by phase, phases in the order they were run."""
    grouped: dict[str, list[StepRecord]] = {}
    for step in steps:
        grouped.setdefault(step.phase, []).append(step)
    return grouped


def reanalyze(steps: Sequence[StepRecord], learner: str = "gradient", max_length: int = 2,
              discovery_at: float = 0.5) -> list[Reanalysis]:
    """Run ``learner`` over each phase's recorded (A_t, O_t), as if it had been the robot's model."""
    results = []
    for phase, phase_steps in phases_of(steps).items():
        pairs = [(s.action, s.observation) for s in phase_steps]
        discover = int(discovery_at * len(pairs)) if discovery_at > 0 and len(pairs) > 20 else None
        rerun = online_errors(make_learner(learner, max_length), pairs, discover)
        recorded, naive = recorded_errors(phase_steps), naive_errors(phase_steps)
        results.append(Reanalysis(phase, len(pairs), second_half(recorded), second_half(rerun), second_half(naive),
                                  recorded, rerun, naive))
    return results


# ---- Table II -------------------------------------------------------------------------------

@dataclass(frozen=True)
class PhaseTable2:
    """Table II of one phase (psr.table2 rules): its rows, the bold row, the verdict and where
    the learner came from ("final learner": the robot's own; "refit": a counterfactual re-run)."""

    phase: str
    rows: list[ExtensionRow]
    best: ExtensionRow | None
    verdict: str
    source: str


def refit_learner(pairs: Sequence[tuple[int, int]], max_length: int = 2, discovery_at: float = 0.5) -> Any:
    """The paper's learner re-run over a phase's (A_t, O_t) with discovery at ``discovery_at``
    (a counterfactual: not the robot's own learner, which saw the steps as they were chosen)."""
    learner = make_learner("gradient", max_length)
    discover = int(discovery_at * len(pairs)) if discovery_at > 0 and len(pairs) > 20 else None
    online_errors(learner, pairs, discover)
    return learner


def phase_table2(phase: str, pairs: Sequence[tuple[int, int]], final: Table2Inputs | None = None,
                 max_length: int = 2, discovery_at: float = 0.5) -> PhaseTable2:
    """Table II of a phase from the robot's final learner's stored inputs (``final``, psr.table2.
    table2_inputs of the learner at the end of the phase) or, without them, from a refit."""
    if final is not None:
        rows, source = extension_table(final, pairs), "final learner"
    else:
        rows, source = extension_table(refit_learner(pairs, max_length, discovery_at), pairs), "refit"
    return PhaseTable2(phase, rows, most_likely_overall(rows), phase_verdict(phase, rows), source)


def reanalysis_tables(steps: Sequence[StepRecord], max_length: int = 2, discovery_at: float = 0.5) -> list[PhaseTable2]:
    """Table II of the paper's learner re-run over each phase's stored steps (the counterfactual
    of ``shadowpsr reanalyze``; the robot's own table comes from its final learner)."""
    return [phase_table2(phase, [(s.action, s.observation) for s in phase_steps], None, max_length, discovery_at)
            for phase, phase_steps in phases_of(steps).items()]
