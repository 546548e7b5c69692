"""Order-k Markov predictors fitted online: the counting baselines a PSR should beat.

An order-k predictor conditions the next observation on the last k action-observation pairs
and the current action, and counts: Pr(o | h, a) = (n(c, a, o) + prior) / (n(c, a) +
|O| prior) with c the last k pairs of h (steps before the k-th see a shorter context, padded
with a start symbol). prior = 1/2 is the Krichevsky-Trofimov estimator, the usual choice for
sequential prediction with counts. Order 0 ignores the history (Pr(o | a) only); order 1 is
"a counting predictor that looks only at the last exchange". Strictly online: each
prediction uses only the counts of earlier steps.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.sequences import Test


class MarkovPredictor(OnlineLearner):
    """Counts of o after (last ``order`` pairs, a), with a Krichevsky-Trofimov prior."""

    _context: tuple[int, ...]  # the last ``order`` pair codes (start symbols before the first)

    def __init__(self, n_actions: int = 2, n_observations: int = 2, order: int = 1, prior: float = 0.5) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"Markov predictor: need at least one action and one observation, got {n_actions}, {n_observations}")
        if order < 0 or (n_actions * n_observations + 1) ** order > 10_000_000:
            raise PSRError(f"Markov predictor: order must be in 0..{_max_order(n_actions * n_observations)}, got {order}")
        if not prior > 0:
            raise PSRError(f"Markov predictor: prior must be positive, got {prior}")
        self.n_actions = int(n_actions)
        self.n_observations = int(n_observations)
        self.order = int(order)
        self.prior = float(prior)
        self._base = self.n_actions * self.n_observations + 1  # pair codes 0.. and the start symbol
        self.counts_ = np.zeros(((self._base ** self.order) * self.n_actions, self.n_observations))
        self.n_steps_ = 0
        self.reset_history()

    def _row(self, context: tuple[int, ...], action: int) -> int:
        code = 0
        for symbol in context:
            code = code * self._base + symbol
        return code * self.n_actions + action

    def _distribution(self, context: tuple[int, ...], action: int) -> np.ndarray:
        counts = self.counts_[self._row(context, action)] + self.prior
        distribution: npt.NDArray[np.float64] = counts / counts.sum()
        return distribution

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | last ``order`` pairs, a).  # (n_observations,)"""
        self._check_action(action)
        return self._distribution(self._context, int(action))

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Count (context, a, o), then advance the context (behaviour probabilities are not needed:
        the counts condition on the action taken)."""
        self._check_action(action)
        self._check_observation(observation)
        self.counts_[self._row(self._context, int(action)), int(observation)] += 1.0
        self.n_steps_ += 1
        self._push(int(action), int(observation))

    def advance(self, action: int, observation: int) -> None:
        """Advance the context without counting."""
        self._check_action(action)
        self._check_observation(observation)
        self._push(int(action), int(observation))

    def _push(self, action: int, observation: int) -> None:
        if self.order:
            self._context = self._context[1:] + (action * self.n_observations + observation,)

    def predict_test(self, test: Test) -> float:
        """Product of the one-step predictions along the test (the context follows the test)."""
        probability, context = 1.0, self._context
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
            probability *= float(self._distribution(context, a)[o])
            if self.order:
                context = context[1:] + (a * self.n_observations + o,)
        return probability

    def reset_history(self) -> None:
        """A new sequence: the context is the start symbol (counts are kept)."""
        self._context = (self._base - 1,) * self.order


def _max_order(n_pairs: int) -> int:
    order = 0
    while (n_pairs + 1) ** (order + 1) <= 10_000_000:
        order += 1
    return order
