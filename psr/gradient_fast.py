"""The unweighted step of the online gradient PSR (paper III-C) with few numpy calls.

At the paper's size (k = 20 core tests, 14 extension tests completed per step) a step is
about a dozen tiny array operations, so numpy's per-call overhead (~0.5-0.7 us), not
arithmetic, sets the speed. This module does the same step as ``psr.gradient_step.general_step`` with
weight 1 and a full lag window in 11 numpy calls on contiguous buffers of the store
(:class:`psr.gradient_state.GradientState`):

1. one ``take`` gathers [m_x | 1] and [p(Q | start of x) | chi] of every completed x;
2. their elementwise product dotted with the step's rate vector r_t = [-alpha_t] * k +
   [alpha_t] is alpha_t (chi - p^T m_x), one error per row;
3. one broadcasting copy spreads each row's error over its k columns (the marker column of
   the spread buffer is never written and stays 0), so m_x += (alpha_t error) p is one
   product and one sum, written back by one flat scatter (the marker stays exactly 1);
4. the state p(Q | h a o) = p^T M_ao / p^T m_ao: one product of the contiguous rows
   [m_ao ; M_ao] with [p | 0] gives numerator and denominator; divided and restricted to
   [1e-4, 1] in place in the marker-0 copy of its ring slot, then copied to the marker-1 copy
   and to the prediction history.

The rows completed at lag 0 are the m_ao' of the step's action, in o' order, and their
features are the state before the step, so the first errors of step 2 are
alpha_t (chi - Pr(o' | h, a)): the online predictions come out of the step for free
(``unweighted_steps(..., predictions=...)``).

Everything a step needs for one (window, ring position) is a :class:`Node` made once: the
gather index, the shared buffers, the views of the ring slots, and links to the next node
for each (a, o), so a step finds its node by one list index (and knows its ring position
from it). Use counts (for the execution counts) are tallied for a whole run at its end.
Strictly sequential: step t reads nothing after (a_t, o_t).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from psr.gradient_state import GradientState, Window
from psr.gradient_tables import CompletionEntry, CompletionTable
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN
from psr.symbols import pair_code, sequence_code

FAST_MEMORY_LIMIT = 64 * 2**20  # [bytes] of per-window tables; above it the general step runs
NODE_LIMIT = 4096  # nodes kept; beyond it they are dropped and remade (large alphabets)
_RATE_CHUNK = 1024  # rate vectors made at once (steps); small enough to stay in cache
_RECORD_CHUNK = 4096  # steps whose online predictions are turned into probabilities at once

_clip: Any = np.clip if not hasattr(np, "_core") else getattr(getattr(np, "_core"), "umath").clip  # noqa: B009 (numpy's private module is not in its type stubs)
"""The clip ufunc: one call where np.clip's Python wrapper costs several."""


class Node(NamedTuple):
    """Everything one (window, ring position) step needs (a tuple: unpacked at C speed)."""

    gather: np.ndarray  # (2 n,) store rows: [m_x | 1] then [p(start of x) | chi]
    both: np.ndarray  # (2 n, k + 1) the gathered rows
    current: np.ndarray  # (n, k + 1) view: [m_x | 1]
    features: np.ndarray  # (n, k + 1) view: [p | chi]
    products: np.ndarray  # (n, k + 1) buffer
    errors: np.ndarray  # (n,) alpha_t (chi - p^T m_x) of each row
    errors_column: np.ndarray  # (n, 1) view of ``errors``
    spread: Callable[..., None]  # spread[..., :k] = errors_column: the row's error in every column but the marker's
    flat_rows: np.ndarray  # scatter index of the rows in the flat store
    current_flat: np.ndarray  # current, flat
    block: np.ndarray  # (k + 1, k + 1) [m_ao | 1 ; M_ao | 1] of the newest pair
    previous: np.ndarray  # (k + 1,) [p | 0] of the state before the step
    state: np.ndarray  # (k,) the ring slot the new state goes to
    copy: Callable[..., None]  # writes the marker-1 copy of that slot
    successors: list[Any]  # next node by a |O| + o (filled on first use)
    pos: int  # the ring slot of the new state
    code: int  # the window as one base-|A||O| integer
    entry: CompletionEntry
    spread_buffer: np.ndarray  # (n, k + 1) what ``spread`` writes (column k stays 0)


