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

FAST_MEMORY_LIMIT = 64 * 2**20  # [bytes] of per-window buffers; above it the general step runs
_RATE_CHUNK = 256  # learning-rate matrices made at once (steps)
_multiply, _add, _divide, _minimum, _maximum = np.multiply, np.add, np.divide, np.minimum, np.maximum


class _Shared:
    """Per-core-set buffers of the fast step (rebuilt whenever Q changes)."""

    def __init__(self, learner: GradientPSR) -> None:
        k = len(learner.core_tests_)
        self.k = k
        self.learner = learner
        self.flat = learner._store.reshape(-1)  # parameters then the lag ring, flat view
        self.ring_rows = list(learner._ring)  # (k,) views, one per ring slot
        self.values = np.empty(k + 1)  # [p^T m_ao, p^T M_ao]
        self.head, self.tail = self.values[0:1].reshape(()), self.values[1:]  # 0-d view: no broadcasting
        self.high = np.full(k, PROBABILITY_MAX)
        self.low = np.full(k, PROBABILITY_MIN)
        self.base = learner.n_actions * learner.n_observations
        self.modulus = self.base**learner._lags
        self.rates_start, self.rates = 0, []
        self.buffers: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # n rows -> (both, spread), shared so they stay in cache

    def rates_for(self, t: int, count: int) -> list[np.ndarray]:
        """alpha_t for steps t .. t + count - 1 as (k + 1, k) matrices, every column
        [-alpha_t] * k + [alpha_t] (so one product gives alpha_t (chi - p^T m_x) k times)."""
        offset = t - self.rates_start
        if offset < 0 or offset + count > len(self.rates):
            learner, k = self.learner, self.k
            steps = np.arange(t, t + max(count, _RATE_CHUNK), dtype=float)
            alphas = learner.learning_rate_scale / (learner.learning_rate_offset + steps)
            rates = np.empty((steps.size, k + 1, k))
            rates[:] = -alphas[:, None, None]
            rates[:, k, :] = alphas[:, None]
            self.rates_start, self.rates, offset = t, list(rates), 0
        return self.rates[offset : offset + count]


def fast_path_fits(learner: GradientPSR) -> bool:
    """Whether the per-window buffers of every reachable (window, ring position) fit in
    FAST_MEMORY_LIMIT (true for the paper's 20 tests; large alphabets use the general step)."""
    k, lags = len(learner.core_tests_), learner._lags
    group_rows = [0] * lags  # most extension rows completed at each lag
    for actions, (rows, _) in learner._by_actions.items():
        group_rows[len(actions) - 1] = max(group_rows[len(actions) - 1], rows.size)
    windows = min(4096, (learner.n_actions * learner.n_observations) ** lags * lags)  # psr.gradient's default cache bound
    return windows * sum(group_rows) * (2 * k + 3) * 8 <= FAST_MEMORY_LIMIT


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


def _window(code: int, learner: GradientPSR, shared: _Shared) -> tuple[tuple[int, int], ...]:
    pairs = []
    for _ in range(learner._lags):
        code, ao = divmod(code, shared.base)
        pairs.append(divmod(ao, learner.n_observations))
    return tuple(reversed(pairs))


def _entry(learner: GradientPSR, shared: _Shared, window: tuple, pos: int, key: object) -> list:
    """The completion entry of (window, pos) under ``key``, extended with the fast step's
    buffers (an entry the general step made is moved there with its count)."""
    cache = learner._completion_cache
    entry = cache.pop((window, pos), None)
    if entry is None:
        entry = learner._completions(window, pos)  # also keeps the cache bounded
        del cache[(window, pos)]
    if len(entry) == 9:
        rows, chi, k = entry[0], entry[3], shared.k
        n = rows.size
        if n not in shared.buffers:  # gathered [m_x ; p(Q | start of x)]; row i: alpha_t (chi_i - p^T m_x_i), k times
            shared.buffers[n] = (np.empty((2 * n, k)), np.empty((n, k)))
        both, spread = shared.buffers[n]
        stacked = np.empty((n, k + 1))  # [m_x * p | chi]
        stacked[:, k] = chi
        flat_rows = (rows[:, None] * k + np.arange(k)).ravel()
        current, features = both[:n], both[n:]
        entry.append((entry[8], both, current, features, stacked, stacked[:, :k], spread, flat_rows, current.reshape(-1), entry[7]))
    cache[key] = entry
    return entry


