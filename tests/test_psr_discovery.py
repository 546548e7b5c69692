"""Discovery of core tests (paper II-B) and D estimated from counts of one trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.discovery import discover_core_tests, dynamics_matrix_from_counts, noise_threshold
from psr.exceptions import PSRError
from psr.sequences import enumerate_tests, parse_test

METHODS = ("qr", "svd", "condition")


def two_state_imitation(steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The paper's Fig. 2 pattern: states [0 0] and [1 1]; the agent stays with action 0 / 1
    (observation repeats with prob. 0.95) or leaves with the other action (prob. 0.9)."""
    actions = rng.integers(0, 2, steps)
    u = rng.random(steps)
    observations = np.zeros(steps, dtype=int)
    state = 0
    for t in range(steps):
        stay = actions[t] == state
        keep = u[t] < (0.95 if stay else 0.1)
        observations[t] = state if keep else 1 - state
        state = observations[t]
    return actions, observations


@pytest.mark.parametrize("method", METHODS)
def test_known_rank_of_an_exact_matrix(method: str) -> None:
    rng = np.random.default_rng(0)
    matrix = rng.random((40, 3)) @ rng.random((3, 20))
    result = discover_core_tests(matrix, method=method, threshold=1e-8)
    assert result.rank == 3 and len(result.indices) == 3
    assert np.linalg.matrix_rank(matrix[:, result.indices]) == 3


@pytest.mark.parametrize("method", METHODS)
def test_picks_independent_columns(method: str) -> None:
    rng = np.random.default_rng(1)
    c0, c2 = rng.random(30), rng.random(30)
    matrix = np.column_stack([c0, c0, c2, np.zeros(30), c0 + c2, 2 * c2])
    result = discover_core_tests(matrix, method=method, threshold=1e-8)
    assert result.rank == 2
    assert 3 not in result.indices
    assert np.linalg.matrix_rank(matrix[:, result.indices]) == 2
    if method == "condition":  # incremental, in order: the first two independent columns
        assert result.indices == [0, 2]


def test_qr_reports_orthogonality_and_diagonal() -> None:
    rng = np.random.default_rng(2)
    matrix = rng.random((500, 4)) @ rng.random((4, 30))  # tall: reduced before pivoting
    result = discover_core_tests(matrix, method="qr", threshold=1e-8)
    assert result.rank == 4 and result.orthogonality_error < 1e-10
    assert np.all(np.diff(result.values) <= 1e-12)  # |R_ii| non-increasing with pivoting


def test_noise_threshold_of_homogeneous_noise() -> None:
    assert noise_threshold(np.full((16, 25), 0.1)) == pytest.approx(0.1 * (5 + 4))


@pytest.mark.parametrize(
    ("system", "rank"),
    [("coin", 1), ("alternating", 2), ("imitation", 2)],
)
def test_rank_from_counts_of_one_trajectory(system: str, rank: int) -> None:
    rng = np.random.default_rng(3)
    steps = 100_000
    if system == "coin":
        actions, observations = rng.integers(0, 2, steps), (rng.random(steps) < 0.3).astype(int)
    elif system == "alternating":
        actions, observations = rng.integers(0, 2, steps), np.arange(steps) % 2
    else:
        actions, observations = two_state_imitation(steps, rng)
    tests = enumerate_tests(2, 2, 3)
    matrix = dynamics_matrix_from_counts(actions, observations, tests, 2, 2, max_history_length=2)
    for method in METHODS:
        result = discover_core_tests(matrix.estimate, tests, method, matrix.standard_error)
        assert result.rank == rank, (system, method, result.values[:4], result.threshold)


def test_counts_by_hand() -> None:
    actions, observations = [0, 1, 0, 1, 0], [0, 0, 1, 1, 0]
    tests = [parse_test("[0 0]"), parse_test("[1 0]"), parse_test("[0 1][1 1]")]
    histories = [(), parse_test("[0 0]")]
    matrix = dynamics_matrix_from_counts(actions, observations, tests, 2, 2, histories=histories, min_count=1)
    # empty history: a = 0 at t = 0, 2, 4 with o = 0, 1, 0; a = 1 at t = 1, 3 with o = 0, 1;
    # actions (0, 1) start at t = 0, 2 and [0 1][1 1] succeeds at t = 2 only
    assert np.allclose(matrix.estimate[0], [2 / 3, 1 / 2, 1 / 2])
    assert np.array_equal(matrix.counts[0], [3, 2, 2])
    # after [0 0] (t = 1): a = 1, o = 0; no a = 0 follows within the data? t = 1 has a = 1
    assert matrix.histories == [()]  # [0 0] is never followed by action 0: dropped (count 0)
    smoothed = (2 + 0.5) / (3 + 1)
    assert matrix.standard_error[0, 0] == pytest.approx(np.sqrt(smoothed * (1 - smoothed) / 3))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 1000), steps=st.integers(30, 200))
def test_counts_match_brute_force(seed: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    actions, observations = rng.integers(0, 2, steps), rng.integers(0, 2, steps)
    pairs = list(zip(actions.tolist(), observations.tolist()))
    tests = enumerate_tests(2, 2, 2)
    histories = [()] + enumerate_tests(2, 2, 1)
    matrix = dynamics_matrix_from_counts(actions, observations, tests, 2, 2, histories=histories, min_count=1)
    for i, h in enumerate(matrix.histories):
        for j, q in enumerate(tests):
            hits = tries = 0
            for t in range(len(h), steps - len(q) + 1):
                if tuple(pairs[t - len(h) : t]) == h and tuple(a for a, _ in pairs[t : t + len(q)]) == tuple(a for a, _ in q):
                    tries += 1
                    hits += tuple(pairs[t : t + len(q)]) == q
            assert matrix.counts[i, j] == tries
            assert matrix.estimate[i, j] == pytest.approx(hits / tries)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(PSRError):
        discover_core_tests(np.ones((3, 2)), method="lu", threshold=0.1)
    with pytest.raises(PSRError):
        discover_core_tests(np.ones((3, 2)))  # neither standard error nor threshold
    with pytest.raises(PSRError):
        discover_core_tests(np.full((3, 2), np.nan), threshold=0.1)
    with pytest.raises(PSRError):
        dynamics_matrix_from_counts([0, 1], [0], enumerate_tests(2, 2, 1), 2, 2)
    with pytest.raises(PSRError):
        dynamics_matrix_from_counts([0, 1], [0, 1], enumerate_tests(2, 2, 1), 2, 2, min_count=50)


def test_tall_reduction_keeps_the_column_geometry() -> None:
    from psr.discovery import reduce_rows

    rng = np.random.default_rng(4)
    matrix = rng.random((2_000, 3)) @ rng.random((3, 12)) + 1e-3 * rng.standard_normal((2_000, 12))
    for threshold in (0.0, 0.5):  # QR route, Gram route
        reduced = reduce_rows(matrix, threshold)
        assert reduced.shape == (12, 12)
        assert np.allclose(reduced.T @ reduced, matrix.T @ matrix, rtol=1e-9, atol=1e-9)
        assert np.allclose(np.linalg.svd(reduced, compute_uv=False), np.linalg.svd(matrix, compute_uv=False), rtol=1e-8)
    assert discover_core_tests(matrix, method="qr", threshold=0.5).rank == 3
