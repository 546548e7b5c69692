"""A PSR of an interaction stream estimated online from suffix-history counts.

For human-human data (paper III-C) player 1's "actions" are a person's behaviour, chosen in
reaction to the partner, not a policy blind to the history; so the stream is modelled as one
process over the |A| |O| pairs sigma = (a, o), and Pr(o | h, a) = Pr(a o | h) / Pr(a | h).
A test is a sequence of pairs and Pr(q | h) the probability that the next |q| pairs are q.

Estimation (Wolfe, James and Singh 2005, "learning PSRs without reset": rows of the
system-dynamics matrix D of II-B indexed by *suffix histories* of one long sequence):

- histories H: the empty history and every suffix of up to ``max_history_length`` pairs
  seen at least ``min_count`` times (suffix-closed: a history is kept only with its parent,
  the history one pair shorter);
- entries D(h, q) = (#(h q) + s D(parent(h), q)) / (#h + s): counts shrunk towards the
  parent's estimate with prior strength s = ``prior_strength`` (hierarchical Dirichlet
  smoothing, as in interpolated context models), so long, rare suffixes borrow from shorter
  ones instead of being dropped or trusted; the root shrinks towards |A O|^-|q|;
- tests T: every test up to ``max_test_length``; core tests Q by discovery (II-B, pivoted
  QR with the noise threshold of :mod:`psr.discovery` from the binomial standard errors of
  the entries, scaled by ``noise_factor``);
- parameters m_sigma, M_sigma by least squares over the histories, weighted by their counts:
  D(h, Q) m_sigma ~ D(h, sigma), D(h, Q) M_sigma[:, i] ~ D(h, sigma q_i) (II-A).

State: ``state="suffix"`` (default) estimates p(Q | h) at every step as the row of the
longest kept suffix of h; ``state="propagated"`` runs the linear PSR update of II-A,
p(Q | h sigma) = p^T M_sigma / p^T m_sigma, from the state at the last refit. A PSR fitted
to 10^3 steps drifts when propagated (measured in docs/paper-departures.md), which is why the
suffix estimate is the default. The model is refitted from all past counts every
``refit_every`` steps after ``first_fit`` steps (strictly online: only the past is used).

When ``max_history_length`` is a tuple of candidates, one model per candidate is kept and the
learner predicts with the one whose predictions had the lowest log-loss over the steps seen
so far (prequential model selection: chosen from the data, never from data to come).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from psr.discovery import DiscoveryResult, discover_core_tests
from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.linear import PROBABILITY_MIN
from psr.sequences import Test

STATES = ("suffix", "propagated")


@dataclass
class _Model:
    """One fitted model: kept histories, their state rows, parameters over the core tests."""

    max_history: int
    rows: dict[tuple[int, int], np.ndarray]  # (length, code) -> p(Q | h)  # (k,)
    m: np.ndarray  # (n_pairs, k): m_sigma
    M: np.ndarray  # (n_pairs, k, k): column i is m_{sigma q_i}
    core: list[tuple[int, int]]  # core tests as (length, code)
    discovery: DiscoveryResult | None
    n_histories: int


class _Counter:
    """Counts of every window of one sequence, by length (sorted codes and their counts)."""

    def __init__(self, symbols: np.ndarray, base: int) -> None:
        self.symbols, self.base = symbols, base
        self._tables: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def table(self, length: int, drop_last: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(codes, counts) of windows of ``length`` that end at least ``drop_last`` steps before the end."""
        key = (length, drop_last)
        if key not in self._tables:
            symbols = self.symbols[: self.symbols.size - drop_last] if drop_last else self.symbols
            if symbols.size < length:
                codes = np.zeros(0, dtype=np.int64)
            else:  # window t read as a base-|pairs| number, first symbol most significant
                powers = self.base ** np.arange(length - 1, -1, -1, dtype=np.int64)
                codes = np.lib.stride_tricks.sliding_window_view(symbols, length) @ powers
            self._tables[key] = np.unique(codes, return_counts=True)
        return self._tables[key]

    def count(self, length: int, codes: np.ndarray, drop_last: int = 0) -> np.ndarray:
        """How often each code occurs as a window of ``length``.  # codes.shape"""
        if length == 0:
            return np.full(codes.shape, max(self.symbols.size - drop_last, 0), dtype=np.int64)
        keys, counts = self.table(length, drop_last)
        if keys.size == 0:
            return np.zeros(codes.shape, dtype=np.int64)
        where = np.minimum(np.searchsorted(keys, codes), keys.size - 1)
        return np.where(keys[where] == codes, counts[where], 0)


