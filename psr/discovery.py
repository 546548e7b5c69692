"""Discovery of core tests from a system-dynamics matrix (paper II-B).

D has one row per history (or per time step) and one column per test, D_ij = Pr(q_j | h_i).
The core tests are a maximal set of linearly independent columns. With an estimated D the
question is which columns are independent *beyond sampling noise*, so every method here
compares against one threshold tau derived from the per-entry standard errors S:

    tau = sqrt(max_i sum_j S_ij^2) + sqrt(max_j sum_i S_ij^2)

computed after D and S are scaled by rows and columns so that the noise is about equally
large everywhere (:func:`whitening_scales`; a nonsingular diagonal scaling changes neither
the rank nor which column sets are independent). tau is the largest row norm plus the largest
column norm of the scaled S (about sqrt(n_rows) + sqrt(n_tests)), the standard estimate of
the expected spectral norm of a noise matrix with independent zero-mean entries of those
standard deviations (Latala / Bandeira-van Handel). By Weyl's inequality a singular value
that is zero in the true D stays below ||noise||_2 ~ tau in the estimate, and the residual
of a dependent column after projection on the others is at most its noise column norm
<= tau. So: SVD keeps singular values > tau, QR keeps pivots with |R_ii| > tau, and the
condition-number method accepts a test while sigma_min stays > tau (condition number
<= sigma_max(D) / tau). Entries of D are not independent, though: tests with the same
action sequence after the same history share their samples (complementary observations
are exactly anti-correlated, nested tests positively correlated). On trajectories of
systems of known rank (i.i.d. coins, the paper's Fig. 2 pattern, 4e3 to 4e5 steps, tests
up to length 3) the largest noise singular value measured 0.95 to 1.25 tau, and so did a
split-half estimate ||(D_first - D_second) / 2||_2. The threshold is therefore
``noise_factor`` * tau with noise_factor = 2 by default. An explicit ``threshold``
overrides the rule.

Methods:
- ``"qr"``: rank-revealing QR with column pivoting (LAPACK geqp3); the pivoted columns with
  |R_ii| > tau are the core tests; the orthogonality of the Q factor, ||Q^T Q - I||_F, is
  reported as the measure of numerical error the paper suggests.
- ``"svd"``: the rank is the number of singular values > tau; the columns are chosen by
  pivoted QR of the leading right singular vectors (Golub-Klema-Stewart subset selection).
- ``"condition"``: McCracken & Bowling's incremental test: add tests in order (shortest
  first) while the condition number of Pr({Q, t} | H) stays below sigma_max(D) / tau.

Tall matrices (many time steps) are first reduced to R0 with R0^T R0 = D^T D (through the
Gram matrix, or an unpivoted QR when the threshold is near rounding level); R0 has the same
column geometry (norms, residuals, singular values) as D, so every method works on R0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError
from psr.symbols import pair_code, sequence_code, window_codes
from psr.sequences import Test

METHODS = ("qr", "svd", "condition")


@dataclass(frozen=True)
class DiscoveryResult:
    """Core tests found by discovery; ``indices`` are their columns in the input matrix,
    ``values`` the |R_ii| (qr), singular values (svd) or accepted sigma_min (condition)."""

    core_tests: list[Test]
    indices: list[int]
    rank: int
    threshold: float
    values: np.ndarray
    method: str
    orthogonality_error: float = 0.0
    condition_numbers: list[float] = field(default_factory=list)

    @property
    def singular_values(self) -> np.ndarray:
        """Alias of ``values`` (for svd these are the singular values of D)."""
        return self.values


def noise_threshold(standard_error: np.ndarray) -> float:
    """tau = max row norm + max column norm of the standard-error matrix (see module doc)."""
    s2 = np.square(np.asarray(standard_error, dtype=float))
    if s2.ndim != 2 or s2.size == 0:
        raise PSRError("discovery: standard_error must be a non-empty 2-D array")
    return float(np.sqrt(s2.sum(axis=1).max()) + np.sqrt(s2.sum(axis=0).max()))


def whitening_scales(standard_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column scales r, c making the noise r_i S_ij c_j about 1 on average in every
    row and column (one pass of each; zero errors are floored at the smallest positive one)."""
    s = np.asarray(standard_error, dtype=float)
    positive = s[s > 0]
    floor = positive.min() if positive.size else 1.0
    s = np.maximum(s, floor)
    rows = 1.0 / np.sqrt(np.mean(s**2, axis=1))
    columns = 1.0 / np.sqrt(np.mean((s * rows[:, None]) ** 2, axis=0))
    return rows, columns