def unit_step(learner: GradientPSR, a: int, o: int) -> None:
    """One ``_step(a, o, 1.0)`` (the per-step path of ``update``); same arithmetic as
    :func:`unweighted_steps`."""
    shared = learner._fast
    if shared is None or shared.flat.base is not learner._store:
        shared = _shared(learner)
    window = learner._window + ((a, o),)
    if len(window) > learner._lags:
        window = window[1:]
    pos, t = learner._pos, learner.n_steps_
    key = (window, pos)
    entry = learner._completion_cache.get(key)
    if entry is None or len(entry) == 9:
        entry = _entry(learner, shared, window, pos, key)
    entry[6] += 1
    index, both, current, features, stacked, products, spread, flat_rows, current_flat, block = entry[9]
    offset = t - shared.rates_start
    rate = shared.rates[offset] if 0 <= offset < len(shared.rates) else shared.rates_for(t, 1)[0]
    learner._store.take(index, 0, out=both, mode="clip")
    _multiply(current, features, out=products)
    stacked.dot(rate, out=spread)
    _multiply(features, spread, out=features)
    _add(current, features, out=current)
    shared.flat[flat_rows] = current_flat
    values = shared.values
    block.dot(learner.state_, out=values)
    if values[0] < PROBABILITY_MIN:
        values[0] = PROBABILITY_MIN
    state = _divide(shared.tail, shared.head)
    _minimum(state, shared.high, out=state)
    _maximum(state, shared.low, out=state)
    shared.ring_rows[pos][:] = state
    learner.state_ = state
    learner._window, learner._weights = window, (1.0,) * len(window)
    learner._pos = pos + 1 if pos + 1 < learner._lags else 0
    learner.n_steps_ = t + 1
    history_pos, limit = learner._history_pos, learner.history_limit
    learner._history[history_pos] = state
    learner._history_pos = history_pos + 1 if history_pos + 1 < limit else 0
    if learner._history_rows < limit:
        learner._history_rows += 1


def unweighted_steps(learner: GradientPSR, pairs: Sequence[int]) -> None:
    """``_step(a, o, 1.0)`` for each code ``a * |O| + o`` in ``pairs``; the lag window must be
    full and hold only unit weights."""
    shared = _shared(learner)
    lags, cache = learner._lags, learner._completion_cache
    store, flat, ring_rows = learner._store, shared.flat, shared.ring_rows
    values, head, tail, high, low = shared.values, shared.head, shared.tail, shared.high, shared.low
    history, limit = learner._history, learner.history_limit
    base, modulus = shared.base, shared.modulus
    multiply, add, divide, minimum, maximum = np.multiply, np.add, np.divide, np.minimum, np.maximum
    code = window_code(learner._window, learner.n_observations, base)
    pos, t, state = learner._pos, learner.n_steps_, learner.state_
    history_pos, history_rows = learner._history_pos, learner._history_rows
    take, scatter, record = store.take, flat.__setitem__, history.__setitem__
    for start in range(0, len(pairs), _RATE_CHUNK):
        chunk = pairs[start : start + _RATE_CHUNK]
        for ao, rate in zip(chunk, shared.rates_for(t, len(chunk))):
            code = (code * base + ao) % modulus
            key = code * lags + pos
            entry = cache.get(key)
            if entry is None:
                entry = _entry(learner, shared, _window(code, learner, shared), pos, key)
            entry[6] += 1
            index, both, current, features, stacked, products, spread, flat_rows, current_flat, block = entry[9]
            take(index, 0, out=both, mode="clip")  # [m_x ; p(Q | start of x)] of each completed x
            multiply(current, features, out=products)
            stacked.dot(rate, out=spread)  # alpha_t (chi - p^T m_x), spread over the k columns
            multiply(features, spread, out=features)  # same shapes: no broadcasting
            add(current, features, out=current)
            scatter(flat_rows, current_flat)
            block.dot(state, out=values)  # rows [ao, a o q_1 .. a o q_k] of the new parameters
            if values[0] < PROBABILITY_MIN:
                values[0] = PROBABILITY_MIN
            state = ring_rows[pos]
            divide(tail, head, out=state)
            minimum(state, high, out=state)
            maximum(state, low, out=state)
            pos = pos + 1 if pos + 1 < lags else 0
            record(history_pos, state)
            history_pos = history_pos + 1 if history_pos + 1 < limit else 0
        t += len(chunk)
    history_rows = min(limit, history_rows + len(pairs))
    learner._window, learner._weights = _window(code, learner, shared), (1.0,) * lags
    learner._pos, learner.n_steps_, learner.state_ = pos, t, state.copy()
    learner._history_pos, learner._history_rows = history_pos, history_rows
