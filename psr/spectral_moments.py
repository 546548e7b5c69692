"""The counting and algebra of the spectral PSR (TPSR with suffix histories), as pure functions.

For one configuration (test length, history length, observation window) and a trajectory:

- history features phi_H(tau): a constant 1, indicators of the last 1..L_h pairs, and (if
  L_o > 0) of the last L_o observations alone; tests T: every test of length 1..L_t, whose
  success indicator is importance-weighted by 1 / prod pi(a) (an estimate of Pr(t | h)
  whatever the blind behaviour policy);
- P_TH = E[w phi_T phi_H^T], P_H = E[phi_H], P_T = E[w phi_T] and the projected
  P_TaoH[ao] = E[w_ao phi_T(tau + 1) phi_H(tau)^T];
- M = D_r P_TH D_c with D_r, D_c = 1 / sqrt(frequency) of rows and columns (rare entries
  weigh less); L, Sigma its leading left singular vectors and values (from the Gram matrix);
  U = D_r L (the projection of tests), S = D_c M^T L Sigma^-2 (a right inverse of U^T P_TH:
  U^T P_TH S = I; the pseudo-inverse in the scaled history space);
- B_ao = U^T P_TaoH[ao] S, b_inf^T = P_H^T S, b_* = U^T P_T.

Every column of U and S belongs to one singular direction, so the model of rank r is the
leading r x r block of the model of rank K >= r (:meth:`SpectralModel.truncate`): one
estimate serves every rank the model selection tries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from psr.exceptions import PSRError


@dataclass(frozen=True)
class Config:
    """Lengths of the tests, the pair histories and the observation-only history window."""

    test_length: int
    history_length: int
    observation_history_length: int

    @property
    def lag(self) -> int:
        return max(self.history_length, self.observation_history_length)

    def n_tests(self, base: int) -> int:
        return sum(base**length for length in range(1, self.test_length + 1))

    def n_history_features(self, base: int, n_observations: int) -> int:
        count: int = 1 + sum(base**length for length in range(1, self.history_length + 1))
        observation_features: int = n_observations**self.observation_history_length if self.observation_history_length else 0
        return count + observation_features

    def as_dict(self) -> dict[str, int]:
        return {"test_length": self.test_length, "history_length": self.history_length,
                "observation_history_length": self.observation_history_length}


@dataclass(frozen=True)
class SpectralModel:
    """A spectral PSR: Pr(o | h, a) = b_inf^T B_ao b_h, b_hao = B_ao b_h / b_inf^T B_ao b_h."""

    B: np.ndarray  # (A, O, K, K)
    b_inf: np.ndarray  # (K,)
    b_star: np.ndarray  # (K,)
    singular_values: np.ndarray  # of the scaled P_TH, leading first

    @property
    def rank(self) -> int:
        return int(self.b_inf.size)

    def truncate(self, rank: int) -> SpectralModel:
        """The model of a lower rank: the leading blocks (see the module docstring)."""
        r = max(1, min(rank, self.rank))
        return SpectralModel(self.B[:, :, :r, :r].copy(), self.b_inf[:r].copy(), self.b_star[:r].copy(),
                             self.singular_values)



CHUNK = 1 << 18  # steps counted at once: memory stays bounded whatever the sequence's length


def _history_indices(pairs: np.ndarray, taus: np.ndarray, config: Config, base: int,
                     n_observations: int) -> list[np.ndarray]:
    """Per history-feature block, the feature index of each step tau (the constant first)."""
    blocks = [np.zeros(taus.size, dtype=np.int64)]
    offset = 1
    for length in range(1, config.history_length + 1):
        code = np.zeros(taus.size, dtype=np.int64)
        for i in range(length):
            code = code * base + pairs[taus - length + i]
        blocks.append(offset + code)
        offset += base**length
    if config.observation_history_length:
        length = config.observation_history_length
        code = np.zeros(taus.size, dtype=np.int64)
        for i in range(length):
            code = code * n_observations + pairs[taus - length + i] % n_observations
        blocks.append(offset + code)
    return blocks


def _test_indices(pairs: np.ndarray, cumulative: np.ndarray, taus: np.ndarray, config: Config,
                  base: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per test length, (test index, importance weight) of the test starting at each tau."""
    tests = []
    offset = 0
    code = np.zeros(taus.size, dtype=np.int64)
    for length in range(1, config.test_length + 1):
        code = code * base + pairs[taus + length - 1]
        tests.append((offset + code, np.exp(cumulative[taus + length] - cumulative[taus])))
        offset += base**length
    return tests


