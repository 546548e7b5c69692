"""Which extension tests a lag window completes: the index tables of the gradient PSR.

At step t every extension test x whose action sequence equals the last |x| actions is
completed (paper III-C); its outcome chi is whether the last |x| observations match x's.
These tables group the extension rows and the core tests by action sequence once per core
set, and build (and cache) one *entry* per (window, ring position) for the step to use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from psr.tests import Test

if TYPE_CHECKING:  # pragma: no cover
    from psr.gradient import GradientPSR

CACHE_LIMIT = 4096  # completion entries kept (windows x ring positions)


def symbol_code(symbols: Sequence[int], base: int) -> int:
    """A symbol sequence as one base-``base`` integer."""
    code = 0
    for symbol in symbols:
        code = code * base + int(symbol)
    return code


def action_groups(
    extension_tests: Sequence[Test], core: Sequence[Test], n_observations: int
) -> tuple[dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]], dict[tuple[int, ...], np.ndarray]]:
    """Per action sequence: (the extension rows with it, their observation codes), and the
    core tests with it (so a completed window's entry is a few array operations)."""
    grouped: dict[tuple[int, ...], tuple[list[int], list[int]]] = {}
    for row, x in enumerate(extension_tests):
        rows, codes = grouped.setdefault(tuple(a for a, _ in x), ([], []))
        rows.append(row)
        codes.append(symbol_code([o for _, o in x], n_observations))
    by_actions = {key: (np.array(r, dtype=np.intp), np.array(c)) for key, (r, c) in grouped.items()}
    core_grouped: dict[tuple[int, ...], list[int]] = {}
    for i, q in enumerate(core):
        core_grouped.setdefault(tuple(a for a, _ in q), []).append(i)
    return by_actions, {key: np.array(v, dtype=np.intp) for key, v in core_grouped.items()}


def completion_entry(learner: GradientPSR, window: tuple[tuple[int, int], ...], pos: int) -> list:
    """The cached entry of (window, ring position), made on first use: [rows of every extension
    test completed by ``window`` (newest last), their ring slots, lags, outcomes chi, the first
    row of the state update, the core tests whose action sequence was just executed, a use
    count, the fast path's gather index]."""
    entry = learner._completion_cache.get((window, pos))
    if entry is not None:
        return entry
    if len(learner._completion_cache) >= CACHE_LIMIT:  # large alphabets: keep memory bounded
        learner._executions = learner.executions_
        learner._completion_cache.clear()
    n = len(window)
    actions = tuple(a for a, _ in window)
    observations = [o for _, o in window]
    rows, slots, lags, chi, core_hits = [], [], [], [], []
    for lag in range(n):
        found = learner._by_actions.get(actions[n - 1 - lag :])
        if found is not None:
            group, codes = found
            rows.append(group)
            slots.append(np.full(group.size, (pos - 1 - lag) % learner._lags, dtype=np.intp))
            lags.append(np.full(group.size, lag, dtype=np.intp))
            chi.append((codes == symbol_code(observations[n - 1 - lag :], learner.n_observations)).astype(float))
        hits = learner._core_by_actions.get(actions[n - 1 - lag :])
        if hits is not None:
            core_hits.append(hits)
    a, o = window[-1]
    k = len(learner.core_tests_)
    first = (a * learner.n_observations + o) * (k + 1)
    empty = np.zeros(0, dtype=np.intp)
    entry = [
        np.concatenate(rows) if rows else empty,
        np.concatenate(slots) if slots else empty,
        np.concatenate(lags) if lags else empty,
        np.concatenate(chi) if chi else np.zeros(0),
        first,
        np.concatenate(core_hits) if core_hits else empty,
        0,  # how many steps used this entry (for the execution counts)
    ]
    # the gather of psr.gradient_fast: rows, then the ring copy of each start state whose
    # marker is the row's outcome chi (store row n_ext + 2 slot + chi)
    ring_rows = len(learner.extension_tests_) + 2 * entry[1] + entry[3].astype(np.intp)
    entry.append(np.concatenate([entry[0], ring_rows]))
    learner._completion_cache[(window, pos)] = entry
    return entry
