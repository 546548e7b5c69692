"""The unweighted step of the online gradient PSR (paper III-C) with few numpy calls.

At the paper's size (k = 20 core tests, 14 extension tests completed per step) a step is
about a dozen tiny array operations, so numpy's per-call overhead (~0.5 us), not arithmetic,
sets the speed. This module does the same step as ``GradientPSR._step`` with weight 1 and a
full lag window in 11 numpy calls on contiguous buffers.

The store (``GradientPSR._store``) has a marker column k: 1 in every parameter row, and each
ring slot holds its state twice, with marker 0 and with marker 1. The gather of a completed
test x picks the copy whose marker is x's outcome chi, so the product of the gathered rows
carries chi in column k and the error needs no per-window column:

1. one ``take`` gathers [m_x | 1] and [p(Q | start of x) | chi] of every completed x;
2. their elementwise product times the step's rate matrix R_t ((k + 1) x (k + 1): -alpha_t
   from the k products, +alpha_t from the marker, 0 into the marker column) is
   alpha_t (chi - p^T m_x) in every column but the marker's;
3. m_x += (alpha_t error) p, written back by one flat scatter (the marker stays exactly 1);
4. the state p(Q | h a o) = p^T M_ao / p^T m_ao: one product of the contiguous rows
   [m_ao ; M_ao] with [p | 0] gives numerator and denominator; divided and restricted to
   [1e-4, 1] in place in the marker-0 copy of its ring slot, then copied to the marker-1 copy
   and to the prediction history.

Everything a step needs for one (window, ring position) is a *node* made once: the gather
index, the shared buffers, the views of the ring slots, and links to the next node for each
(a, o), so a step finds its node by one list index. Use counts (for ``executions_``) are
tallied for a whole run at its end. Strictly sequential: step t reads nothing after (a_t, o_t).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from psr.gradient_tables import symbol_code
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN

if TYPE_CHECKING:  # pragma: no cover
    from psr.gradient import GradientPSR

FAST_MEMORY_LIMIT = 64 * 2**20  # [bytes] of per-window tables; above it the general step runs
NODE_LIMIT = 4096  # nodes kept; beyond it they are dropped and remade (large alphabets)
_RATE_CHUNK = 64  # rate matrices made at once (steps); small enough to stay in cache
_NEXT = 12  # index of a node's successor list

try:  # the clip ufunc: one call where np.clip's Python wrapper costs several
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - numpy < 2
    from numpy.core.umath import clip as _clip


class _Shared:
    """Per-core-set tables of the fast step (rebuilt whenever Q changes)."""

    def __init__(self, learner: GradientPSR) -> None:
        k = len(learner.core_tests_)
        self.k = k
        self.learner = learner
        self.flat = learner._store.reshape(-1)  # parameters then the ring, flat view
        pairs = learner._ring_pairs  # (L, 2, k + 1)
        slots = range(learner._lags)
        self.slot_states = [pairs[slot, 0, :k] for slot in slots]  # (k,) p(Q | h), marker-0 copy
        self.slot_rows = [pairs[slot, 0] for slot in slots]  # (k + 1,) [p | 0] for the state update
        self.slot_copies = [pairs[slot, 1, :k].__setitem__ for slot in slots]  # writes the marker-1 copy
        self.values = np.empty(k + 1)  # [p^T m_ao, p^T M_ao]
        self.head, self.tail = self.values[0:1].reshape(()), self.values[1:]  # 0-d view: no broadcasting
        self.high = np.full(k, PROBABILITY_MAX)
        self.low = np.full(k, PROBABILITY_MIN)
        self.base = learner.n_actions * learner.n_observations
        self.modulus = self.base**learner._lags
        self.rates_start, self.rates = 0, []
        # n rows -> (gathered [m_x ; p], products, spread): shared by all windows so they stay in cache
        self.buffers: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.flat_rows: dict[int, np.ndarray] = {}  # window code -> scatter index (rows do not depend on pos)
        self.nodes: dict[tuple, list] = {}  # (window, pos) -> node
        self.last: tuple | None = None  # (window tuple the learner holds, its node) after a fast step

    def rates_for(self, t: int, count: int) -> list[np.ndarray]:
        """R_t for steps t .. t + count - 1: (k + 1, k + 1) matrices whose columns 0..k-1 are
        [-alpha_t] * k + [alpha_t] and whose column k is 0."""
        offset = t - self.rates_start
        if offset < 0 or offset + count > len(self.rates):
            learner, k = self.learner, self.k
            steps = np.arange(t, t + max(count, _RATE_CHUNK), dtype=float)
            alphas = learner.learning_rate_scale / (learner.learning_rate_offset + steps)
            rates = np.zeros((steps.size, k + 1, k + 1))
            rates[:, :k, :k] = -alphas[:, None, None]
            rates[:, k, :k] = alphas[:, None]
            self.rates_start, self.rates, offset = t, list(rates), 0
        return self.rates[offset : offset + count]

    def node(self, window: tuple[tuple[int, int], ...], pos: int) -> list:
        """The node of (window, pos): [gather index, gathered, current, features, products,
        spread, scatter index, flat current, state rows, previous [p | 0], state slot,
        marker-1 writer, successors by a |O| + o, window code]."""
        key = (window, pos)
        node = self.nodes.get(key)
        if node is not None:
            return node
        if len(self.nodes) >= NODE_LIMIT:  # drop every node and its links (memory stays bounded)
            for old in self.nodes.values():
                old[_NEXT][:] = [None] * self.base
            self.nodes.clear()
        learner, k = self.learner, self.k
        entry = learner._completions(window, pos)
        rows, first, index = entry[0], entry[4], entry[7]
        n, width = rows.size, k + 1
        if n not in self.buffers:
            self.buffers[n] = (np.empty((2 * n, width)), np.empty((n, width)), np.empty((n, width)))
        both, products, spread = self.buffers[n]
        current = both[:n]
        code = window_code(window, learner.n_observations, self.base)
        flat_rows = self.flat_rows.get(code)
        if flat_rows is None:
            flat_rows = self.flat_rows[code] = (rows[:, None] * width + np.arange(width)).ravel()
        block = learner._store[first : first + width]  # [m_ao | 1 ; M_ao | 1], contiguous (k + 1, k + 1)
        node = [index, both, current, both[n:], products, spread, flat_rows, current.reshape(-1), block,
                self.slot_rows[pos - 1], self.slot_states[pos], self.slot_copies[pos], [None] * self.base, code]
        self.nodes[key] = node
        return node

    def successor(self, node: list, ao: int, pos: int) -> list:
        """The node after ``node`` when (a, o) with code ``ao`` arrives at ring position ``pos``."""
        code = (node[13] * self.base + ao) % self.modulus
        nxt = self.node(_window(code, self.learner, self), pos)
        node[_NEXT][ao] = nxt
        return nxt


def fast_path_fits(learner: GradientPSR) -> bool:
    """Whether the per-window tables of every reachable (window, ring position) fit in
    FAST_MEMORY_LIMIT (true for the paper's 20 tests; large alphabets use the general step)."""
    k, lags = len(learner.core_tests_), learner._lags
    group_rows = [0] * lags  # most extension rows completed at each lag
    for actions, (rows, _) in learner._by_actions.items():
        group_rows[len(actions) - 1] = max(group_rows[len(actions) - 1], rows.size)
    windows = min(NODE_LIMIT, (learner.n_actions * learner.n_observations) ** lags * lags)
    return windows * sum(group_rows) * (k + 3) * 8 <= FAST_MEMORY_LIMIT


def _shared(learner: GradientPSR) -> _Shared:
    shared = learner._fast
    if shared is None or shared.flat.base is not learner._store:
        shared = learner._fast = _Shared(learner)
    return shared


def window_code(window: Sequence[tuple[int, int]], n_observations: int, base: int) -> int:
    """The window (oldest first) as one base-|A||O| integer."""
    return symbol_code([a * n_observations + o for a, o in window], base)


def _window(code: int, learner: GradientPSR, shared: _Shared) -> tuple[tuple[int, int], ...]:
    pairs = []
    for _ in range(learner._lags):
        code, ao = divmod(code, shared.base)
        pairs.append(divmod(ao, learner.n_observations))
    return tuple(reversed(pairs))


def _step_node(learner: GradientPSR, shared: _Shared, window: tuple, pos: int, ao: int) -> list:
    """The node of the step that makes ``window`` at ``pos`` (through the last node's link when
    the learner's window is still the one the last fast step left)."""
    last = shared.last
    if last is not None and last[0] is learner._window:
        node = last[1][_NEXT][ao]
        return node if node is not None else shared.successor(last[1], ao, pos)
    return shared.node(window, pos)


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
    node = _step_node(learner, shared, window, pos, a * learner.n_observations + o)
    learner._completions(window, pos)[6] += 1
    index, both, current, features, products, spread, flat_rows, current_flat, block, previous, state, copy = node[:12]
    offset = t - shared.rates_start
    rate = shared.rates[offset] if 0 <= offset < len(shared.rates) else shared.rates_for(t, 1)[0]
    learner._store.take(index, 0, both, "clip")
    np.multiply(current, features, products)
    products.dot(rate, spread)
    np.multiply(features, spread, features)
    np.add(current, features, current)
    shared.flat[flat_rows] = current_flat
    values = shared.values
    block.dot(previous, values)
    if values[0] < PROBABILITY_MIN:
        values[0] = PROBABILITY_MIN
    np.divide(shared.tail, shared.head, state)
    _clip(state, shared.low, shared.high, state)
    copy(Ellipsis, state)
    learner.state_ = state.copy()
    learner._window, learner._weights = window, (1.0,) * len(window)
    shared.last = (window, node)
    learner._pos = pos + 1 if pos + 1 < learner._lags else 0
    learner.n_steps_ = t + 1
    history_pos, limit = learner._history_pos, learner.history_limit
    learner._history[history_pos] = state
    learner._history_pos = history_pos + 1 if history_pos + 1 < limit else 0
    if learner._history_rows < limit:
        learner._history_rows += 1


def unweighted_steps(learner: GradientPSR, pairs: Sequence[int]) -> None:
    """``_step(a, o, 1.0)`` for each code ``a * |O| + o`` in ``pairs``; the lag window after the
    first step must be full and hold only unit weights."""
    if not pairs:
        return
    shared = _shared(learner)
    lags, base = learner._lags, shared.base
    flat, values, head, tail, high, low = shared.flat, shared.values, shared.head, shared.tail, shared.high, shared.low
    history, limit = learner._history, learner.history_limit
    multiply, add, divide, clip = np.multiply, np.add, np.divide, _clip
    start_code, start_pos, t = window_code(learner._window, learner.n_observations, base), learner._pos, learner.n_steps_
    history_pos = learner._history_pos
    take, scatter, record, successor = learner._store.take, flat.__setitem__, history.__setitem__, shared.successor
    # the first step's node (the learner's window may be one pair short of full)
    first_window = (learner._window + (divmod(pairs[0], learner.n_observations),))[-lags:]
    node = shared.node(first_window, start_pos)
    successors, pos = [None] * base, start_pos
    successors[pairs[0]] = node
    for begin in range(0, len(pairs), _RATE_CHUNK):
        chunk = pairs[begin : begin + _RATE_CHUNK]
        for ao, rate in zip(chunk, shared.rates_for(t, len(chunk))):
            node = successors[ao] or successor(node, ao, pos)
            index, both, current, features, products, spread, flat_rows, current_flat, block, previous, state, copy, successors, _ = node
            take(index, 0, both, "clip")  # [m_x | 1 ; p(Q | start of x) | chi] of each completed x
            multiply(current, features, products)
            products.dot(rate, spread)  # alpha_t (chi - p^T m_x) in every column but the marker's
            multiply(features, spread, features)
            add(current, features, current)
            scatter(flat_rows, current_flat)
            block.dot(previous, values)  # [m_ao ; M_ao] (new parameters) . [p | 0]
            if values[0] < PROBABILITY_MIN:
                values[0] = PROBABILITY_MIN
            divide(tail, head, state)
            clip(state, low, high, state)
            copy(Ellipsis, state)  # the marker-1 copy
            record(history_pos, state)
            history_pos = history_pos + 1 if history_pos + 1 < limit else 0
            pos = pos + 1 if pos + 1 < lags else 0
        t += len(chunk)
    window = _window(node[13], learner, shared)
    learner._window, learner._weights, learner._pos, learner.n_steps_ = window, (1.0,) * lags, pos, t
    learner.state_ = node[10].copy()
    learner._history_pos, learner._history_rows = history_pos, min(limit, learner._history_rows + len(pairs))
    shared.last = (window, node)
    _tally(learner, shared, start_code, start_pos, pairs)


def _tally(learner: GradientPSR, shared: _Shared, start_code: int, start_pos: int, pairs: Sequence[int]) -> None:
    """Add one use to the completion entry of every (window, pos) the run stepped through."""
    lags, base = learner._lags, shared.base
    codes = np.asarray(pairs, dtype=np.int64)
    earlier, code = [], start_code  # the starting window's pair codes, oldest first
    for _ in range(lags):
        code, digit = divmod(code, base)
        earlier.insert(0, digit)
    extended = np.concatenate([np.asarray(earlier, dtype=np.int64), codes])
    n = codes.size
    window_codes = np.zeros(n, dtype=np.int64)
    for j in range(lags):  # code_t = sum_j ao_{t-j} base^j
        window_codes += extended[lags - j : lags - j + n] * base**j
    positions = (start_pos + np.arange(n)) % lags
    counts = np.bincount(window_codes * lags + positions)
    for key in np.flatnonzero(counts).tolist():
        window, pos = _window(key // lags, learner, shared), key % lags
        learner._completions(window, pos)[6] += int(counts[key])
