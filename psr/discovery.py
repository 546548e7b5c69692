"""Discovery of core tests from a system-dynamics matrix (paper II-B).

D has one row per history (or per time step) and one column per test, D_ij = Pr(q_j | h_i).
The core tests are a maximal set of linearly independent columns. With an estimated D the
question is which columns are independent *beyond sampling noise*, so every method here
compares against one threshold tau derived from the per-entry standard errors S:

    tau = sqrt(max_i sum_j S_ij^2) + sqrt(max_j sum_i S_ij^2)

the largest row norm plus the largest column norm of S, which is the standard estimate of
the expected spectral norm of a noise matrix with independent zero-mean entries of those
standard deviations (Latala / Bandeira-van Handel). By Weyl's inequality a singular value
that is zero in the true D stays below ||noise||_2 ~ tau in the estimate, and the residual
of a dependent column after projection on the others is at most its noise column norm
<= tau. So: SVD keeps singular values > tau, QR keeps pivots with |R_ii| > tau, and the
condition-number method accepts a test while sigma_min stays > tau (condition number
<= sigma_max(D) / tau). An explicit ``threshold`` overrides the rule.

Methods:
- ``"qr"``: rank-revealing QR with column pivoting (LAPACK geqp3); the pivoted columns with
  |R_ii| > tau are the core tests; the orthogonality of the Q factor, ||Q^T Q - I||_F, is
  reported as the measure of numerical error the paper suggests.
- ``"svd"``: the rank is the number of singular values > tau; the columns are chosen by
  pivoted QR of the leading right singular vectors (Golub-Klema-Stewart subset selection).
- ``"condition"``: McCracken & Bowling's incremental test: add tests in order (shortest
  first) while the condition number of Pr({Q, t} | H) stays below sigma_max(D) / tau.

Tall matrices (many time steps) are first reduced by an unpivoted QR, D = Q0 R0; R0 has the
same column geometry (norms, residuals, singular values) as D, so every method works on R0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from psr.exceptions import PSRError
from psr.tests import Test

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


def reduce_rows(matrix: np.ndarray) -> np.ndarray:
    """R0 of an unpivoted QR of a tall D (same column geometry, at most n_tests rows)."""
    n_rows, n_cols = matrix.shape
    if n_rows <= n_cols:
        return matrix
    return scipy.linalg.qr(matrix, mode="r", overwrite_a=False, check_finite=False)[0][:n_cols]


def discover_core_tests(
    matrix: np.ndarray,
    tests: Sequence[Test] | None = None,
    method: str = "qr",
    standard_error: np.ndarray | None = None,
    threshold: float | None = None,
) -> DiscoveryResult:
    """Core tests of D (rows: histories or times, columns: ``tests``) by ``method``.

    Give either ``standard_error`` (same shape as D; the threshold follows the module rule)
    or an explicit ``threshold``.
    """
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
        threshold = noise_threshold(standard_error)
    threshold = float(threshold)
    if not threshold >= 0:
        raise PSRError(f"discovery: threshold must be non-negative, got {threshold}")
    reduced = reduce_rows(matrix)
    if method == "qr":
        indices, values, orthogonality = _by_qr(reduced, threshold)
        return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method, orthogonality)
    if method == "svd":
        indices, values = _by_svd(reduced, threshold)
        return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method)
    indices, values, conditions = _by_condition(reduced, threshold)
    return DiscoveryResult([tests[i] for i in indices], indices, len(indices), threshold, values, method, 0.0, conditions)


def _by_qr(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray, float]:
    q, r, pivots = scipy.linalg.qr(reduced, mode="economic", pivoting=True, check_finite=False)
    diagonal = np.abs(np.diag(r))
    rank = int(np.count_nonzero(diagonal > threshold))
    gram = q.T @ q
    orthogonality = float(np.linalg.norm(gram - np.eye(gram.shape[0])))
    return sorted(int(i) for i in pivots[:rank]), diagonal, orthogonality


def _by_svd(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray]:
    _, singular, vt = scipy.linalg.svd(reduced, full_matrices=False, check_finite=False)
    rank = int(np.count_nonzero(singular > threshold))
    if rank == 0:
        return [], singular
    _, _, pivots = scipy.linalg.qr(vt[:rank], mode="economic", pivoting=True, check_finite=False)
    return sorted(int(i) for i in pivots[:rank]), singular


def _by_condition(reduced: np.ndarray, threshold: float) -> tuple[list[int], np.ndarray, list[float]]:
    """Add columns in order while cond(D_{Q+t}) <= sigma_max(D) / tau (McCracken & Bowling)."""
    n_rows, n_cols = reduced.shape
    sigma_max = float(scipy.linalg.norm(reduced, 2)) if reduced.size else 0.0
    limit = np.inf if threshold == 0 else sigma_max / threshold
    basis = np.zeros((n_rows, 0))
    triangle = np.zeros((0, 0))
    accepted: list[int] = []
    minima: list[float] = []
    conditions: list[float] = []
    for j in range(n_cols):
        column = reduced[:, j]
        coefficients = basis.T @ column
        residual = column - basis @ coefficients
        coefficients2 = basis.T @ residual  # one re-orthogonalisation pass (Gram-Schmidt twice)
        residual -= basis @ coefficients2
        coefficients += coefficients2
        rho = float(np.linalg.norm(residual))
        if rho <= threshold:
            continue  # sigma_min of the extended matrix is at most rho
        k = len(accepted)
        extended = np.zeros((k + 1, k + 1))
        extended[:k, :k] = triangle
        extended[:k, k] = coefficients
        extended[k, k] = rho
        singular = scipy.linalg.svdvals(extended, check_finite=False)
        condition = float(singular[0] / singular[-1])
        if singular[-1] <= threshold or condition > limit:
            continue
        accepted.append(j)
        minima.append(float(singular[-1]))
        conditions.append(condition)
        triangle = extended
        basis = np.column_stack([basis, residual / rho])
    return accepted, np.array(minima), conditions