class FastTables:
    """Per-core-set tables of the fast step (rebuilt whenever Q changes)."""

    def __init__(self, state: GradientState, table: CompletionTable) -> None:
        k = state.k
        self.k = k
        self.state = state
        self.table = table
        self.store = state.store
        self.flat = state.store.reshape(-1)  # parameters then the ring, flat view
        pairs = state.ring_pairs  # (L, 2, k + 1)
        slots = range(state.lags)
        self.slot_states = [pairs[slot, 0, :k] for slot in slots]  # (k,) p(Q | h), marker-0 copy
        self.slot_rows = [pairs[slot, 0] for slot in slots]  # (k + 1,) [p | 0] for the state update
        self.slot_copies = [pairs[slot, 1, :k].__setitem__ for slot in slots]  # writes the marker-1 copy
        self.values = np.empty(k + 1)  # [p^T m_ao, p^T M_ao]
        self.head, self.tail = self.values[0:1].reshape(()), self.values[1:]  # 0-d view: no broadcasting
        self.high = np.full(k, PROBABILITY_MAX)
        self.low = np.full(k, PROBABILITY_MIN)
        self.base = state.base
        self.modulus = self.base**state.lags
        self.rates_start, self.rates = 0, list[np.ndarray]()
        self.unit_rate = np.full(k + 1, -1.0)  # r_t / alpha_t
        self.unit_rate[k] = 1.0
        self.rate_buffer = np.empty((0, k + 1))  # r_t of the current chunk of steps
        self.rate_views: list[np.ndarray] = []
        # n rows -> (gathered [m_x ; p], products, errors, spread): shared by all windows so they
        # stay in cache
        self.buffers: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.flat_rows: dict[int, np.ndarray] = {}  # window code -> scatter index (rows do not depend on pos)
        self.nodes: dict[tuple[Window, int], Node] = {}
        self.last: tuple[Window, Node] | None = None  # (window the learner holds, its node) after a fast step
        self.uniform_rows = _uniform_rows(state)  # rows every full window completes, if the same for all

    def current_for(self, state: GradientState, table: CompletionTable) -> bool:
        """Whether these tables still describe ``state`` (same store, same table)."""
        return self.store is state.store and self.table is table

    def rates_for(self, t: int, count: int) -> list[np.ndarray]:
        """r_t = [-alpha_t] * k + [alpha_t] for steps t .. t + count - 1: [m_x | 1] * [p | chi]
        . r_t = alpha_t (chi - p^T m_x)."""
        offset = t - self.rates_start
        if offset < 0 or offset + count > len(self.rates):
            steps = np.arange(t, t + max(count, _RATE_CHUNK), dtype=float)
            alphas = self.state.rate_scale / (self.state.rate_offset + steps)
            if self.rate_buffer.shape[0] != steps.size:  # one buffer, rewritten: no fresh pages per chunk
                self.rate_buffer = np.empty((steps.size,) + self.unit_rate.shape)
                self.rate_views = list(self.rate_buffer)
            np.multiply(alphas[:, None], self.unit_rate, out=self.rate_buffer)
            self.rates_start, self.rates, offset = t, self.rate_views, 0
        return self.rates[offset : offset + count]

    def node(self, window: Window, pos: int) -> Node:
        """The node of (window, pos), made on first use."""
        key = (window, pos)
        found = self.nodes.get(key)
        if found is not None:
            return found
        if len(self.nodes) >= NODE_LIMIT:  # drop every node and its links (memory stays bounded)
            for old in self.nodes.values():
                old.successors[:] = [None] * self.base
            self.nodes.clear()
        state, k = self.state, self.k
        entry = self.table.entry(window, pos)
        n, width = entry.rows.size, k + 1
        if n not in self.buffers:
            self.buffers[n] = (np.empty((2 * n, width)), np.empty((n, width)), np.zeros(n), np.zeros((n, width)))
        both, products, errors, spread = self.buffers[n]
        current = both[:n]
        code = window_code(window, state.n_observations, self.base)
        flat_rows = self.flat_rows.get(code)
        if flat_rows is None:
            flat_rows = self.flat_rows[code] = (entry.rows[:, None] * width + np.arange(width)).ravel()
        block = state.store[entry.first : entry.first + width]  # [m_ao | 1 ; M_ao | 1], contiguous
        node = Node(entry.gather, both, current, both[n:], products, errors, errors[:, None], spread[:, :k].__setitem__,
                    flat_rows, current.reshape(-1), block, self.slot_rows[pos - 1], self.slot_states[pos],
                    self.slot_copies[pos], [None] * self.base, pos, code, entry, spread)
        self.nodes[key] = node
        return node

    def successor(self, node: Node, ao: int) -> Node:
        """The node after ``node`` when (a, o) with code ``ao`` arrives (at the next ring position)."""
        code = (node.code * self.base + ao) % self.modulus
        pos = node.pos + 1 if node.pos + 1 < self.state.lags else 0
        nxt = self.node(decode_window(code, self.state), pos)
        node.successors[ao] = nxt
        return nxt


