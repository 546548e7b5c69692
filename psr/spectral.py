"""Spectral (transformed-PSR) learning from one long trajectory, behind the online interface.

The learner follows the TPSR / spectral-PSR construction (Rosencrantz, Gordon and Thrun
2004; Boots, Siddiqi and Gordon 2010) with *suffix histories* so that a single trajectory
without resets suffices; the counting and algebra are in :mod:`psr.spectral_moments`.

Model selection from the data (:mod:`psr.spectral_selection`): whatever the constructor
leaves as ``None`` -- the rank, the test length, the history length, the observation-window
length -- is chosen by the held-out log-likelihood of the last part of the training
sequence (never from test data), and the winner is refitted on the whole sequence;
``selection_`` says what was tried and chosen. Longer memory can matter a lot: on cheese.95
the side of the maze a corridor was entered from is invisible in 2-pair suffixes, and a
4-observation window brings the MSE from 1.9e-3 to 4e-4.

Pr(o | h, a) = b_inf^T B_ao b_h; the state moves as b_{hao} = B_ao b_h / (b_inf^T B_ao b_h).
Predictions are made valid probabilities by clipping negatives to 0 and renormalising over
o (uniform if nothing is left); a state whose normaliser is not positive is replaced by b_*
(the state of the average history, also used at the start and after a reset). Used online,
the learner keeps the sequence and refits (selection included) on a doubling schedule (after
``first_fit``, 2 ``first_fit``, 4 ``first_fit``, ... steps), re-filtering the last ``warmup``
steps from b_* after each refit; before the first fit it predicts uniformly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.spectral_moments import Config, SpectralModel, estimate, filter_states, valid_distribution
from psr.spectral_selection import Selection, candidate_configs, noise_rank, select
from psr.symbols import pair_code
from psr.sequences import Test


class SpectralPSR(OnlineLearner):
    """Spectral PSR over tests up to ``test_length`` and suffix histories up to ``history_length``.

    Any of ``rank``, ``test_length``, ``history_length`` and ``observation_history_length``
    left ``None`` is chosen from the training data by held-out likelihood (module docstring);
    ``validation_fraction`` of the training sequence (at most ``max_validation`` steps, its
    end) is held back for that. ``refinements`` > 0 adds the state of a previous fit as
    history features (that many times); ``min_count`` drops history features seen fewer times.
    """

    def __init__(self, n_actions: int, n_observations: int, rank: int | None = None,
                 test_length: int | None = None, history_length: int | None = None,
                 first_fit: int = 1000, warmup: int = 200, max_rank: int = 40, refinements: int = 0,
                 min_count: int = 0, observation_history_length: int | None = None,
                 validation_fraction: float = 0.2, max_validation: int = 50_000) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"need at least one action and observation, got {n_actions}, {n_observations}")
        if rank is not None and rank < 1:
            raise PSRError(f"rank must be at least 1, got {rank}")
        for name, value in (("test_length", test_length), ("history_length", history_length)):
            if value is not None and value < 1:
                raise PSRError(f"{name} must be at least 1, got {value}")
        if observation_history_length is not None and observation_history_length < 0:
            raise PSRError(f"observation_history_length must be non-negative, got {observation_history_length}")
        if refinements < 0:
            raise PSRError(f"refinements must be non-negative, got {refinements}")
        if first_fit < 1 or warmup < 0 or max_rank < 1:
            raise PSRError(f"first_fit and max_rank must be >= 1 and warmup >= 0, got {first_fit}, {max_rank}, {warmup}")
        if not 0.0 < validation_fraction < 1.0 or max_validation < 1:
            raise PSRError(f"validation_fraction must be in (0, 1) and max_validation >= 1, got "
                           f"{validation_fraction}, {max_validation}")
        self.n_actions = n_actions
        self.n_observations = n_observations
        self.rank = rank
        self.test_length = test_length
        self.history_length = history_length
        self.observation_history_length = observation_history_length
        self.first_fit = first_fit
        self.warmup = warmup
        self.max_rank = max_rank
        self.refinements = refinements
        self.min_count = min_count
        self.validation_fraction = validation_fraction
        self.max_validation = max_validation
        self._configs = candidate_configs(n_actions, n_observations, test_length, history_length,
                                          observation_history_length)
        if not self._configs:
            given = Config(test_length or 1, history_length or 1, observation_history_length or 0)
            base = n_actions * n_observations
            raise PSRError(f"{given.n_tests(base)} tests x {given.n_history_features(base, n_observations)} "
                           "history features is too large; use shorter tests or histories")
        self._pairs = np.zeros(0, dtype=np.int32)  # a |O| + o of every step seen (compact; grown by doubling)
        self._weights = np.zeros(0)  # 1 / Pr(a_t) under the behaviour policy
        self._seen = 0
        self._next_fit = first_fit
        self.model_: SpectralModel | None = None
        self.config_: Config | None = None
        self.selection_: Selection | None = None
        self.state_: np.ndarray | None = None  # (k,)
        self.n_fitted_: int = 0

    # fitted parameters by their conventional names
    @property
    def rank_(self) -> int | None:
        return None if self.model_ is None else self.model_.rank

    @property
    def B_ao_(self) -> np.ndarray | None:
        """(A, O, k, k)"""
        return None if self.model_ is None else self.model_.B

    @property
    def b_inf_(self) -> np.ndarray | None:
        return None if self.model_ is None else self.model_.b_inf

    @property
    def b_star_(self) -> np.ndarray | None:
        return None if self.model_ is None else self.model_.b_star

    @property
    def singular_values_(self) -> np.ndarray | None:
        return None if self.model_ is None else self.model_.singular_values

    # ---- batch fitting -------------------------------------------------------------
    def fit(self, actions: np.ndarray, observations: np.ndarray,
            behaviour_probabilities: np.ndarray | None = None) -> SpectralPSR:
        """Fit on one whole trajectory (replacing what was seen) and filter to its end; returns self."""
        actions = np.asarray(actions, dtype=np.int64)
        observations = np.asarray(observations, dtype=np.int64)
        if actions.shape != observations.shape or actions.ndim != 1:
            raise PSRError("actions and observations must be 1-D arrays of the same length")
        if len(actions) and (actions.min() < 0 or actions.max() >= self.n_actions
                             or observations.min() < 0 or observations.max() >= self.n_observations):
            raise PSRError("action or observation index out of range")
        if behaviour_probabilities is None:
            weights = np.full(len(actions), float(self.n_actions))
        else:
            probabilities = np.asarray(behaviour_probabilities, dtype=float)
            if probabilities.shape != actions.shape or np.any(probabilities <= 0) or np.any(probabilities > 1):
                raise PSRError("behaviour probabilities must be in (0, 1], one per step")
            weights = 1.0 / probabilities
        self._pairs = (actions * self.n_observations + observations).astype(np.int32)
        self._weights = np.asarray(weights, dtype=float)
        self._seen = len(actions)
        self._refit()
        self._next_fit = max(self.first_fit, 2 * self._seen)
        return self

    def _default_config(self) -> Config:
        """Without enough data to hold some back: the simplest feasible of length 2 (else 1)."""
        for config in self._configs:
            if config.test_length == (self.test_length or 2) and config.history_length == (self.history_length or 2):
                return config
        return self._configs[0]

    def _refit(self) -> None:
        pairs = self._pairs[: self._seen].astype(np.int64)
        weights = self._weights[: self._seen]
        shortest = min(c.lag + c.test_length for c in self._configs)
        if len(pairs) <= shortest + 2:
            return
        config, rank, selection = self._default_config(), self.rank, None
        chosen = None
        if self.rank is None or len(self._configs) > 1:
            chosen = select(pairs, weights, self.n_actions, self.n_observations, self._configs, self.rank,
                            self.max_rank, self.min_count, self.validation_fraction, self.max_validation, self.warmup)
        if chosen is not None:
            config, rank, selection = chosen
        if len(pairs) <= config.lag + config.test_length + 2:
            return
        cap = self.max_rank if rank is None else rank
        model = estimate(pairs, weights, self.n_actions, self.n_observations, config, cap, self.min_count)
        if rank is None:  # too little data to hold any back: the sampling-noise rule
            model = model.truncate(noise_rank(model.singular_values, len(pairs), config, self.n_actions,
                                               self.n_observations))
        for _ in range(self.refinements):
            dense = filter_states(model, pairs)
            model = estimate(pairs, weights, self.n_actions, self.n_observations, config, model.rank,
                             self.min_count, dense=dense)
        self.model_, self.config_, self.selection_ = model, config, selection
        self.n_fitted_ = len(pairs)
        self.state_ = model.b_star.copy()
        for pair in pairs[-self.warmup :].tolist() if self.warmup else []:
            self._advance_pair(pair)

    @property
    def test_length_(self) -> int | None:
        return None if self.config_ is None else self.config_.test_length

    @property
    def history_length_(self) -> int | None:
        return None if self.config_ is None else self.config_.history_length

    @property
    def observation_history_length_(self) -> int | None:
        return None if self.config_ is None else self.config_.observation_history_length

    def selection_report(self) -> dict[str, Any] | None:
        """What was chosen and why (JSON-ready): the chosen configuration and rank, and every
        candidate's held-out log-likelihood by rank; None before a fit."""
        if self.config_ is None:
            return None
        if self.selection_ is None:
            return {"method": "given" if self.rank is not None else "sampling-noise threshold (too few steps to hold back)",
                    "chosen": {**self.config_.as_dict(), "rank": self.rank_}}
        return self.selection_.as_dict()

    # ---- the online interface ------------------------------------------------------
    def _pair(self, action: int, observation: int) -> int:
        return pair_code(action, observation, self.n_observations)

    def predict(self, action: int) -> np.ndarray:
        self._check_action(action)
        if self.model_ is None or self.state_ is None:
            return np.full(self.n_observations, 1.0 / self.n_observations)
        raw = (self.model_.B[action] @ self.state_) @ self.model_.b_inf  # (O,)
        return valid_distribution(raw)

    def _advance_pair(self, pair: int) -> None:
        model = self.model_
        assert model is not None and self.state_ is not None  # called after a fit only
        a, o = divmod(pair, self.n_observations)
        nxt = model.B[a, o] @ self.state_
        normaliser = float(model.b_inf @ nxt)
        if not np.isfinite(normaliser) or normaliser <= 1e-12:
            self.state_ = model.b_star.copy()
        else:
            self.state_ = nxt / normaliser

    def advance(self, action: int, observation: int) -> None:
        """Move the state to h a o without learning (for evaluation on held-out data)."""
        self._check_action(action)
        self._check_observation(observation)
        if self.model_ is not None:
            self._advance_pair(self._pair(action, observation))

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Record (a, o), refit when the doubling schedule says so, then advance the state."""
        self._check_action(action)
        self._check_observation(observation)
        if behaviour_probability is not None and not 0 < behaviour_probability <= 1:
            raise PSRError(f"behaviour_probability must be in (0, 1], got {behaviour_probability}")
        if self._seen == len(self._pairs):
            self._pairs = np.concatenate([self._pairs, np.zeros(max(1024, self._seen), dtype=np.int32)])
            self._weights = np.concatenate([self._weights, np.zeros(max(1024, self._seen))])
        pair = self._pair(action, observation)
        self._pairs[self._seen] = pair
        self._weights[self._seen] = 1.0 / behaviour_probability if behaviour_probability else float(self.n_actions)
        self._seen += 1
        if self._seen >= self._next_fit:
            self._refit()  # includes filtering to the end, this step too
            self._next_fit *= 2
        elif self.model_ is not None:
            self._advance_pair(pair)

    def predict_test(self, test: Test) -> float:
        if not test:
            return 1.0
        if self.model_ is None or self.state_ is None:
            return float(self.n_observations ** -len(test))
        vector = self.state_
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
            vector = self.model_.B[a, o] @ vector
        return float(np.clip(self.model_.b_inf @ vector, 0.0, 1.0))

    def reset_history(self) -> None:
        self.state_ = None if self.model_ is None else self.model_.b_star.copy()