def reduce_rows(matrix: np.ndarray, threshold: float = 0.0) -> np.ndarray:
    """A square-or-wide R0 with R0^T R0 = D^T D: the same column geometry (norms, residuals,
    singular values) as D, at most n_tests rows.

    Tall D (more than twice as many rows as columns) is reduced through the Gram matrix,
    R0 = Lambda^(1/2) V^T from D^T D = V Lambda V^T (one matrix product, cheap even when the
    machine's BLAS threads are contended), when the threshold is well above the
    sqrt(machine epsilon) * ||D|| resolution of that route; otherwise by an unpivoted QR.
    """
    import scipy.linalg  # here, not at import: the online learner's start-up stays cheap
    n_rows, n_cols = matrix.shape
    if n_rows <= 2 * n_cols:
        return matrix
    scale = float(np.linalg.norm(matrix))
    if threshold > 1e-6 * scale:
        gram = matrix.T @ matrix
        eigenvalues, vectors = np.linalg.eigh(gram)
        scaled: npt.NDArray[np.float64] = np.sqrt(np.clip(eigenvalues, 0.0, None))[:, None] * vectors.T
        return scaled
    triangle: npt.NDArray[np.float64] = scipy.linalg.qr(matrix, mode="r", check_finite=False)[0][:n_cols]
    return triangle


def discover_core_tests(
    matrix: np.ndarray,
    tests: Sequence[Test] | None = None,
    method: str = "qr",
    standard_error: np.ndarray | None = None,
    threshold: float | None = None,
    noise_factor: float = 2.0,
) -> DiscoveryResult:
    """Core tests of D (rows: histories or times, columns: ``tests``) by ``method``.

    Give either ``standard_error`` (same shape as D; the threshold is ``noise_factor`` times
    the module rule's tau) or an explicit ``threshold`` (used as is, on the unscaled D).
    """
    if not noise_factor > 0:
        raise PSRError(f"discovery: noise_factor must be positive, got {noise_factor}")
    matrix = np.asarray(matrix, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] == 0 or matrix.shape[1] == 0:
        raise PSRError(f"discovery: the system-dynamics matrix must be a non-empty 2-D array, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise PSRError("discovery: the system-dynamics matrix has non-finite entries")
    if method not in METHODS:
        raise PSRError(f"discovery: unknown method {method!r}; use one of {', '.join(METHODS)}")
    if tests is None:
        tests = [((j, 0),) for j in range(matrix.shape[1])]
    tests = list(tests)
    if len(tests) != matrix.shape[1]:
        raise PSRError(f"discovery: {len(tests)} tests for {matrix.shape[1]} columns")
    if threshold is None:
        if standard_error is None:
            raise PSRError("discovery: give the per-entry standard_error or an explicit threshold")
        standard_error = np.asarray(standard_error, dtype=float)
        if standard_error.shape != matrix.shape:
            raise PSRError(f"discovery: standard_error shape {standard_error.shape} differs from D {matrix.shape}")
        if not np.all(np.isfinite(standard_error)) or np.any(standard_error < 0):
            raise PSRError("discovery: standard_error must be finite and non-negative")
        row_scale, column_scale = whitening_scales(standard_error)
        matrix = matrix * row_scale[:, None] * column_scale[None, :]
        threshold = noise_factor * noise_threshold(standard_error * row_scale[:, None] * column_scale[None, :])
    threshold = float(threshold)
    if not threshold >= 0:
        raise PSRError(f"discovery: threshold must be non-negative, got {threshold}")
    reduced = reduce_rows(matrix, threshold)
    if method == "qr":
        indices, values, orthogonality = _by_qr(reduced, threshold)
        return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method, orthogonality)
    if method == "svd":
        indices, values = _by_svd(reduced, threshold)
        return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method)
    indices, values, conditions = _by_condition(reduced, threshold)
    return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method, 0.0, conditions)


def _by_qr(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray, float]:
    import scipy.linalg  # here, not at import: the online learner's start-up stays cheap
    q, r, pivots = scipy.linalg.qr(reduced, mode="economic", pivoting=True, check_finite=False)
    diagonal = np.abs(np.diag(r))
    rank = int(np.count_nonzero(diagonal > threshold))
    gram = q.T @ q
    orthogonality = float(np.linalg.norm(gram - np.eye(gram.shape[0])))
    return sorted(int(i) for i in pivots[:rank]), diagonal, orthogonality