def fits(state: GradientState) -> bool:
    """Whether the per-window tables of every reachable (window, ring position) fit in
    FAST_MEMORY_LIMIT (true for the paper's 20 tests; large alphabets use the general step)."""
    k, lags = state.k, state.lags
    group_rows = [0] * lags  # most extension rows completed at each lag
    for actions, (rows, _) in state.by_actions.items():
        group_rows[len(actions) - 1] = max(group_rows[len(actions) - 1], rows.size)
    windows: int = min(NODE_LIMIT, state.base**lags * lags)
    return windows * sum(group_rows) * (k + 3) * 8 <= FAST_MEMORY_LIMIT


def _uniform_rows(state: GradientState) -> int | None:
    """How many extension rows a full window completes, if every window completes as many
    (Q = all tests up to a length); None otherwise."""
    total = 0
    for length in range(1, state.lags + 1):
        sizes = [rows.size for actions, (rows, _) in state.by_actions.items() if len(actions) == length]
        if sizes and (len(sizes) != state.n_actions**length or len(set(sizes)) != 1):
            return None
        total += sizes[0] if sizes else 0
    return total


def window_code(window: Sequence[tuple[int, int]], n_observations: int, base: int) -> int:
    """The window (oldest first) as one base-|A||O| integer."""
    return sequence_code([pair_code(a, o, n_observations) for a, o in window], base)


def decode_window(code: int, state: GradientState) -> Window:
    """Inverse of :func:`window_code` for a full window of L pairs."""
    pairs = []
    for _ in range(state.lags):
        code, ao = divmod(code, state.base)
        pairs.append(divmod(ao, state.n_observations))
    return tuple(reversed(pairs))


def unit_step(fast: FastTables, state: GradientState, a: int, o: int) -> None:
    """One ``_step(a, o, 1.0)`` (the per-step path of ``update``); same arithmetic as
    :func:`unweighted_steps`."""
    window = state.window + ((a, o),)
    if len(window) > state.lags:
        window = window[1:]
    pos, t = state.pos, state.steps
    ao = a * state.n_observations + o
    last = fast.last
    if last is not None and last[0] is state.window:  # through the last node's link
        node = last[1].successors[ao] or fast.successor(last[1], ao)
    else:
        node = fast.node(window, pos)
    (index, both, current, features, products, errors, errors_column, spread, flat_rows, current_flat,
     block, previous, new, copy, _, _, _, entry, spread_buffer) = node
    entry.uses += 1
    offset = t - fast.rates_start
    rate = fast.rates[offset] if 0 <= offset < len(fast.rates) else fast.rates_for(t, 1)[0]
    state.store.take(index, 0, both, "clip")
    np.multiply(current, features, products)
    products.dot(rate, errors)
    spread(Ellipsis, errors_column)
    np.multiply(features, spread_buffer, features)
    np.add(current, features, current)
    fast.flat[flat_rows] = current_flat
    values = fast.values
    block.dot(previous, values)
    if values[0] < PROBABILITY_MIN:
        values[0] = PROBABILITY_MIN
    np.divide(fast.tail, fast.head, new)
    _clip(new, fast.low, fast.high, new)
    copy(Ellipsis, new)
    state.state = new.copy()
    state.window, state.weights = window, (1.0,) * len(window)
    fast.last = (window, node)
    state.pos = pos + 1 if pos + 1 < state.lags else 0
    state.steps = t + 1
    state.record(new, ao)


