"""The naive predictor of paper III-C: the next observation equals the last one.

It ignores the agent's actions ("the most predictive naive algorithm" for the imitation
coding, where behaviours persist). The predicted observation gets probability
1 - (n_observations - 1) * 1e-4 and every other observation 1e-4, the same [1e-4, 1]
restriction the PSR uses, so its log-loss stays finite. Before any observation it predicts
uniformly.
"""

from __future__ import annotations

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.linear import PROBABILITY_MIN
from psr.sequences import Test


class NaivePredictor(OnlineLearner):
    """Pr(o | h, a) puts (almost) all mass on the previous observation (III-C baseline)."""

    def __init__(self, n_actions: int = 2, n_observations: int = 2, floor: float = PROBABILITY_MIN) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"naive predictor: need at least one action and one observation, got {n_actions}, {n_observations}")
        if not 0.0 < floor * n_observations < 1.0:
            raise PSRError(f"naive predictor: floor {floor} must be in (0, 1 / n_observations)")
        self.n_actions = int(n_actions)
        self.n_observations = int(n_observations)
        self.floor = float(floor)
        self.last_observation_: int | None = None
        self.n_steps_ = 0

    def _distribution(self, last: int | None) -> np.ndarray:
        if last is None:
            return np.full(self.n_observations, 1.0 / self.n_observations)
        values = np.full(self.n_observations, self.floor)
        values[last] = 1.0 - self.floor * (self.n_observations - 1)
        return values

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a): the last observation again.  # (n_observations,)"""
        self._check_action(action)
        return self._distribution(self.last_observation_)

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Remember the observation (nothing else is learned)."""
        self._check_action(action)
        self._check_observation(observation)
        self.last_observation_ = int(observation)
        self.n_steps_ += 1

    def advance(self, action: int, observation: int) -> None:
        """Same as :meth:`update`: the naive predictor has nothing to learn."""
        self.update(action, observation)

    def predict_test(self, test: Test) -> float:
        """Product of the one-step predictions along the test, each assuming the last o repeats."""
        probability, last = 1.0, self.last_observation_
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
            probability *= float(self._distribution(last)[o])
            last = o
        return probability

    def reset_history(self) -> None:
        """Forget the last observation (a new sequence starts)."""
        self.last_observation_ = None
