"""The unweighted step of the online gradient PSR (paper III-C) with few numpy calls.

At the paper's size (k = 20 core tests, 14 extension tests completed per step) a step is
about a dozen tiny array operations, so numpy's per-call overhead (~0.5 us), not arithmetic,
sets the speed. This module does the same step as ``GradientPSR._step`` with weight 1 and a
full lag window, in 11 numpy calls with every buffer, view and index table made once per
(window, ring position) and reused:

1. one ``take`` gathers the completed tests' parameters m_x and their start states p;
2. the errors, already scaled by alpha_t, come out of one matrix-vector product:
   [m_x * p | chi] . [-alpha_t ... -alpha_t, alpha_t] = alpha_t (chi - p^T m_x);
3. m_x += (alpha_t error) p, written back by one flat scatter;
4. the state p(Q | h a o) = p^T M_ao / p^T m_ao (one product of the stacked [m_ao | M_ao]
   rows, which gives numerator and denominator at once), restricted to [1e-4, 1].

Windows are integer codes (the last L pairs in base |A| |O|), so the per-step look-up is
one dict access. Strictly sequential: step t reads nothing after (a_t, o_t).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN

if TYPE_CHECKING:  # pragma: no cover
    from psr.gradient import GradientPSR

FAST_SIZE_LIMIT = 250_000  # n_ext * k above this: per-window buffers too large, use the general step
_RATE_CHUNK = 256  # learning-rate matrices made at once (steps)


class _Shared:
    """Per-core-set buffers of the fast step (rebuilt whenever Q changes)."""

    def __init__(self, learner: GradientPSR) -> None:
        k = len(learner.core_tests_)
        self.k = k
        self.flat = learner._store.reshape(-1)  # parameters then the lag ring, flat view
        self.ring_rows = list(learner._ring)  # (k,) views, one per ring slot
        self.values = np.empty(k + 1)  # [p^T m_ao, p^T M_ao]
        self.head, self.tail = self.values[0:1].reshape(()), self.values[1:]  # 0-d view: no broadcasting
        self.high = np.full(k, PROBABILITY_MAX)
        self.low = np.full(k, PROBABILITY_MIN)
        self.base = learner.n_actions * learner.n_observations
        self.modulus = self.base**learner._lags


def _shared(learner: GradientPSR) -> _Shared:
    shared = learner._fast
    if shared is None or shared.flat.base is not learner._store:
        shared = learner._fast = _Shared(learner)
    return shared


def window_code(window: Sequence[tuple[int, int]], n_observations: int, base: int) -> int:
    """The window (oldest first) as one base-|A||O| integer."""
    code = 0
    for a, o in window:
        code = code * base + a * n_observations + o
    return code


def _entry(learner: GradientPSR, shared: _Shared, code: int, pos: int) -> list:
    """The general completion entry of this window, extended with the fast step's buffers."""
    n_o, lags = learner.n_observations, learner._lags
    pairs = []
    for _ in range(lags):
        code, ao = divmod(code, shared.base)
        pairs.append(divmod(ao, n_o))
    window = tuple(reversed(pairs))
    cache = learner._completion_cache
    general = cache.pop((window, pos), None)
    if general is not None:  # the general step's entry for this window: keep its count
        counts = learner._executions.copy()
        np.add.at(counts, general[5], general[6])
        learner._executions = counts
    entry = learner._completions(window, pos)  # also keeps the cache bounded
    del cache[(window, pos)]
    rows, chi, k = entry[0], entry[3], shared.k
    n = rows.size
    both = np.empty((2 * n, k))  # gathered [m_x ; p(Q | start of x)]
    stacked = np.empty((n, k + 1))  # [m_x * p | chi]
    stacked[:, k] = chi
    spread = np.empty((n, k))  # row i: alpha_t (chi_i - p^T m_x_i), k times
    flat_rows = (rows[:, None] * k + np.arange(k)).ravel()
    current, features = both[:n], both[n:]
    entry.append((entry[8], both, current, features, stacked, stacked[:, :k], spread, flat_rows, current.reshape(-1), entry[7]))
    return entry


def unweighted_steps(learner: GradientPSR, pairs: Sequence[int]) -> None:
    """``_step(a, o, 1.0)`` for each code ``a * |O| + o`` in ``pairs``; the lag window must be
    full and hold only unit weights."""
    shared = _shared(learner)
    lags, cache = learner._lags, learner._completion_cache
    store, flat, ring_rows = learner._store, shared.flat, shared.ring_rows
    values, head, tail, high, low = shared.values, shared.head, shared.tail, shared.high, shared.low
    history, limit = learner._history, learner.history_limit
    base, modulus = shared.base, shared.modulus
    multiply, add, dot, divide, minimum, maximum = np.multiply, np.add, np.dot, np.divide, np.minimum, np.maximum
    code = window_code(learner._window, learner.n_observations, base)
    pos, t, state = learner._pos, learner.n_steps_, learner.state_
    history_pos, history_rows = learner._history_pos, learner._history_rows
    scale, offset, k = learner.learning_rate_scale, learner.learning_rate_offset, shared.k
    take, scatter, record = store.take, flat.__setitem__, history.__setitem__
    for start in range(0, len(pairs), _RATE_CHUNK):
        chunk = pairs[start : start + _RATE_CHUNK]
        alphas = scale / (offset + np.arange(t, t + len(chunk), dtype=float))  # alpha_t
        rates = np.empty((len(chunk), k + 1, k))  # [-alpha_t] * k + [alpha_t] in every column
        rates[:] = -alphas[:, None, None]
        rates[:, k, :] = alphas[:, None]
        for ao, rate in zip(chunk, list(rates)):
            code = (code * base + ao) % modulus
            key = code * lags + pos
            entry = cache.get(key)
            if entry is None:
                entry = cache[key] = _entry(learner, shared, code, pos)
            entry[6] += 1
            index, both, current, features, stacked, products, spread, flat_rows, current_flat, block = entry[9]
            take(index, 0, out=both, mode="clip")  # [m_x ; p(Q | start of x)] of each completed x
            multiply(current, features, out=products)
            dot(stacked, rate, out=spread)  # alpha_t (chi - p^T m_x), spread over the k columns
            multiply(features, spread, out=features)  # same shapes: no broadcasting
            add(current, features, out=current)
            scatter(flat_rows, current_flat)
            dot(block, state, out=values)  # rows [ao, a o q_1 .. a o q_k] of the new parameters
            if values[0] < PROBABILITY_MIN:
                values[0] = PROBABILITY_MIN
            state = ring_rows[pos]
            divide(tail, head, out=state)
            minimum(state, high, out=state)
            maximum(state, low, out=state)
            pos = pos + 1 if pos + 1 < lags else 0
            record(history_pos, state)
            history_pos = history_pos + 1 if history_pos + 1 < limit else 0
            if history_rows < limit:
                history_rows += 1
        t += len(chunk)
    n_o = learner.n_observations
    window = []
    for _ in range(lags):
        code, ao = divmod(code, base)
        window.append(divmod(ao, n_o))
    learner._window, learner._weights = tuple(reversed(window)), (1.0,) * lags
    learner._pos, learner.n_steps_, learner.state_ = pos, t, state.copy()
    learner._history_pos, learner._history_rows = history_pos, history_rows