def unweighted_steps(fast: FastTables, state: GradientState, pairs: Sequence[int],
                     predictions: np.ndarray | None = None, codes: np.ndarray | None = None) -> None:
    """``_step(a, o, 1.0)`` for each code ``a * |O| + o`` in ``pairs``; the lag window after the
    first step must be full and hold only unit weights. ``predictions`` (len(pairs), |O|), if
    given, receives Pr(o | h_t, a_t) of every step as :meth:`GradientPSR.predict` gives it.
    ``codes``: the same codes as an integer array, if the caller has it (saves a conversion)."""
    if not pairs:
        return
    lags, n_o = state.lags, state.n_observations
    codes = np.asarray(pairs, dtype=np.int64) if codes is None else codes  # (len(pairs),)
    start_code, start_pos, t = window_code(state.window, n_o, fast.base), state.pos, state.steps
    limit, history_pos = state.history_limit, state.history_pos
    record_from = max(0, len(pairs) - limit)  # earlier states would be overwritten in the history anyway
    node = fast.node((state.window + (divmod(pairs[0], n_o),))[-lags:], start_pos)
    # a stand-in for the node before: its every link is the first node, which the loops find by its link
    last = Node(*node[:14], [node] * fast.base, *node[15:])
    uniform = fast.uniform_rows
    recorded = None  # with predictions: step j of a chunk writes its errors into recorded[j]
    if predictions is not None:
        recorded = np.zeros((_RECORD_CHUNK, uniform if uniform is not None else n_o))
    flushed = 0
    for begin in range(0, len(pairs), _RATE_CHUNK):
        chunk = pairs[begin : begin + _RATE_CHUNK]
        rates = fast.rates_for(t, len(chunk))
        recording = begin + len(chunk) > record_from  # (a whole chunk: the history keeps the newest states)
        j = begin % _RECORD_CHUNK
        if recorded is None:
            last, history_pos = _steps(fast, state, last, chunk, rates, recording, history_pos)
        elif uniform is not None:  # every window here is full: the errors go straight to the record
            last, history_pos = _recorded_steps(fast, state, last, chunk, rates, recording, history_pos,
                                                 recorded[j : j + len(chunk)])
        else:
            last, history_pos = _copied_steps(fast, state, last, chunk, rates, recording, history_pos,
                                               recorded[j : j + len(chunk)])
        t += len(chunk)
        done = begin + len(chunk)
        if recorded is not None and predictions is not None and (done % _RECORD_CHUNK == 0 or done == len(pairs)):
            _predictions_of_chunk(recorded[: done - flushed, :n_o], codes[flushed:done] % n_o, state.steps + flushed,
                                  state, predictions[flushed:done])
            flushed = done
    node = last
    window = decode_window(node.code, state)
    pos = node.pos + 1 if node.pos + 1 < lags else 0
    state.window, state.weights, state.pos, state.steps = window, (1.0,) * lags, pos, t
    state.state = node.state.copy()
    kept = min(limit, len(pairs))  # the pairs of the states recorded above
    state.history_pairs[(history_pos - kept + np.arange(kept)) % limit] = codes[len(pairs) - kept :]
    state.history_pos = history_pos
    state.history_rows = min(limit, state.history_rows + len(pairs))
    fast.last = (window, node)
    _tally(fast, state, start_code, start_pos, codes)


# The three loops below are the same step (module docstring); they differ only in where each
# step's errors go (the node's buffer, the record of online predictions, or both), so that no
# step tests which. Each returns the last node and the history position.

def _steps(fast: FastTables, state: GradientState, node: Node, chunk: Sequence[int], rates: Sequence[np.ndarray],
           recording: bool, history_pos: int) -> tuple[Node, int]:
    values, head, tail, high, low, minimum = fast.values, fast.head, fast.tail, fast.high, fast.low, PROBABILITY_MIN
    multiply, add, divide, clip, successor = np.multiply, np.add, np.divide, _clip, fast.successor
    take, scatter, record, limit = state.store.take, fast.flat.__setitem__, state.history.__setitem__, state.history_limit
    successors = node.successors
    for ao, rate in zip(chunk, rates):
        node = successors[ao] or successor(node, ao)
        (index, both, current, features, products, errors, errors_column, spread, flat_rows, current_flat,
         block, previous, new, copy, successors, _, _, _, spread_buffer) = node
        take(index, 0, both, "clip")  # [m_x | 1 ; p(Q | start of x) | chi] of each completed x
        multiply(current, features, products)
        products.dot(rate, errors)  # alpha_t (chi - p^T m_x)
        spread(Ellipsis, errors_column)  # each row's error in every column but the marker's
        multiply(features, spread_buffer, features)
        add(current, features, current)
        scatter(flat_rows, current_flat)
        block.dot(previous, values)  # [m_ao ; M_ao] (new parameters) . [p | 0]
        if values[0] < minimum:
            values[0] = minimum
        divide(tail, head, new)
        clip(new, low, high, new)
        copy(Ellipsis, new)  # the marker-1 copy
        if recording:
            record(history_pos, new)
            history_pos = history_pos + 1 if history_pos + 1 < limit else 0
    return node, history_pos