def _by_svd(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray]:
    import scipy.linalg  # here, not at import: the online learner's start-up stays cheap
    _, singular, vt = scipy.linalg.svd(reduced, full_matrices=False, check_finite=False)
    rank = int(np.count_nonzero(singular > threshold))
    if rank == 0:
        return [], singular
    _, _, pivots = scipy.linalg.qr(vt[:rank], mode="economic", pivoting=True, check_finite=False)
    return sorted(int(i) for i in pivots[:rank]), singular


def _by_condition(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray, list[float]]:
    """Add columns in order while cond(D_{Q+t}) <= ||D||_F / tau and sigma_min > tau
    (McCracken & Bowling's incremental criterion; ||D||_F bounds sigma_max(D) from above).

    Residuals of all later columns against the accepted basis are kept up to date, so a
    column whose residual is already <= tau (sigma_min of the extended set is at most its
    residual) is skipped without any decomposition."""
    import scipy.linalg  # here, not at import: the online learner's start-up stays cheap
    n_rows, n_cols = reduced.shape
    limit = np.inf if threshold == 0 else float(np.linalg.norm(reduced)) / threshold
    residual = np.array(reduced, dtype=float)
    basis = np.zeros((n_rows, 0))
    triangle = np.zeros((0, 0))
    accepted: list[int] = []
    minima: list[float] = []
    conditions: list[float] = []
    j = 0
    while j < n_cols:
        norms = np.sqrt(np.einsum("ij,ij->j", residual[:, j:], residual[:, j:]))
        above = np.flatnonzero(norms > threshold)
        if above.size == 0:
            break
        j += int(above[0])
        column = reduced[:, j]
        coefficients = basis.T @ column
        rest = column - basis @ coefficients
        correction = basis.T @ rest  # re-orthogonalise once (Gram-Schmidt twice is enough)
        rest -= basis @ correction
        coefficients += correction
        rho = float(np.linalg.norm(rest))
        k = len(accepted)
        extended = np.zeros((k + 1, k + 1))
        extended[:k, :k] = triangle
        extended[:k, k] = coefficients
        extended[k, k] = rho
        singular = scipy.linalg.svdvals(extended, check_finite=False)
        condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else np.inf
        if rho > threshold and singular[-1] > threshold and condition <= limit:
            direction = rest / rho
            accepted.append(j)
            minima.append(float(singular[-1]))
            conditions.append(condition)
            triangle = extended
            basis = np.column_stack([basis, direction])
            residual[:, j + 1 :] -= np.outer(direction, direction @ residual[:, j + 1 :])
        j += 1
    return accepted, np.array(minima), conditions


# ------------------------------------------------------------------ D estimated from counts
@dataclass(frozen=True)
class DynamicsMatrix:
    """D estimated from one trajectory: ``estimate[i, j]`` ~ Pr(tests[j] | histories[i]),
    ``standard_error`` its binomial standard error, ``counts`` the number of times the
    history was followed by the test's action sequence."""

    histories: list[Test]
    tests: list[Test]
    estimate: np.ndarray  # (n_histories, n_tests)
    standard_error: np.ndarray  # (n_histories, n_tests)
    counts: np.ndarray  # (n_histories, n_tests)


def _count_pairs(keys: np.ndarray, wanted: np.ndarray, space: int) -> np.ndarray:
    """How often each of ``wanted`` occurs in ``keys`` (bincount when the key space is small)."""
    if space <= 4_000_000:
        counts: npt.NDArray[np.intp] = np.bincount(keys, minlength=space)[wanted]
        return counts
    ordered = np.sort(keys)
    return np.searchsorted(ordered, wanted, side="right") - np.searchsorted(ordered, wanted, side="left")