def estimate(pairs: np.ndarray, weights: np.ndarray, n_actions: int, n_observations: int, config: Config,
             max_rank: int, min_count: int = 0, dense: np.ndarray | None = None) -> SpectralModel:
    """The spectral model of rank <= ``max_rank`` from one trajectory (module docstring).

    ``pairs`` (N,) codes a |O| + o; ``weights`` (N,) 1 / Pr(a_t) under the behaviour policy;
    ``dense`` (N + 1, d), optional: extra real-valued history features (a previous fit's
    states before every step), appended to the indicators as columns. Counting runs over
    pieces of ``CHUNK`` steps, so memory is the matrices plus one piece.
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    base = n_actions * n_observations
    lag = config.lag
    n_tests = config.n_tests(base)
    n_ind = config.n_history_features(base, n_observations)
    n = len(pairs) - lag - config.test_length  # steps tau with a full history and tests at tau and tau + 1
    if n < 2:
        raise PSRError(f"spectral PSR: {len(pairs)} steps are too few for {config}")
    cumulative = np.concatenate([[0.0], np.cumsum(np.log(np.asarray(weights, dtype=float)))])
    n_dense = 0 if dense is None else dense.shape[1]
    P_TH = np.zeros((n_tests, n_ind + n_dense))
    P_H = np.zeros(n_ind + n_dense)
    P_T = np.zeros(n_tests)
    for lo in range(lag, lag + n, CHUNK):
        taus = np.arange(lo, min(lo + CHUNK, lag + n))
        history = _history_indices(pairs, taus, config, base, n_observations)
        tests = _test_indices(pairs, cumulative, taus, config, base)
        rows = np.concatenate([t for t, _ in tests for _ in history])
        cols = np.concatenate([h for _ in tests for h in history])
        vals = np.concatenate([w for _, w in tests for _ in history])
        P_TH[:, :n_ind] += scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(n_tests, n_ind)).toarray()
        for h in history:
            P_H[:n_ind] += np.bincount(h, minlength=n_ind)
        for index, weight in tests:
            P_T += np.bincount(index, weights=weight, minlength=n_tests)
        if dense is not None:
            features = dense[taus]  # (m, d)
            for index, weight in tests:
                P_TH[:, n_ind:] += scipy.sparse.coo_matrix(
                    (weight, (index, np.arange(taus.size))), shape=(n_tests, taus.size)).tocsr() @ features
            P_H[n_ind:] += features.sum(axis=0)
    P_TH /= n
    P_H /= n
    P_T /= n
    rare = np.zeros(n_ind + n_dense, dtype=bool)
    rare[:n_ind] = P_H[:n_ind] * n < min_count  # history features seen too rarely to estimate: dropped
    P_TH[:, rare] = 0.0
    col_scale = np.where(rare, 0.0, 1.0 / np.sqrt(np.maximum(P_H, 1.0 / n)))
    if dense is not None:
        second = np.zeros(n_dense)
        for lo in range(lag, lag + n, CHUNK):
            second += (dense[lo : min(lo + CHUNK, lag + n)] ** 2).sum(axis=0)
        col_scale[n_ind:] = 1.0 / np.sqrt(np.maximum(second / n, 1e-12))
    row_scale = 1.0 / np.sqrt(np.maximum(P_T, 1.0 / n))
    scaled = row_scale[:, None] * P_TH * col_scale[None, :]
    # Only tests and histories that occurred take part in the decomposition (the others' rows
    # and columns are zero, so this is exact); long tests on sparse data stay cheap.
    rows = np.flatnonzero(np.any(scaled != 0.0, axis=1))
    cols = np.flatnonzero(np.any(scaled != 0.0, axis=0))
    if rows.size == 0:
        rows, cols = np.arange(1), np.arange(1)
    occurring = scaled[np.ix_(rows, cols)]
    left, singular = leading_left_singular(occurring, max_rank + 1)
    usable = int(np.count_nonzero(singular > 1e-10 * max(singular[0], 1e-300)))
    k = max(1, min(max_rank, usable, left.shape[1]))
    sigma = np.maximum(singular[:k], 1e-300)
    left_k = np.zeros((n_tests, k))
    left_k[rows] = left[:, :k]
    U = row_scale[:, None] * left_k  # (n_tests, k)
    S = np.zeros((n_ind + n_dense, k))  # (n_hist, k)
    S[cols] = col_scale[cols, None] * (occurring.T @ left[:, :k]) / sigma**2
    # B_ao = sum over tau with pair ao of w U[test(tau + 1)] S^T phi_H(tau) / n, accumulated as
    # (k x m) @ (m x k) products per pair so no (pairs x histories) array is formed.
    B = np.zeros((base, k, k))
    for lo in range(lag, lag + n, CHUNK):
        taus = np.arange(lo, min(lo + CHUNK, lag + n))
        past = sum(S[h] for h in _history_indices(pairs, taus, config, base, n_observations))  # (m, k)
        if dense is not None:
            past = past + dense[taus] @ S[n_ind:]
        pair_now = pairs[taus]
        w_now = np.asarray(weights, dtype=float)[taus]
        order = np.argsort(pair_now, kind="stable")
        bounds = np.searchsorted(pair_now[order], np.arange(base + 1))
        past = past[order]
        for index, weight in _test_indices(pairs, cumulative, taus + 1, config, base):
            future = U[index[order]] * (w_now * weight)[order][:, None]  # (m, k)
            for pair in range(base):
                a, b = bounds[pair], bounds[pair + 1]
                if b > a:
                    B[pair] += future[a:b].T @ past[a:b]
    B /= n
    return SpectralModel(B.reshape(n_actions, n_observations, k, k), P_H @ S, U.T @ P_T, singular)


def leading_left_singular(matrix: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The leading ``count`` left singular vectors and values, from the eigenvectors of the
    (rows x rows) Gram matrix (only leading directions are used, where this is accurate)."""
    rows = matrix.shape[0]
    count = min(count, rows)
    gram = matrix @ matrix.T
    eigenvalues, vectors = scipy.linalg.eigh(gram, subset_by_index=[rows - count, rows - 1])
    order = np.argsort(eigenvalues)[::-1]
    return vectors[:, order], np.sqrt(np.maximum(eigenvalues[order], 0.0))


def filter_states(model: SpectralModel, pairs: np.ndarray) -> np.ndarray:
    """The model's state before every step, from b_* at step 0.  # (N + 1, k)"""
    k = model.rank
    B = model.B.reshape(-1, k, k)
    states = np.empty((len(pairs) + 1, k))
    state = model.b_star.copy()
    states[0] = state
    for t, pair in enumerate(pairs.tolist(), start=1):
        nxt = B[pair] @ state
        normaliser = model.b_inf @ nxt
        state = nxt / normaliser if normaliser > 1e-12 else model.b_star.copy()
        states[t] = state
    return states


def valid_distribution(raw: np.ndarray) -> np.ndarray:
    """Clip negatives to 0 and renormalise (last axis); uniform where nothing positive (or
    non-finite) remains."""
    clipped = np.where(np.isfinite(raw), np.maximum(raw, 0.0), 0.0)
    total = clipped.sum(axis=-1, keepdims=True)
    uniform = np.full_like(clipped, 1.0 / clipped.shape[-1])
    return np.where(total > 0, clipped / np.where(total > 0, total, 1.0), uniform)