def _recorded_steps(fast: FastTables, state: GradientState, node: Node, chunk: Sequence[int],
                    rates: Sequence[np.ndarray], recording: bool, history_pos: int,
                    recorded: np.ndarray) -> tuple[Node, int]:
    """:func:`_steps` writing step j's errors into recorded[j] (lag-0 rows first: alpha_t (chi - Pr(o' | h, a_t)))."""
    values, head, tail, high, low, minimum = fast.values, fast.head, fast.tail, fast.high, fast.low, PROBABILITY_MIN
    multiply, add, divide, clip, successor = np.multiply, np.add, np.divide, _clip, fast.successor
    take, scatter, record, limit = state.store.take, fast.flat.__setitem__, state.history.__setitem__, state.history_limit
    successors = node.successors
    for ao, rate, errors, errors_column in zip(chunk, rates, list(recorded), list(recorded[:, :, None])):
        node = successors[ao] or successor(node, ao)
        (index, both, current, features, products, _, _, spread, flat_rows, current_flat,
         block, previous, new, copy, successors, _, _, _, spread_buffer) = node
        take(index, 0, both, "clip")
        multiply(current, features, products)
        products.dot(rate, errors)
        spread(Ellipsis, errors_column)
        multiply(features, spread_buffer, features)
        add(current, features, current)
        scatter(flat_rows, current_flat)
        block.dot(previous, values)
        if values[0] < minimum:
            values[0] = minimum
        divide(tail, head, new)
        clip(new, low, high, new)
        copy(Ellipsis, new)
        if recording:
            record(history_pos, new)
            history_pos = history_pos + 1 if history_pos + 1 < limit else 0
    return node, history_pos


def _copied_steps(fast: FastTables, state: GradientState, node: Node, chunk: Sequence[int],
                  rates: Sequence[np.ndarray], recording: bool, history_pos: int,
                  recorded: np.ndarray) -> tuple[Node, int]:
    """:func:`_steps` copying step j's lag-0 errors into recorded[j] (windows of different sizes)."""
    n_o = state.n_observations
    for ao, rate, row in zip(chunk, rates, list(recorded)):
        node, history_pos = _steps(fast, state, node, (ao,), (rate,), recording, history_pos)
        row[...] = node.errors[:n_o]
    return node, history_pos


def _predictions_of_chunk(raw: np.ndarray, observed: np.ndarray, t: int, state: GradientState,
                          out: np.ndarray) -> None:
    """Pr(o' | h, a_t) = chi - error / alpha_t, restricted to [1e-4, 1] and normalised
    (``observed``: o_t of each step of the chunk)."""
    count = len(observed)
    alphas = state.rate_scale / (state.rate_offset + np.arange(t, t + count, dtype=float))
    values = -raw / alphas[:, None]
    values[np.arange(count), observed] += 1.0
    np.clip(values, PROBABILITY_MIN, PROBABILITY_MAX, out=values)
    np.divide(values, values.sum(axis=1, keepdims=True), out=out)


def _tally(fast: FastTables, state: GradientState, start_code: int, start_pos: int, codes: np.ndarray) -> None:
    """Add one use to the completion entry of every (window, pos) the run stepped through
    (``codes``: the run's pair codes)."""
    lags, base = state.lags, fast.base
    codes = np.asarray(codes, dtype=np.int64)
    earlier: list[int] = []  # the starting window's pair codes, oldest first
    code = start_code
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
        fast.table.entry(decode_window(key // lags, state), key % lags).uses += int(counts[key])
