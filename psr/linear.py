"""The linear PSR of paper II-A as a plain structure (no learning).

A linear PSR over core tests Q = (q_1 .. q_k) keeps the prediction vector p(Q | h) and, for
every action-observation pair ao, the projection vector m_ao (k,) and the matrix M_ao (k, k)
whose column i is m_{ao q_i}. Then

    Pr(o | h, a)   = p(Q | h)^T m_ao
    p(Q | h a o)   = p(Q | h)^T M_ao / p(Q | h)^T m_ao                (II-A, Bayes rule)
    Pr(q | h)      = p(Q | h)^T M_{a1 o1} ... M_{a(n-1) o(n-1)} m_{an on}   for q = a1 o1 .. an on

Every probability handed out is restricted to [PROBABILITY_MIN, PROBABILITY_MAX] = [1e-4, 1]
as in III-C, which keeps the state update's denominator away from zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError
from psr.sequences import Test

PROBABILITY_MIN = 1e-4
PROBABILITY_MAX = 1.0


def clip_probability(values: np.ndarray | float) -> np.ndarray | float:
    """Restrict probabilities to [1e-4, 1] (paper III-C)."""
    return np.clip(values, PROBABILITY_MIN, PROBABILITY_MAX)


def normalise_observation_probabilities(values: np.ndarray) -> np.ndarray:
    """Clip to [1e-4, 1] and rescale to sum to one over observations.  # (n_observations,)"""
    clipped = np.clip(values, PROBABILITY_MIN, PROBABILITY_MAX)
    normalised: npt.NDArray[np.float64] = clipped / clipped.sum()
    return normalised


class LinearPSR:
    """A linear PSR: core tests, projection parameters and the state they update (II-A).

    ``m_ao`` has shape (n_actions, n_observations, k) and ``M_ao`` (n_actions, n_observations,
    k, k) with ``M_ao[a, o][:, i] = m_{a o q_i}``; ``initial_state`` is p(Q | empty history).
    """

    def __init__(
        self,
        core_tests: Sequence[Test],
        m_ao: np.ndarray,
        M_ao: np.ndarray,
        initial_state: np.ndarray,
    ) -> None:
        # Copies of the given tests, whose pairs are (action, observation).
        self.core_tests: list[Test] = cast("list[Test]", [tuple(tuple(p) for p in q) for q in core_tests])
        k = len(self.core_tests)
        if k == 0:
            raise PSRError("linear PSR: at least one core test is needed")
        if len(set(self.core_tests)) != k:
            raise PSRError("linear PSR: core tests repeat")
        if any(len(q) == 0 for q in self.core_tests):
            raise PSRError("linear PSR: the empty test cannot be a core test")
        m_ao = np.asarray(m_ao, dtype=float)
        M_ao = np.asarray(M_ao, dtype=float)
        initial_state = np.asarray(initial_state, dtype=float)
        if m_ao.ndim != 3 or m_ao.shape[2] != k:
            raise PSRError(f"linear PSR: m_ao must have shape (n_actions, n_observations, {k}), got {m_ao.shape}")
        n_actions, n_observations = m_ao.shape[:2]
        if M_ao.shape != (n_actions, n_observations, k, k):
            raise PSRError(f"linear PSR: M_ao must have shape {(n_actions, n_observations, k, k)}, got {M_ao.shape}")
        if initial_state.shape != (k,):
            raise PSRError(f"linear PSR: initial_state must have shape ({k},), got {initial_state.shape}")
        for name, array in (("m_ao", m_ao), ("M_ao", M_ao), ("initial_state", initial_state)):
            if not np.all(np.isfinite(array)):
                raise PSRError(f"linear PSR: {name} has non-finite entries")
        for q in self.core_tests:
            for a, o in q:
                if not (0 <= a < n_actions and 0 <= o < n_observations):
                    raise PSRError(f"linear PSR: core test {q} uses a symbol outside {n_actions} actions, {n_observations} observations")
        self.n_actions = int(n_actions)
        self.n_observations = int(n_observations)
        self.m_ao = m_ao
        self.M_ao = M_ao
        self.initial_state = initial_state

    @property
    def dimension(self) -> int:
        """Number of core tests k."""
        return len(self.core_tests)

    def observation_probabilities(self, state: np.ndarray, action: int) -> np.ndarray:
        """Pr(o | h, a) for every o, clipped and normalised.  # (n_observations,)"""
        return normalise_observation_probabilities(self.m_ao[action] @ state)

    def next_state(self, state: np.ndarray, action: int, observation: int) -> np.ndarray:
        """p(Q | h a o) = p^T M_ao / p^T m_ao, restricted to [1e-4, 1].  # (k,)"""
        denominator = max(float(state @ self.m_ao[action, observation]), PROBABILITY_MIN)
        next_state: npt.NDArray[np.float64] = np.clip(state @ self.M_ao[action, observation] / denominator, PROBABILITY_MIN, PROBABILITY_MAX)
        return next_state

    def filter(self, pairs: Sequence[tuple[int, int]], state: np.ndarray | None = None) -> np.ndarray:
        """The state after the history ``pairs`` from ``state`` (default: the initial state)."""
        current = self.initial_state if state is None else np.asarray(state, dtype=float)
        for a, o in pairs:
            current = self.next_state(current, a, o)
        return current

    def test_vector(self, test: Test) -> np.ndarray:
        """m_q with Pr(q | h) = p(Q | h)^T m_q (unclipped).  # (k,)"""
        if len(test) == 0:
            raise PSRError("linear PSR: the empty test has probability 1 and no projection vector")
        a_last, o_last = test[-1]
        vector: npt.NDArray[np.float64] = self.m_ao[a_last, o_last]
        for a, o in reversed(test[:-1]):
            vector = self.M_ao[a, o] @ vector
        return vector

    def predict_test(self, state: np.ndarray, test: Test) -> float:
        """Pr(test | h) for any test, restricted to [1e-4, 1] (1 for the empty test)."""
        if len(test) == 0:
            return 1.0
        return float(np.clip(state @ self.test_vector(test), PROBABILITY_MIN, PROBABILITY_MAX))
