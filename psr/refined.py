"""The spectral estimate refined by likelihood: EM started from the spectral model.

Spectral learning is consistent but not efficient: with 10^4-10^5 steps its estimate is
noisier than a maximum-likelihood one. This learner refines it:

1. a :class:`psr.spectral.SpectralPSR` is fitted (its rank and lengths chosen by held-out
   likelihood);
2. its predictive states after every training step are clustered (k-means) into n groups;
   the groups' transition and emission counts are the starting point of EM for an
   input-output HMM with n states (:class:`psr.iohmm.InputOutputHMM`), so EM starts in the
   basin the spectral model found rather than at a random point; ``n_init`` random starts
   (default 2) are tried beside it. Each start runs ``screen_iter`` EM steps, and only the
   most likely goes on to ``max_iter`` (short-run EM). EM is SQUAREM-accelerated
   (``accelerate``). The spectral start alone is not enough: on the tune systems of 12
   noisy states, refinements from it ended 5-8 times the HMM peer's error where a random start
   found a better basin (``benchmarks/psr_random_family.py --split tune``);
3. n ranges over ``state_factors`` times the spectral rank (aliased states make a POMDP
   need more hidden states than its linear dimension). The spectral model itself and every
   refinement are scored by the log-likelihood of the last ``validation_fraction`` of the
   training data after fitting on the part before it (never on test data; on long sequences
   only the last ``selection_steps`` take part); the winner is refitted on the whole
   sequence (EM continued from its first fit, at most a quarter of ``max_iter`` iterations).

``selection_report()`` gives every candidate's held-out score and the choice.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.cluster.vq

from psr.exceptions import PSRError
from psr.iohmm import InputOutputHMM
from psr.learner import OnlineLearner
from psr.spectral import SpectralPSR
from psr.spectral_moments import filter_states
from psr.spectral_selection import LOG_FLOOR
from psr.sequences import Test


class RefinedPSR(OnlineLearner):
    """Spectral PSR, then EM from it; whichever predicts held-out training data best."""

    fitted_in_batch = True  # learns in :meth:`fit` only (``update`` just advances)

    def __init__(self, n_actions: int, n_observations: int, state_factors: tuple[float, ...] = (1.0, 1.5),
                 n_init: int = 2, max_iter: int = 300, validation_fraction: float = 0.2,
                 max_validation: int = 50_000, selection_steps: int = 200_000, seed: int | None = 0,
                 accelerate: bool = True, screen_iter: int = 30, **spectral_options: object) -> None:
        if not state_factors or any(f < 1.0 for f in state_factors):
            raise PSRError(f"refined PSR: state_factors must be >= 1, got {state_factors}")
        if not 0.0 < validation_fraction < 1.0 or max_validation < 1:
            raise PSRError("refined PSR: validation_fraction must be in (0, 1) and max_validation >= 1")
        self.n_actions, self.n_observations = int(n_actions), int(n_observations)
        self.state_factors = tuple(float(f) for f in state_factors)
        self.n_init, self.max_iter, self.seed = int(n_init), int(max_iter), seed
        self.validation_fraction, self.max_validation = float(validation_fraction), int(max_validation)
        self.selection_steps = int(selection_steps)
        self.accelerate, self.screen_iter = bool(accelerate), int(screen_iter)
        if self.screen_iter < 1:
            raise PSRError(f"refined PSR: screen_iter must be >= 1, got {screen_iter}")
        self.spectral_options = dict(spectral_options)
        self.spectral_ = SpectralPSR(n_actions, n_observations, validation_fraction=validation_fraction,
                                     max_validation=max_validation, **spectral_options)  # type: ignore[arg-type]
        self.model_: OnlineLearner | None = None
        self.n_states_: int | None = None
        self.report_: dict[str, Any] | None = None

    def _hmm(self, n_states: int, n_init: int, max_iter: int) -> InputOutputHMM:
        return InputOutputHMM(self.n_actions, self.n_observations, n_states, n_init=n_init, max_iter=max_iter,
                              seed=self.seed, accelerate=self.accelerate, screen_iter=self.screen_iter)

    def _initial(self, spectral: SpectralPSR, actions: np.ndarray, observations: np.ndarray,
                 n_states: int) -> tuple[np.ndarray, np.ndarray]:
        """Transition and emission counts of the k-means groups of the spectral states."""
        pairs = actions * self.n_observations + observations
        assert spectral.model_ is not None  # fitted: fit checks it before calling here
        states = filter_states(spectral.model_, pairs)[1:]  # (N, k): the state after each step
        rng = np.random.default_rng(self.seed)
        with warnings.catch_warnings():  # an empty group only means fewer distinct starting states
            warnings.simplefilter("ignore")
            _, labels = scipy.cluster.vq.kmeans2(states, n_states, minit="++", seed=rng)
        A, S, O = self.n_actions, n_states, self.n_observations
        T = np.full((A, S, S), 0.1)
        E = np.full((A, S, O), 0.1)
        np.add.at(T, (actions[1:], labels[:-1], labels[1:]), 1.0)
        np.add.at(E, (actions, labels, observations), 1.0)
        return T, E

    def fit(self, actions: np.ndarray, observations: np.ndarray) -> RefinedPSR:
        """Select on a held-back tail, refit the winner on everything; returns self."""
        actions = np.asarray(actions, dtype=np.int64)
        observations = np.asarray(observations, dtype=np.int64)
        n = actions.size
        window = min(n, self.selection_steps)  # selection on the last ``selection_steps`` steps
        held = min(int(self.validation_fraction * window), self.max_validation)
        head = slice(n - window, n - held)
        spectral = SpectralPSR(self.n_actions, self.n_observations, validation_fraction=self.validation_fraction,
                               max_validation=self.max_validation, **self.spectral_options)  # type: ignore[arg-type]
        spectral.fit(actions[head], observations[head])
        candidates: list[dict[str, Any]] = []
        if spectral.model_ is None or held < 50:
            self.spectral_.fit(actions, observations)
            self.model_, self.n_states_ = self.spectral_, None
            self.report_ = {"method": "spectral only (too few steps to hold back)", "chosen": "spectral"}
            return self
        assert spectral.rank_ is not None  # the model is fitted
        tail = (actions[n - held :], observations[n - held :])
        spectral.reset_history()
        candidates.append({"model": "spectral", "rank": spectral.rank_,
                           "log_likelihood": _log_likelihood(spectral, *tail)})
        fitted: dict[int, InputOutputHMM] = {}
        for factor in self.state_factors:
            size = max(2, int(round(factor * spectral.rank_)))
            if size in fitted:
                continue
            hmm = self._hmm(size, self.n_init, self.max_iter)
            hmm.fit(actions[head], observations[head], initial=self._initial(spectral, actions[head], observations[head], size))
            fitted[size] = hmm
            candidates.append({"model": "iohmm", "n_states": size, "log_likelihood": hmm.log_likelihood(*tail),
                               "em_iterations": hmm.n_iter_})
        best = max(candidates, key=lambda c: c["log_likelihood"])
        self.spectral_.fit(actions, observations)
        if best["model"] == "spectral":
            self.model_, self.n_states_ = self.spectral_, None
        else:
            size = best["n_states"]
            start = fitted[size]
            assert start.T_ is not None and start.E_ is not None  # fitted above
            final = self._hmm(size, 0, max(20, self.max_iter // 4))
            final.fit(actions, observations, initial=(start.T_, start.E_))
            self.model_, self.n_states_ = final, size
        self.report_ = {"method": "held-out log-likelihood on the last part of the training data",
                        "fit_steps": n - held, "validation_steps": held, "candidates": candidates,
                        "chosen": best, "spectral": self.spectral_.selection_report()}
        return self

    def selection_report(self) -> dict[str, Any] | None:
        return self.report_

    @property
    def rank_(self) -> int | None:
        return self.spectral_.rank_

    def _model(self) -> OnlineLearner:
        if self.model_ is None:
            raise PSRError("refined PSR: fit() first")
        return self.model_

    def predict(self, action: int) -> np.ndarray:
        self._check_action(action)
        if self.model_ is None:
            return np.full(self.n_observations, 1.0 / self.n_observations)
        return self.model_.predict(action)

    def advance(self, action: int, observation: int) -> None:
        self._model().advance(action, observation)

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Advance only: the refinement is fitted in batch (:meth:`fit`)."""
        if self.model_ is not None:
            self.model_.advance(action, observation)

    def predict_test(self, test: Test) -> float:
        return self._model().predict_test(test)

    def reset_history(self) -> None:
        if self.model_ is not None:
            self.model_.reset_history()


def _log_likelihood(learner: OnlineLearner, actions: np.ndarray, observations: np.ndarray) -> float:
    """Mean log of the probability the learner gave each observed o (floored), not learning."""
    total = 0.0
    for a, o in zip(actions.tolist(), observations.tolist()):
        total += float(np.log(max(learner.predict(a)[o], LOG_FLOOR)))
        learner.advance(a, o)
    return total / max(len(actions), 1)
