"""Spectral (transformed-PSR) learning from one long trajectory, behind the online interface.

The learner follows the TPSR / spectral-PSR construction (Rosencrantz, Gordon and Thrun
2004; Boots, Siddiqi and Gordon 2010) with *suffix histories* so that a single trajectory
without resets suffices:

- history features phi_H(tau): a constant 1, indicators of the last 1..``history_length``
  action-observation pairs before step tau and, if ``observation_history_length`` > 0, of
  the last that many observations alone (default: 4 where |O|^4 <= 10^4). This longer
  memory is cheap and matters: on cheese.95 the side of the maze a corridor was entered
  from is invisible in 2-pair suffixes (the population P_TH then has rank 10, not 11), and
  the observation window brings the MSE from 1.9e-3 to 4e-4; optionally (``refinements``) the
  state of a previous fit as real-valued features; features seen fewer than ``min_count``
  times are dropped;
- tests T: every test of length 1..``test_length``; the indicator that test t succeeds at tau
  is importance-weighted by 1 / prod pi(a) of its actions (the behaviour policy; uniform
  1 / |A| unless ``update`` is told the probability), so it estimates Pr(t | h) whatever
  the (blind) policy;
- P_TH = E[w phi_T phi_H^T], P_TaoH[ao] = E[w_ao phi_T(tau + 1) phi_H(tau)^T], P_H = E[phi_H];
- U = the top ``rank`` left singular vectors of P_TH (rows and columns scaled by
  1 / sqrt(frequency) first; computed from the Gram matrix's leading eigenvectors); with
  S = (U^T P_TH)^+:
  B_ao = U^T P_TaoH[ao] S,  b_inf^T = P_H^T S,  b_* = U^T P_T (the state of the average
  history, used at the start and after a reset).

Pr(o | h, a) = b_inf^T B_ao b_h; the state moves as b_{hao} = B_ao b_h / (b_inf^T B_ao b_h).
Predictions are made valid probabilities by clipping negatives to 0 and renormalising over
o (uniform if nothing is left); a state whose normaliser is not positive is replaced by b_*.
Counting is vectorised (window codes + bincount / scipy.sparse), so refitting on 10^6 steps
takes about a second. Used online, the learner keeps the sequence and refits on a doubling
schedule (after ``first_fit``, 2 ``first_fit``, 4 ``first_fit``, ... steps), re-filtering the
last ``warmup`` steps from b_* after each refit; before the first fit it predicts uniformly.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.symbols import pair_code, window_codes
from psr.tests import Test


class SpectralPSR(OnlineLearner):
    """Spectral PSR over tests up to ``test_length`` and suffix histories up to ``history_length``.

    ``rank``: the PSR dimension; ``None`` chooses it from the data (singular values of the
    normalised P_TH above its sampling-noise level, see :meth:`_choose_rank`).
    """

    def __init__(self, n_actions: int, n_observations: int, rank: int | None = None, test_length: int = 2,
                 history_length: int = 2, first_fit: int = 1000, warmup: int = 200,
                 max_rank: int = 100, refinements: int = 0, min_count: int = 0,
                 observation_history_length: int | None = None) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"need at least one action and observation, got {n_actions}, {n_observations}")
        if rank is not None and rank < 1:
            raise PSRError(f"rank must be at least 1, got {rank}")
        if test_length < 1 or history_length < 1:
            raise PSRError(f"test_length and history_length must be at least 1, got {test_length}, {history_length}")
        n_pairs = n_actions * n_observations
        if n_pairs ** max(test_length, history_length) > 200_000:
            raise PSRError(f"{n_pairs} pairs to length {max(test_length, history_length)} is too many tests/histories")
        if refinements < 0:
            raise PSRError(f"refinements must be non-negative, got {refinements}")
        if first_fit < 1 or warmup < 0:
            raise PSRError(f"first_fit must be >= 1 and warmup >= 0, got {first_fit}, {warmup}")
        self.n_actions = n_actions
        self.n_observations = n_observations
        self.rank = rank
        self.test_length = test_length
        self.history_length = history_length
        self.first_fit = first_fit
        self.warmup = warmup
        self.max_rank = max_rank
        self.refinements = refinements
        self.min_count = min_count
        if observation_history_length is None:  # default: 4 observations where that is cheap
            observation_history_length = 4 if n_observations**4 <= 10_000 else 0
        if observation_history_length < 0 or n_observations ** observation_history_length > 200_000:
            raise PSRError(f"observation_history_length {observation_history_length} is negative or too long")
        self.observation_history_length = observation_history_length
        self._lag = max(history_length, observation_history_length)
        n_tests = sum(n_pairs**length for length in range(1, test_length + 1))
        if n_tests * self._n_history_indicators() > 30_000_000:
            raise PSRError(f"{n_tests} tests x {self._n_history_indicators()} history features is too large; "
                           "use shorter tests or histories")
        self._pairs: list[int] = []
        self._weights: list[float] = []  # 1 / Pr(a_t) under the behaviour policy
        self._next_fit = first_fit
        self.rank_: int | None = None
        self.B_ao_: np.ndarray | None = None  # (A, O, k, k)
        self.b_inf_: np.ndarray | None = None  # (k,)
        self.b_star_: np.ndarray | None = None  # (k,)
        self.singular_values_: np.ndarray | None = None
        self.state_: np.ndarray | None = None  # (k,)
        self.n_fitted_: int = 0

    # ---- batch fitting -------------------------------------------------------------
    def fit(self, actions: np.ndarray, observations: np.ndarray,
            behaviour_probabilities: np.ndarray | None = None) -> SpectralPSR:
        """Fit on one whole trajectory (replacing what was seen) and filter to its end; returns self."""
        actions = np.asarray(actions, dtype=np.int64)
        observations = np.asarray(observations, dtype=np.int64)
        if actions.shape != observations.shape or actions.ndim != 1:
            raise PSRError("actions and observations must be 1-D arrays of the same length")
        if len(actions) and (actions.min() < 0 or actions.max() >= self.n_actions
                             or observations.min() < 0 or observations.max() >= self.n_observations):
            raise PSRError("action or observation index out of range")
        if behaviour_probabilities is None:
            weights = np.full(len(actions), float(self.n_actions))
        else:
            weights = 1.0 / np.asarray(behaviour_probabilities, dtype=float)
        self._pairs = (actions * self.n_observations + observations).tolist()
        self._weights = weights.tolist()
        self._refit()
        self._next_fit = max(self.first_fit, 2 * len(self._pairs))
        return self

    def _refit(self) -> None:
        pairs = np.asarray(self._pairs, dtype=np.int64)
        weights = np.asarray(self._weights, dtype=float)
        if len(pairs) <= self.test_length + self._lag + 1:
            return
        self._estimate(pairs, weights)
        for _ in range(self.refinements):
            self._estimate(pairs, weights, dense=self._filter_states(pairs))
        self.n_fitted_ = len(pairs)
        self.state_ = self.b_star_.copy()
        for pair in pairs[-self.warmup :].tolist() if self.warmup else []:
            self._advance_pair(pair)

    def _filter_states(self, pairs: np.ndarray) -> np.ndarray:
        """The current model's state before every step, from b_* at step 0.  # (N + 1, k)"""
        B, b_inf = self.B_ao_.reshape(-1, self.rank_, self.rank_), self.b_inf_
        states = np.empty((len(pairs) + 1, self.rank_))
        state = self.b_star_.copy()
        states[0] = state
        for t, pair in enumerate(pairs.tolist(), start=1):
            nxt = B[pair] @ state
            normaliser = b_inf @ nxt
            state = nxt / normaliser if normaliser > 1e-12 else self.b_star_.copy()
            states[t] = state
        return states

    def _features(self, pairs: np.ndarray, weights: np.ndarray, n: int) -> tuple[list, list]:
        """Per step tau in [L_h, L_h + n): history feature indices and (test index, weight) per length."""
        base = self.n_actions * self.n_observations
        lh, lt, lag = self.history_length, self.test_length, self._lag
        taus = np.arange(lag, lag + n)
        history_blocks = [np.zeros(n, dtype=np.int64)]  # the constant feature, index 0
        offset = 1
        for length in range(1, lh + 1):
            codes = window_codes(pairs, length, base)
            history_blocks.append(offset + codes[taus - length])
            offset += base**length
        if self.observation_history_length:
            length = self.observation_history_length
            codes = window_codes(pairs % self.n_observations, length, self.n_observations)
            history_blocks.append(offset + codes[taus - length])
        log_w = np.log(weights)
        cumulative = np.concatenate([[0.0], np.cumsum(log_w)])
        tests = []
        offset = 0
        for length in range(1, lt + 1):
            codes = window_codes(pairs, length, base)
            test_index = offset + codes[taus]
            test_weight = np.exp(cumulative[taus + length] - cumulative[taus])
            tests.append((test_index, test_weight))
            offset += base**length
        return history_blocks, tests

    def _estimate(self, pairs: np.ndarray, weights: np.ndarray, dense: np.ndarray | None = None) -> None:
        """Estimate P_TH, P_H, P_T and the projected P_TaoH; set U, B_ao, b_inf, b_*.

        ``dense`` (N + 1, d), optional: extra real-valued history features (the state of a
        previous fit before each step), appended to the suffix indicators as columns.
        """
        base = self.n_actions * self.n_observations
        lh, lt, lag = self.history_length, self.test_length, self._lag
        n_tests = sum(base**length for length in range(1, lt + 1))
        n_ind = self._n_history_indicators()
        n = len(pairs) - lag - lt  # steps tau with a full history and tests starting at tau and tau + 1
        hist, tests = self._features(pairs, weights, n + 1)
        taus = np.arange(lag, lag + n)
        rows = np.concatenate([t[:n] for t, _ in tests for _ in hist])
        cols = np.concatenate([b[:n] for _ in tests for b in hist])
        vals = np.concatenate([w[:n] for _, w in tests for _ in hist])
        P_TH = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(n_tests, n_ind)).toarray() / n
        P_H = np.array([np.bincount(block[:n], minlength=n_ind) for block in hist]).sum(axis=0) / n
        rare = P_H * n < self.min_count  # history features seen too rarely to estimate: dropped
        P_TH[:, rare] = 0.0
        col_scale = np.where(rare, 0.0, 1.0 / np.sqrt(np.maximum(P_H, 1.0 / n)))
        if dense is not None:
            features = dense[taus]  # (n, d)
            test_matrix = scipy.sparse.coo_matrix(
                (np.concatenate([w[:n] for _, w in tests]),
                 (np.concatenate([t[:n] for t, _ in tests]), np.tile(np.arange(n), len(tests)))),
                shape=(n_tests, n)).tocsr()
            P_TH = np.hstack([P_TH, (test_matrix @ features) / n])
            P_H = np.concatenate([P_H, features.mean(axis=0)])
            col_scale = np.concatenate([col_scale, 1.0 / np.sqrt(np.maximum((features**2).mean(axis=0), 1e-12))])
        P_T = np.zeros(n_tests)
        for test_index, test_weight in tests:
            P_T += np.bincount(test_index[:n], weights=test_weight[:n], minlength=n_tests) / n
        # Scaling rows and columns by 1/sqrt of their frequencies makes the SVD weigh rare entries less.
        row_scale = 1.0 / np.sqrt(np.maximum(P_T, 1.0 / n))
        wanted = self.max_rank + 1 if self.rank is None else self.rank + 1
        left, singular = _left_singular(row_scale[:, None] * P_TH * col_scale[None, :], wanted)
        self.singular_values_ = singular
        k = self.rank if self.rank is not None else self._choose_rank(singular, n)
        k = min(k, len(singular), self.max_rank)
        U = row_scale[:, None] * left[:, :k]  # (n_tests, k): projection in the unscaled space
        S = np.linalg.pinv(U.T @ P_TH)  # (n_hist, k)
        # B_ao = U^T P_TaoH[ao] S = sum over tau with pair ao of w U[test(tau + 1)] S^T phi_H(tau) / n,
        # accumulated as (k x m) @ (m x k) products per pair so no (pairs x histories) array is formed.
        past = sum(S[block[:n]] for block in hist)  # (n, k)
        if dense is not None:
            past = past + features @ S[n_ind:]
        pair_now = pairs[lag : lag + n]
        w_now = weights[lag : lag + n]
        order = np.argsort(pair_now, kind="stable")
        bounds = np.searchsorted(pair_now[order], np.arange(base + 1))
        past = past[order]
        B = np.zeros((base, k, k))
        for test_index, test_weight in tests:
            future = U[test_index[1 : n + 1][order]] * (w_now * test_weight[1 : n + 1])[order][:, None]  # (n, k)
            for pair in range(base):
                lo, hi = bounds[pair], bounds[pair + 1]
                if hi > lo:
                    B[pair] += future[lo:hi].T @ past[lo:hi]
        B /= n
        self.B_ao_ = B.reshape(self.n_actions, self.n_observations, k, k)
        self.b_inf_ = P_H @ S
        self.b_star_ = U.T @ P_T
        self.rank_ = k

    def _n_history_indicators(self) -> int:
        base = self.n_actions * self.n_observations
        count = 1 + sum(base**length for length in range(1, self.history_length + 1))
        return count + (self.n_observations**self.observation_history_length if self.observation_history_length else 0)

    def _choose_rank(self, singular: np.ndarray, n: int) -> int:
        """Singular values of the scaled P_TH above the noise level of its entries.

        After scaling, each entry's sampling noise has standard deviation about sqrt(w / n)
        (w the largest importance weight); the spectral norm of such noise is about
        sqrt(w / n) (sqrt(rows) + sqrt(cols)); twice that is the threshold (a margin against
        the heavier tails of count noise). Directions weaker than the noise are dropped, so
        with little data the rank chosen can be below the linear dimension.
        """
        base = self.n_actions * self.n_observations
        rows = sum(base**length for length in range(1, self.test_length + 1))
        cols = self._n_history_indicators()
        weight = float(self.n_actions) ** self.test_length
        noise = 2.0 * np.sqrt(weight / n) * (np.sqrt(rows) + np.sqrt(cols))
        return max(1, int((singular > noise).sum()))

    # ---- the online interface ------------------------------------------------------
    def _pair(self, action: int, observation: int) -> int:
        return pair_code(action, observation, self.n_observations)

    def predict(self, action: int) -> np.ndarray:
        self._check_action(action)
        if self.B_ao_ is None or self.state_ is None:
            return np.full(self.n_observations, 1.0 / self.n_observations)
        raw = (self.B_ao_[action] @ self.state_) @ self.b_inf_  # (O,)
        return _valid_distribution(raw)

    def _advance_pair(self, pair: int) -> None:
        a, o = divmod(pair, self.n_observations)
        nxt = self.B_ao_[a, o] @ self.state_
        normaliser = float(self.b_inf_ @ nxt)
        if not np.isfinite(normaliser) or normaliser <= 1e-12:
            self.state_ = self.b_star_.copy()
        else:
            self.state_ = nxt / normaliser

    def advance(self, action: int, observation: int) -> None:
        """Move the state to h a o without learning (for evaluation on held-out data)."""
        self._check_action(action)
        self._check_observation(observation)
        if self.B_ao_ is not None:
            self._advance_pair(self._pair(action, observation))

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Record (a, o), refit when the doubling schedule says so, then advance the state."""
        self._check_action(action)
        self._check_observation(observation)
        if behaviour_probability is not None and not 0 < behaviour_probability <= 1:
            raise PSRError(f"behaviour_probability must be in (0, 1], got {behaviour_probability}")
        self._pairs.append(self._pair(action, observation))
        self._weights.append(1.0 / behaviour_probability if behaviour_probability else float(self.n_actions))
        if len(self._pairs) >= self._next_fit:
            self._refit()  # includes filtering to the end, this step too
            self._next_fit *= 2
        elif self.B_ao_ is not None:
            self._advance_pair(self._pairs[-1])

    def predict_test(self, test: Test) -> float:
        if not test:
            return 1.0
        if self.B_ao_ is None or self.state_ is None:
            return float(self.n_observations ** -len(test))
        vector = self.state_
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
            vector = self.B_ao_[a, o] @ vector
        return float(np.clip(self.b_inf_ @ vector, 0.0, 1.0))

    def reset_history(self) -> None:
        self.state_ = None if self.b_star_ is None else self.b_star_.copy()


def _left_singular(matrix: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The leading ``count`` left singular vectors and singular values, from the eigenvectors of
    the (rows x rows) Gram matrix (only leading directions are used, where this is accurate)."""
    rows = matrix.shape[0]
    count = min(count, rows)
    gram = matrix @ matrix.T
    eigenvalues, vectors = scipy.linalg.eigh(gram, subset_by_index=[rows - count, rows - 1])
    order = np.argsort(eigenvalues)[::-1]
    return vectors[:, order], np.sqrt(np.maximum(eigenvalues[order], 0.0))


def _valid_distribution(raw: np.ndarray) -> np.ndarray:
    """Clip negatives to 0 and renormalise; uniform if nothing positive (or non-finite) remains."""
    clipped = np.where(np.isfinite(raw), np.maximum(raw, 0.0), 0.0)
    total = clipped.sum()
    if total <= 0:
        return np.full(len(raw), 1.0 / len(raw))
    return clipped / total