class SuffixHistoryPSR(OnlineLearner):
    """Online PSR of the pair process from suffix-history counts (see the module docstring)."""

    def __init__(
        self,
        n_actions: int = 2,
        n_observations: int = 2,
        max_history_length: int | Sequence[int] = (1, 3, 6, 10),
        max_test_length: int = 2,
        prior_strength: float = 8.0,
        min_count: int = 2,
        noise_factor: float = 1.0,
        first_fit: int = 20,
        refit_every: int = 50,
        state: str = "suffix",
    ) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"suffix PSR: need at least one action and one observation, got {n_actions}, {n_observations}")
        lengths = (max_history_length,) if isinstance(max_history_length, int) else tuple(max_history_length)
        n_pairs = n_actions * n_observations
        if not lengths or any(int(L) != L or L < 0 for L in lengths) or n_pairs ** (max(lengths) + max_test_length) >= 2**62:
            raise PSRError(f"suffix PSR: max_history_length must be whole numbers >= 0 (and codes must fit 64 bits), got {max_history_length!r}")
        if not 1 <= max_test_length <= 4:
            raise PSRError(f"suffix PSR: max_test_length must be 1..4, got {max_test_length}")
        if not prior_strength > 0 or min_count < 1 or not noise_factor > 0:
            raise PSRError("suffix PSR: prior_strength and noise_factor must be positive, min_count at least 1")
        if first_fit < 2 or refit_every < 1:
            raise PSRError(f"suffix PSR: first_fit must be >= 2 and refit_every >= 1, got {first_fit}, {refit_every}")
        if state not in STATES:
            raise PSRError(f"suffix PSR: state must be one of {', '.join(STATES)}, got {state!r}")
        self.n_actions = int(n_actions)
        self.n_observations = int(n_observations)
        self.max_history_length = lengths if len(lengths) > 1 else int(lengths[0])
        self.max_test_length = int(max_test_length)
        self.prior_strength = float(prior_strength)
        self.min_count = int(min_count)
        self.noise_factor = float(noise_factor)
        self.first_fit = int(first_fit)
        self.refit_every = int(refit_every)
        self.state = state
        self._lengths = tuple(int(L) for L in lengths)
        self._n_pairs = n_pairs
        self._tests = [(length, code) for length in range(1, self.max_test_length + 1) for code in range(n_pairs**length)]
        self._pairs: list[int] = []
        self._models: list[_Model | None] = [None] * len(self._lengths)
        self._states: list[np.ndarray | None] = [None] * len(self._lengths)
        self._losses = np.zeros(len(self._lengths))  # cumulative log-loss of each candidate
        self._next_fit = self.first_fit
        self.n_steps_ = 0
        self.n_fits_ = 0

    # ------------------------------------------------------------------------ fitting
    def _estimate(self, counter: _Counter, max_history: int, tests: list[tuple[int, int]]) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
        """Kept histories, shrunk D over ``tests`` and the history counts.  # (H, n_tests), (H,)"""
        base, s = self._n_pairs, self.prior_strength
        lengths = np.array([length for length, _ in tests])
        codes = np.array([code for _, code in tests], dtype=np.int64)
        n_total = counter.symbols.size
        root = np.zeros(len(tests))
        for k in np.unique(lengths).tolist():
            hits = counter.count(k, codes[lengths == k])
            root[lengths == k] = (hits + s * float(base) ** -k) / (max(n_total - k + 1, 0) + s)
        histories: list[tuple[int, int]] = [(0, 0)]
        rows = [root]
        counts = [float(n_total)]
        level_codes = np.zeros(1, dtype=np.int64)
        level_rows = root[None, :]
        for length in range(1, max_history + 1):
            candidates = (np.arange(base, dtype=np.int64)[:, None] * base ** (length - 1) + level_codes[None, :]).ravel()
            parents = np.tile(np.arange(level_codes.size), base)
            seen = counter.count(length, candidates)
            keep = seen >= self.min_count
            if not np.any(keep):
                break
            candidates, parents = candidates[keep], parents[keep]
            table = np.zeros((candidates.size, len(tests)))
            for k in np.unique(lengths):
                k = int(k)
                columns = np.flatnonzero(lengths == k)
                joint = candidates[:, None] * base**k + codes[columns][None, :]
                hits = counter.count(length + k, joint)
                trials = counter.count(length, candidates, drop_last=k).astype(float)
                table[:, columns] = (hits + s * level_rows[parents][:, columns]) / (trials[:, None] + s)
            histories += [(length, int(c)) for c in candidates]
            rows.append(table)
            counts += counter.count(length, candidates).astype(float).tolist()
            level_codes, level_rows = candidates, table
        return histories, np.vstack([r if r.ndim == 2 else r[None, :] for r in rows]), np.array(counts)

    def _fit_one(self, histories: list[tuple[int, int]], matrix: np.ndarray, counts: np.ndarray, max_history: int,
                 counter: _Counter) -> _Model:
        """Discovery and regression on the rows of histories up to ``max_history`` pairs long."""
        base = self._n_pairs
        keep = np.array([length <= max_history for length, _ in histories])
        histories = [h for h, k in zip(histories, keep) if k]
        matrix, counts = matrix[keep], counts[keep]
        error = np.sqrt(np.clip(matrix * (1 - matrix), 1e-8, None) / (counts[:, None] + self.prior_strength))
        try:
            discovery = discover_core_tests(matrix, [self._as_test(q) for q in self._tests], "qr", standard_error=error,
                                            noise_factor=self.noise_factor)
            core_index = discovery.indices
        except PSRError:
            discovery, core_index = None, []
        if not core_index:
            core_index = list(range(base))  # nothing above noise: the one-step tests
        core = [self._tests[i] for i in core_index]
        position = {q: i for i, q in enumerate(self._tests)}
        extensions = [(1, sigma) for sigma in range(base)]
        extensions += [(length + 1, sigma * base**length + code) for sigma in range(base) for length, code in core]
        missing = [x for x in extensions if x not in position]
        if missing:  # extensions longer than the candidate tests: estimate them too
            extra_histories, extra, _ = self._estimate(counter, max_history, missing)
            assert extra_histories == histories
            position.update({x: matrix.shape[1] + j for j, x in enumerate(missing)})
            matrix = np.hstack([matrix, extra])
        states = matrix[:, core_index]  # (H, k)
        targets = matrix[:, [position[x] for x in extensions]]  # (H, n_x)
        weighted = states * counts[:, None]
        gram = states.T @ weighted  # weighted least squares by the normal equations (k is small)
        ridge = 1e-9 * max(float(np.trace(gram)), 1e-300) * np.eye(len(core))
        solution = np.linalg.solve(gram + ridge, weighted.T @ targets)  # (k, n_x)
        k = len(core)
        m = solution[:, :base].T.copy()  # (n_pairs, k)
        M = np.stack([solution[:, base + sigma * k : base + (sigma + 1) * k] for sigma in range(base)])  # (n_pairs, k, k)
        return _Model(max_history, {h: states[i] for i, h in enumerate(histories)}, m, M, core, discovery, len(histories))

    def _as_test(self, test: tuple[int, int]) -> Test:
        length, code = test
        symbols = []
        for _ in range(length):
            code, sigma = divmod(code, self._n_pairs)
            symbols.append(sigma)
        return tuple(divmod(sigma, self.n_observations) for sigma in reversed(symbols))

    def _refit(self) -> None:
        counter = _Counter(np.asarray(self._pairs, dtype=np.int64), self._n_pairs)
        histories, matrix, counts = self._estimate(counter, max(self._lengths), self._tests)  # shared by every candidate
        for i, max_history in enumerate(self._lengths):
            model = self._fit_one(histories, matrix, counts, max_history, counter)
            self._models[i] = model
            if self.state == "propagated":
                self._states[i] = self._suffix_state(model)
        self.n_fits_ += 1

    # ---------------------------------------------------------------------- prediction
    def _suffix_state(self, model: _Model) -> np.ndarray:
        """p(Q | h) of the longest kept suffix of the current history.  # (k,)"""
        pairs, base = self._pairs, self._n_pairs
        state, code = model.rows[(0, 0)], 0
        for length in range(1, min(model.max_history, len(pairs)) + 1):
            code += pairs[-length] * base ** (length - 1)
            row = model.rows.get((length, code))
            if row is None:
                break
            state = row
        return state

    def _state_of(self, i: int) -> np.ndarray:
        model = self._models[i]
        assert model is not None
        if self.state == "propagated" and self._states[i] is not None:
            return self._states[i]  # type: ignore[return-value]
        return self._suffix_state(model)

    def _joint(self, i: int, state: np.ndarray) -> np.ndarray:
        """Pr(a o | h) for every pair, clipped to [1e-4, 1].  # (n_pairs,)"""
        joint: npt.NDArray[np.float64] = np.clip(self._models[i].m @ state, PROBABILITY_MIN, 1.0)  # type: ignore[union-attr]
        return joint

    def _best(self) -> int:
        return int(np.argmin(self._losses))

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) = Pr(a o | h) / sum_o' Pr(a o' | h); uniform before the first fit.  # (n_observations,)"""
        self._check_action(action)
        i = self._best()
        if self._models[i] is None:
            return np.full(self.n_observations, 1.0 / self.n_observations)
        joint = self._joint(i, self._state_of(i))
        values = joint[action * self.n_observations : (action + 1) * self.n_observations]
        probabilities: npt.NDArray[np.float64] = values / values.sum()
        return probabilities

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Score every candidate on (a, o), record the pair, advance and refit when due."""
        self._check_action(action)
        self._check_observation(observation)
        sigma = int(action) * self.n_observations + int(observation)
        for i, model in enumerate(self._models):
            if model is None:
                continue
            joint = self._joint(i, self._state_of(i))
            row = joint[action * self.n_observations : (action + 1) * self.n_observations]
            self._losses[i] -= float(np.log(joint[sigma] / row.sum()))
        self._advance_states(sigma)
        self._pairs.append(sigma)
        self.n_steps_ += 1
        if self.n_steps_ >= self._next_fit:
            self._refit()
            self._next_fit += self.refit_every

    def advance(self, action: int, observation: int) -> None:
        """Not supported: the state is read from the suffix of the learned sequence itself."""
        raise PSRError("suffix PSR: advancing without learning is not supported (its state is the history's suffix)")

    def _advance_states(self, sigma: int) -> None:
        if self.state != "propagated":
            return
        for i, model in enumerate(self._models):
            state = self._states[i]
            if model is None or state is None:
                continue
            denominator = max(float(model.m[sigma] @ state), PROBABILITY_MIN)
            self._states[i] = np.clip(state @ model.M[sigma] / denominator, PROBABILITY_MIN, 1.0)

    def predict_test(self, test: Test) -> float:
        """Pr(o_1 .. o_n | h, a_1 .. a_n): the product of one-step conditionals along the test,
        the state moved by the linear PSR update of II-A (the suffix state for the first step)."""
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
        i = self._best()
        model = self._models[i]
        if model is None:
            return float(self.n_observations ** -len(test))
        state, probability = self._state_of(i), 1.0
        for a, o in test:
            joint = self._joint(i, state)
            row = joint[a * self.n_observations : (a + 1) * self.n_observations]
            probability *= float(joint[a * self.n_observations + o] / row.sum())
            sigma = a * self.n_observations + o
            state = np.clip(state @ model.M[sigma] / max(float(model.m[sigma] @ state), PROBABILITY_MIN), PROBABILITY_MIN, 1.0)
        return probability

    def reset_history(self) -> None:
        """Not supported: the learner models one long sequence (suffix histories need no reset)."""
        raise PSRError("suffix PSR: one long sequence only (suffix histories need no reset)")

    # -------------------------------------------------------------------- read-outs
    @property
    def candidate_tests(self) -> list[Test]:
        """Every test discovery chooses the core tests from (all tests up to ``max_test_length``)."""
        return [self._as_test(q) for q in self._tests]

    @property
    def core_tests_(self) -> list[Test]:
        """Core tests of the model in use (empty before the first fit)."""
        model = self._models[self._best()]
        return [] if model is None else [self._as_test(q) for q in model.core]

    @property
    def chosen_history_length_(self) -> int:
        """The longest suffix of the model in use (prequential choice among the candidates)."""
        return self._lengths[self._best()]

    @property
    def n_histories_(self) -> int:
        model = self._models[self._best()]
        return 0 if model is None else model.n_histories
