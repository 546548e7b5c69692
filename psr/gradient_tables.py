"""Which extension tests a lag window completes: the index tables of the gradient PSR.

At step t every extension test x whose action sequence equals the last |x| actions is
completed (paper III-C); its outcome chi is whether the last |x| observations match x's.
:func:`action_groups` groups the extension rows and the core tests by action sequence once
per core set; :class:`CompletionTable` builds (and caches) one :class:`CompletionEntry` per
(window, ring position) for the step to use, and counts how often each was used (the
execution counts of the core tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from psr.gradient_state import GradientState, Window
from psr.symbols import sequence_code
from psr.sequences import Test

CACHE_LIMIT = 4096  # completion entries kept (windows x ring positions)


def action_groups(
    extension_tests: Sequence[Test], core: Sequence[Test], n_observations: int
) -> tuple[dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]], dict[tuple[int, ...], np.ndarray]]:
    """Per action sequence: (the extension rows with it, their observation codes), and the
    core tests with it (so a completed window's entry is a few array operations)."""
    grouped: dict[tuple[int, ...], tuple[list[int], list[int]]] = {}
    for row, x in enumerate(extension_tests):
        rows, codes = grouped.setdefault(tuple(a for a, _ in x), ([], []))
        rows.append(row)
        codes.append(sequence_code([o for _, o in x], n_observations))
    by_actions = {key: (np.array(r, dtype=np.intp), np.array(c)) for key, (r, c) in grouped.items()}
    core_grouped: dict[tuple[int, ...], list[int]] = {}
    for i, q in enumerate(core):
        core_grouped.setdefault(tuple(a for a, _ in q), []).append(i)
    return by_actions, {key: np.array(v, dtype=np.intp) for key, v in core_grouped.items()}


@dataclass(slots=True, eq=False)
class CompletionEntry:
    """What one (window, ring position) completes; rows newest-lag first."""

    rows: np.ndarray  # (n,) extension rows completed
    slots: np.ndarray  # (n,) ring slot of each row's start state
    lags: np.ndarray  # (n,) how many steps before the newest each row started
    chi: np.ndarray  # (n,) outcome of each row (1.0 if its observations match)
    first: int  # store row of m_ao for the newest pair (the state update's rows follow)
    core_hits: np.ndarray  # core tests whose action sequence was just executed
    gather: np.ndarray  # (2 n,) psr.gradient_fast's gather: rows, then the ring copy marked chi
    uses: int = 0  # steps that used this entry (for the execution counts)


class CompletionTable:
    """The cached entries of one core set, at most ``CACHE_LIMIT`` of them (large alphabets),
    and the execution counts of the entries dropped when the cache was cleared."""

    def __init__(self, state: GradientState) -> None:
        self.state = state
        self.entries: dict[tuple[Window, int], CompletionEntry] = {}
        self.dropped_executions = np.zeros(state.k)

    def executions(self) -> np.ndarray:
        """How many times each core test's action sequence was executed.  # (k,)"""
        counts = self.dropped_executions.copy()
        for entry in self.entries.values():
            counts[entry.core_hits] += entry.uses
        return counts

    def entry(self, window: Window, pos: int) -> CompletionEntry:
        """The entry of (window, ring position), made on first use."""
        found = self.entries.get((window, pos))
        if found is not None:
            return found
        if len(self.entries) >= CACHE_LIMIT:  # keep memory bounded
            self.dropped_executions = self.executions()
            self.entries.clear()
        state = self.state
        n = len(window)
        actions = tuple(a for a, _ in window)
        observations = [o for _, o in window]
        rows, slots, lags, chi, core_hits = [], [], [], [], []
        for lag in range(n):
            found_rows = state.by_actions.get(actions[n - 1 - lag :])
            if found_rows is not None:
                group, codes = found_rows
                rows.append(group)
                slots.append(np.full(group.size, (pos - 1 - lag) % state.lags, dtype=np.intp))
                lags.append(np.full(group.size, lag, dtype=np.intp))
                chi.append((codes == sequence_code(observations[n - 1 - lag :], state.n_observations)).astype(float))
            hits = state.core_by_actions.get(actions[n - 1 - lag :])
            if hits is not None:
                core_hits.append(hits)
        a, o = window[-1]
        empty = np.zeros(0, dtype=np.intp)
        all_rows = np.concatenate(rows) if rows else empty
        all_slots = np.concatenate(slots) if slots else empty
        all_chi = np.concatenate(chi) if chi else np.zeros(0)
        # the gather of psr.gradient_fast: rows, then the ring copy of each start state whose
        # marker is the row's outcome chi (store row n_ext + 2 slot + chi)
        ring_rows = state.n_extension + 2 * all_slots + all_chi.astype(np.intp)
        entry = CompletionEntry(
            rows=all_rows, slots=all_slots, lags=np.concatenate(lags) if lags else empty, chi=all_chi,
            first=(a * state.n_observations + o) * (state.k + 1),
            core_hits=np.concatenate(core_hits) if core_hits else empty,
            gather=np.concatenate([all_rows, ring_rows]),
        )
        self.entries[(window, pos)] = entry
        return entry
