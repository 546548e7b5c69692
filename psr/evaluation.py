"""Online evaluation of any :class:`OnlineLearner` on an action-observation sequence (III-C).

Strictly sequential: at each step the learner gives Pr(o | h, a_t) for every o, then sees
(a_t, o_t) and learns (or, when frozen, only advances its state). Measures:

- one-step 0/1 error: an error when the probability given to the observed o_t is <= 0.5
  (paper III-C, "prediction error is 1 if Pr(o_t) <= 0.5");
- mean log-loss: mean of -ln max(Pr(o_t), LOG_FLOOR) (natural log, nats per step);
- the naive predictor's 0/1 error on the same data (III-C: the next observation equals the
  last one; the first step counts as an error, it has no last observation);
- with ground-truth probabilities (``truth``, e.g. :func:`psr.exact.belief_predictions`):
  the mean squared error of Pr(o | h, a_t) over steps *and* observations,
  mean_t mean_o (p_hat(o) - p(o))^2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner

LOG_FLOOR = 1e-12
"""Probabilities below this count as this in the log-loss (keeps it finite)."""


@dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate_online` measured; ``predictions`` is (N, O)."""

    steps: int
    error_rate: float
    log_loss: float
    naive_error_rate: float
    mse: float | None
    predictions: np.ndarray

    def as_dict(self) -> dict[str, float | int | None]:
        return {"steps": self.steps, "error_rate": self.error_rate, "log_loss": self.log_loss,
                "naive_error_rate": self.naive_error_rate, "mse": self.mse}


def naive_error_rate(observations: np.ndarray) -> float:
    """0/1 error of "the next observation equals the last one" (the first step is an error)."""
    observations = np.asarray(observations)
    if len(observations) == 0:
        return float("nan")
    errors = 1 + int(np.count_nonzero(observations[1:] != observations[:-1]))
    return errors / len(observations)


def advance_without_learning(learner: OnlineLearner) -> Callable[[int, int], None]:
    """A function that moves the learner's state to h a o without learning.

    Uses the learner's ``advance`` where it has one; a learner exposing its linear PSR
    (``linear_psr_`` and ``state_``, e.g. :class:`psr.gradient.GradientPSR`) is advanced with
    that PSR's state update; otherwise PSRError (its ``update`` would learn).
    """
    advance: Callable[[int, int], None] | None = getattr(learner, "advance", None)
    if callable(advance):
        return advance
    if hasattr(learner, "linear_psr_") and hasattr(learner, "state_"):
        model = learner.linear_psr_

        def step(action: int, observation: int) -> None:
            learner.state_ = model.next_state(learner.state_, int(action), int(observation))

        return step
    from psr.naive import NaivePredictor

    if isinstance(learner, NaivePredictor):  # its update only remembers the last observation
        return lambda action, observation: learner.update(action, observation)
    raise PSRError(f"{type(learner).__name__} cannot be evaluated without learning (no advance())")


def evaluate_online(learner: OnlineLearner, actions: np.ndarray, observations: np.ndarray,
                    truth: np.ndarray | None = None, learn: bool = True,
                    behaviour_probabilities: np.ndarray | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    progress_every: int = 100_000) -> Evaluation:
    """Run the learner over the sequence (learning unless ``learn`` is False) and measure it.

    ``truth`` (N, O): ground-truth Pr(o | h_t, a_t) for the MSE. ``progress(done, total)`` is
    called every ``progress_every`` steps (for long runs). A learner with ``fit_predict``
    (:class:`psr.gradient.GradientPSR`) learns through it, in pieces of ``progress_every``
    steps: the same predictions as the step-by-step loop, at batch speed.
    """
    actions = np.asarray(actions, dtype=np.int64)
    observations = np.asarray(observations, dtype=np.int64)
    n = len(actions)
    if observations.shape != (n,):
        raise PSRError("actions and observations must have the same length")
    if truth is not None and np.shape(truth) != (n, learner.n_observations):
        raise PSRError(f"truth must have shape ({n}, {learner.n_observations}), got {np.shape(truth)}")
    if n and (actions.min() < 0 or actions.max() >= learner.n_actions
              or observations.min() < 0 or observations.max() >= learner.n_observations):
        raise PSRError("the sequence uses an action or observation the learner does not know")
    fit_predict = getattr(learner, "fit_predict", None)
    if learn and behaviour_probabilities is None and callable(fit_predict):
        # the learner's batch path gives the same online predictions (predict, then learn)
        pieces = []
        for begin in range(0, n, progress_every):
            pieces.append(fit_predict(actions[begin : begin + progress_every], observations[begin : begin + progress_every]))
            if progress is not None and begin + progress_every <= n:
                progress(begin + progress_every, n)
        predictions = np.concatenate(pieces) if pieces else np.empty((0, learner.n_observations))
        return summarise(predictions, observations, truth)
    advance = learner.update if learn else advance_without_learning(learner)
    probabilities = behaviour_probabilities.tolist() if behaviour_probabilities is not None else None

    def step(t: int, a: int, o: int) -> None:
        if learn and probabilities is not None:
            learner.update(a, o, probabilities[t])
        else:
            advance(a, o)
        if progress is not None and (t + 1) % progress_every == 0:
            progress(t + 1, n)

    return summarise(online_predictions(learner, actions, observations, step=step), observations, truth)


def online_predictions(learner: OnlineLearner, actions: np.ndarray, observations: np.ndarray, *,
                       step: Callable[[int, int, int], None] | None = None,
                       before: Callable[[int], None] | None = None) -> np.ndarray:
    """Pr(o | h_t, a_t) for every o at each step, strictly online: predict, then learn.  # (N, O)

    The one online loop of the project (III-C). ``step(t, a, o)`` learns from step t (default
    ``learner.update(a, o)``); ``before(t)`` runs before step t is predicted (e.g. discovery
    half-way, as in III-C).
    """
    learn = step if step is not None else (lambda t, a, o: learner.update(a, o))
    predictions = np.empty((len(actions), learner.n_observations))  # (N, O)
    for t, (a, o) in enumerate(zip(np.asarray(actions).tolist(), np.asarray(observations).tolist())):
        if before is not None:
            before(t)
        predictions[t] = learner.predict(a)
        learn(t, a, o)
    return predictions


def summarise(predictions: np.ndarray, observations: np.ndarray, truth: np.ndarray | None = None) -> Evaluation:
    """The measures of the module docstring from per-step predictions (N, O) and what was seen."""
    n = len(observations)
    observed = predictions[np.arange(n), observations] if n else np.zeros(0)
    mse = (float(np.mean((predictions - truth) ** 2)) if n else float("nan")) if truth is not None else None
    return Evaluation(
        steps=n,
        error_rate=float(np.mean(observed <= 0.5)) if n else float("nan"),
        log_loss=float(np.mean(-np.log(np.maximum(observed, LOG_FLOOR)))) if n else float("nan"),
        naive_error_rate=naive_error_rate(observations),
        mse=mse,
        predictions=predictions,
    )