def dynamics_matrix_from_counts(
    actions: Sequence[int] | np.ndarray,
    observations: Sequence[int] | np.ndarray,
    tests: Sequence[Test],
    n_actions: int | None = None,
    n_observations: int | None = None,
    histories: Sequence[Test] | None = None,
    max_history_length: int = 2,
    min_count: int = 5,
) -> DynamicsMatrix:
    """Estimate D over suffix histories of ONE long trajectory (no reset).

    Row h collects every time t whose last |h| pairs equal h (the empty history: every t);
    entry (h, q) = #(h then q's actions with q's observations) / #(h then q's actions).
    This ratio is exact in expectation when actions are chosen without looking at the
    observations inside the test (e.g. the uniform random policy). The standard error is
    binomial, sqrt(p~ (1 - p~) / n) with p~ = (successes + 1/2) / (n + 1) so that empirical
    0s and 1s still carry noise. Histories (default: all up to ``max_history_length``) whose
    rarest entry has fewer than ``min_count`` samples are dropped. ``n_actions`` and
    ``n_observations`` default to the largest index in the data or the tests, plus one.
    """
    actions = np.asarray(actions, dtype=np.int64)
    observations = np.asarray(observations, dtype=np.int64)
    if actions.shape != observations.shape or actions.ndim != 1:
        raise PSRError("dynamics matrix: actions and observations must be equal-length 1-D sequences")
    symbols = [pair for q in tests for pair in q]
    if n_actions is None:  # default: every symbol seen in the data or the tests
        n_actions = int(max([int(actions.max(initial=0))] + [a for a, _ in symbols])) + 1
    if n_observations is None:
        n_observations = int(max([int(observations.max(initial=0))] + [o for _, o in symbols])) + 1
    if actions.size and (actions.min() < 0 or actions.max() >= n_actions or observations.min() < 0 or observations.max() >= n_observations):
        raise PSRError(f"dynamics matrix: symbols outside {n_actions} actions, {n_observations} observations")
    if min_count < 1:
        raise PSRError(f"dynamics matrix: min_count must be at least 1, got {min_count}")
    tests = [tuple(q) for q in tests]
    if not tests or any(len(q) == 0 for q in tests):
        raise PSRError("dynamics matrix: tests must be non-empty")
    pair_base = n_actions * n_observations
    pairs = actions * n_observations + observations
    if histories is None:
        from psr.sequences import enumerate_tests

        histories = [()] + (enumerate_tests(n_actions, n_observations, max_history_length) if max_history_length > 0 else [])
    histories = [tuple(h) for h in histories]
    T = pairs.size
    successes = np.zeros((len(histories), len(tests)))
    trials = np.zeros((len(histories), len(tests)))
    history_lengths = sorted({len(h) for h in histories})
    test_lengths = sorted({len(q) for q in tests})
    for k in test_lengths:
        columns = [j for j, q in enumerate(tests) if len(q) == k]
        test_codes = np.array([sequence_code([pair_code(a, o, n_observations) for a, o in tests[j]], pair_base) for j in columns])
        action_codes = np.array([sequence_code([a for a, _ in tests[j]], n_actions) for j in columns])
        pair_windows = window_codes(pairs, k, pair_base)  # test occupying [t, t+k)
        action_windows = window_codes(actions, k, n_actions)
        for length in history_lengths:
            rows = [i for i, h in enumerate(histories) if len(h) == length]
            n = T - length - k + 1
            if n <= 0:
                continue
            past = window_codes(pairs, length, pair_base)[:n] if length else np.zeros(n, dtype=np.int64)
            future_pairs = pair_windows[length : length + n]
            future_actions = action_windows[length : length + n]
            history_codes = np.array([sequence_code([pair_code(a, o, n_observations) for a, o in histories[i]], pair_base) for i in rows])
            space_pairs, space_actions = pair_base**k, n_actions**k
            wanted = (history_codes[:, None] * space_pairs + test_codes[None, :]).ravel()
            hits = _count_pairs(past * space_pairs + future_pairs, wanted, pair_base**length * space_pairs)
            wanted = (history_codes[:, None] * space_actions + action_codes[None, :]).ravel()
            tries = _count_pairs(past * space_actions + future_actions, wanted, pair_base**length * space_actions)
            grid = np.ix_(rows, columns)
            successes[grid] = hits.reshape(len(rows), len(columns))
            trials[grid] = tries.reshape(len(rows), len(columns))
    keep = trials.min(axis=1) >= min_count
    if not np.any(keep):
        raise PSRError(f"dynamics matrix: no history has {min_count} samples of every test; use a longer trajectory")
    successes, trials = successes[keep], trials[keep]
    estimate = successes / trials
    smoothed = (successes + 0.5) / (trials + 1.0)
    error = np.sqrt(smoothed * (1.0 - smoothed) / trials)
    return DynamicsMatrix([h for h, k in zip(histories, keep) if k], tests, estimate, error, trials)
