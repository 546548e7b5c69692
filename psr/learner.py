"""The interface every online predictor implements, so they can be compared side by side."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from psr.sequences import Test


class OnlineLearner(ABC):
    """An online predictor of observations given actions (strictly sequential, no look-ahead).

    Subclasses keep their configuration from the constructor; learned state ends in ``_``.
    Each step the caller asks ``predict(action)`` for Pr(o | h, a) over every o, then reports
    what happened with ``update(action, observation)``; the learner learns from the pair and
    then advances its state to h a o.
    """

    n_actions: int
    n_observations: int

    @abstractmethod
    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) for every observation o at the current history h.  # (n_observations,)"""

    @abstractmethod
    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Learn from the pair (a, o) and advance the history; ``behaviour_probability`` is the
        probability with which the behaviour policy chose ``action``, where known (importance weight)."""

    @abstractmethod
    def predict_test(self, test: Test) -> float:
        """Pr(test | h): the probability that executing the test's actions yields its observations."""

    @abstractmethod
    def reset_history(self) -> None:
        """Return to the empty history, keeping what was learned (the start of a new sequence)."""

    def advance(self, action: int, observation: int) -> None:
        """Advance the history by (a, o) without learning (measuring on held-out data)."""
        from psr.exceptions import PSRError

        raise PSRError(f"{type(self).__name__} cannot advance its history without learning")

    def _check_action(self, action: int) -> None:
        if not 0 <= int(action) < self.n_actions:
            from psr.exceptions import PSRError

            raise PSRError(f"action index {action} out of range 0..{self.n_actions - 1}")

    def _check_observation(self, observation: int) -> None:
        if not 0 <= int(observation) < self.n_observations:
            from psr.exceptions import PSRError

            raise PSRError(f"observation index {observation} out of range 0..{self.n_observations - 1}")
