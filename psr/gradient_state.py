"""The typed state the gradient PSR's step functions share (psr.gradient, gradient_step,
gradient_tables, gradient_fast): one object per core set, so no module reaches into another's private names.

The store holds the parameters and the ring of recent states in one array so that one
gather fetches both (psr.gradient_fast): rows 0..n_ext-1 are [m_x | 1] (column k is a
marker, 1 in every parameter row); then each of the L ring slots holds p(Q | h) twice, with
marker 0 and 1, so a gathered (m_x, p) pair carries the outcome chi of x in the product of
its markers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from psr.sequences import Test

Window = tuple[tuple[int, int], ...]
"""The last (up to L) action-observation pairs, oldest first."""


@dataclass(slots=True, eq=False)
class GradientState:
    """Layout of one core set (fixed) and the learner's position in its sequence (moving)."""

    # layout: fixed while Q is
    n_actions: int
    n_observations: int
    core_tests: list[Test]
    extension_tests: list[Test]
    lags: int  # L: the longest extension test
    rate_scale: float
    rate_offset: float
    history_limit: int
    by_actions: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]]  # actions -> (extension rows, observation codes)
    core_by_actions: dict[tuple[int, ...], np.ndarray]  # actions -> core tests with them
    store: np.ndarray  # (n_ext + 2 L, k + 1): parameters, then the ring (module docstring)
    # moving: where the learner is
    state: np.ndarray  # (k,) p(Q | h)
    window: Window = ()
    weights: tuple[float, ...] = ()  # importance weight of each step of the window
    pos: int = 0  # ring slot of the next state
    steps: int = 0  # learning steps since the start (the t of alpha_t)
    history: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (limit, k) recent states
    history_pairs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (limit,) pair of each
    history_rows: int = 0
    history_pos: int = 0
    # views of ``store`` (rebuilt by make_views, never copied)
    parameters: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (n_ext, k)
    ring_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 0)))  # (L, 2, k + 1)
    ring: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (L, k) marker-0 copies

    @property
    def k(self) -> int:
        return len(self.core_tests)

    @property
    def n_extension(self) -> int:
        return len(self.extension_tests)

    @property
    def base(self) -> int:
        """|A| |O|: the number of distinct pairs."""
        return self.n_actions * self.n_observations

    def make_views(self) -> None:
        """The views of ``store`` (after construction, copying or unpickling)."""
        k, n_ext = self.k, self.n_extension
        self.parameters = self.store[:n_ext, :k]
        self.ring_pairs = self.store[n_ext:].reshape(self.lags, 2, k + 1)
        self.ring = self.ring_pairs[:, 0, :k]

    def block(self, a: int, o: int) -> np.ndarray:
        """[m_ao ; M_ao^T] rows of the pair (a view).  # (k + 1, k)"""
        first = (a * self.n_observations + o) * (self.k + 1)
        return self.parameters[first : first + self.k + 1]

    def set_ring(self, slot: int, state: np.ndarray) -> None:
        """Store p(Q | h) in ring slot ``slot`` (both marker copies)."""
        self.ring_pairs[slot, :, :-1] = state

    def record(self, state: np.ndarray, pair: int) -> None:
        """Append a state and the pair a |O| + o that led to it to the prediction history
        (a ring of ``history_limit`` rows)."""
        self.history[self.history_pos] = state
        self.history_pairs[self.history_pos] = pair
        self.history_pos = self.history_pos + 1 if self.history_pos + 1 < self.history_limit else 0
        if self.history_rows < self.history_limit:
            self.history_rows += 1

    def rate(self, t: int) -> float:
        """alpha_t = scale / (offset + t) (paper III-C)."""
        return self.rate_scale / (self.rate_offset + t)

    def __getstate__(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__ if name not in ("parameters", "ring_pairs", "ring")}

    def __setstate__(self, values: dict[str, Any]) -> None:
        for name, value in values.items():
            setattr(self, name, value)
        self.make_views()
