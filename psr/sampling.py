"""Sampling action-observation trajectories from a POMDP under a behaviour policy.

The uniform random policy chooses every action with probability 1 / |A| independently of
the history (a blind policy), so a piece's actions are drawn at once; the hidden state then
follows step by step (inverse-CDF lookups with :func:`bisect.bisect_right` on plain lists,
about a microsecond a step: 10^6 steps in about a second or two).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from psr.exceptions import PSRError
from psr.pomdp import POMDP

POLICIES = ("uniform",)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One sampled sequence; ``behaviour_probabilities[t]`` = Pr(a_t) under the policy."""

    actions: np.ndarray  # (N,) int
    observations: np.ndarray  # (N,) int
    states: np.ndarray  # (N,) int, the hidden state after each action
    behaviour_probabilities: np.ndarray  # (N,)


def _cumulative_rows(matrix: np.ndarray) -> list[list[list[float]]]:
    """Per (first, second) index a cumulative distribution over the last axis, ending at 1."""
    cumulative = np.cumsum(matrix, axis=-1)
    cumulative[..., -1] = 1.0 + 1e-12  # guard rounding: every u in [0, 1) lands in the row
    rows: list[list[list[float]]] = cumulative.tolist()
    return rows


def sample_chunks(pomdp: POMDP, steps: int, seed: int | None = None, policy: str = "uniform",
                  chunk: int = 1_000_000) -> Iterator[Trajectory]:
    """The trajectory of :func:`sample_trajectory` in consecutive pieces of at most ``chunk``
    steps (memory stays bounded; the pieces join to the same sequence for any ``chunk``).

    Each step: a_t from the policy, s_t ~ T[a_t, s_{t-1}, :], o_t ~ O[a_t, s_t, :]. Actions and
    the state and observation draws come from two independent streams of the seed.
    """
    if policy not in POLICIES:
        raise PSRError(f"unknown policy {policy!r}; known: {', '.join(POLICIES)}")
    if steps < 0:
        raise PSRError(f"steps must be non-negative, got {steps}")
    if chunk < 1:
        raise PSRError(f"chunk must be at least 1, got {chunk}")
    action_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    start_cdf = np.cumsum(pomdp.start)
    start_cdf[-1] = 1.0 + 1e-12
    state = int(np.searchsorted(start_cdf, noise_rng.random(), side="right"))
    transition_cdf = _cumulative_rows(pomdp.T)  # [a][s] -> cdf over s'
    observation_cdf = _cumulative_rows(pomdp.O)  # [a][s'] -> cdf over o
    for begin in range(0, steps, chunk):
        size = min(chunk, steps - begin)
        actions = action_rng.integers(0, pomdp.n_actions, size=size)
        uniforms = noise_rng.random((size, 2)).tolist()
        states = [0] * size
        observations = [0] * size
        for t, a in enumerate(actions.tolist()):
            u_state, u_observation = uniforms[t]
            state = bisect_right(transition_cdf[a][state], u_state)
            states[t] = state
            observations[t] = bisect_right(observation_cdf[a][state], u_observation)
        yield Trajectory(
            actions=actions.astype(np.int64),
            observations=np.array(observations, dtype=np.int64),
            states=np.array(states, dtype=np.int64),
            behaviour_probabilities=np.full(size, 1.0 / pomdp.n_actions),
        )


def sample_trajectory(pomdp: POMDP, steps: int, seed: int | None = None, policy: str = "uniform") -> Trajectory:
    """Sample ``steps`` action-observation pairs from the start distribution (one piece of
    :func:`sample_chunks`)."""
    pieces = list(sample_chunks(pomdp, steps, seed, policy))
    if not pieces:
        empty = np.zeros(0, dtype=np.int64)
        return Trajectory(empty, empty.copy(), empty.copy(), np.zeros(0))
    if len(pieces) == 1:
        return pieces[0]
    return Trajectory(*(np.concatenate([getattr(p, name) for p in pieces])
                        for name in ("actions", "observations", "states", "behaviour_probabilities")))
