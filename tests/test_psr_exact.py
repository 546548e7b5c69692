"""Exact predictions of known POMDPs: belief filter, dynamics matrix, exact linear PSR, sampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psr.exact import (BeliefFilter, ExactPSR, belief_predictions, exact_linear_psr, linear_dimension,
                       system_dynamics_matrix)
from psr.exceptions import PSRError
from psr.pomdp import POMDP, parse_pomdp
from psr.sampling import sample_trajectory
from psr.sequences import enumerate_tests

FILES = ("tiger.95", "paint.95", "network", "shuttle.95", "4x3.95", "cheese.95", "parr95.95", "1d.noisy")
_MODELS: dict[str, tuple[POMDP, ExactPSR]] = {}


def model(pomdp_dir: Path, name: str) -> tuple[POMDP, ExactPSR]:
    if name not in _MODELS:
        pomdp = parse_pomdp((pomdp_dir / f"{name}.POMDP").read_text(), name)
        _MODELS[name] = (pomdp, ExactPSR(pomdp))
    return _MODELS[name]


def test_tiger_by_hand(pomdp_dir: Path) -> None:
    tiger, exact = model(pomdp_dir, "tiger.95")
    exact.reset_history()
    assert np.allclose(exact.predict(0), [0.5, 0.5])  # listen from the uniform start
    exact.update(0, 0)  # heard the tiger on the left: belief (0.85, 0.15)
    assert np.isclose(exact.predict(0)[0], 0.85 * 0.85 + 0.15 * 0.15)
    assert np.isclose(exact.predict_test(((0, 0), (0, 0))), 0.85**3 + 0.15**3)
    assert np.allclose(exact.predict(1), [0.5, 0.5])  # opening a door resets uniformly
    exact.reset_history()


def test_dynamics_matrix_has_the_linear_dimension_as_rank(pomdp_dir: Path) -> None:
    for name in ("tiger.95", "paint.95", "network"):
        pomdp, exact = model(pomdp_dir, name)
        tests = enumerate_tests(pomdp.n_actions, pomdp.n_observations, 2)
        D = system_dynamics_matrix(pomdp, [()] + enumerate_tests(pomdp.n_actions, pomdp.n_observations, 2), tests)
        D = D[~np.isnan(D).any(axis=1)]
        assert np.linalg.matrix_rank(D, tol=1e-8) == linear_dimension(pomdp).rank
        exact.reset_history()
        assert np.allclose(D[0], [exact.predict_test(t) for t in tests])


def test_max_length_limits_the_core_tests(pomdp_dir: Path) -> None:
    pomdp, _ = model(pomdp_dir, "4x3.95")
    short = linear_dimension(pomdp, max_length=1)
    assert all(len(q) == 1 for q in short.core_tests) and short.rank < linear_dimension(pomdp).rank
    with pytest.raises(PSRError):
        linear_dimension(pomdp, max_length=0)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(FILES), seed=st.integers(0, 2**32 - 1), length=st.integers(0, 60))
def test_exact_psr_reproduces_the_belief_filter(pomdp_dir: Path, name: str, seed: int, length: int) -> None:
    pomdp, exact = model(pomdp_dir, name)
    trajectory = sample_trajectory(pomdp, length + 1, seed=seed)
    truth = belief_predictions(pomdp, trajectory.actions, trajectory.observations)
    exact.reset_history()
    belief = BeliefFilter(pomdp)
    for t, (a, o) in enumerate(zip(trajectory.actions.tolist(), trajectory.observations.tolist())):
        for action in range(pomdp.n_actions):
            predicted = exact.predict(action)
            assert np.all((predicted >= 0) & (predicted <= 1))
            assert np.isclose(predicted.sum(), 1.0, atol=1e-9)
            assert np.allclose(predicted, belief.predict(action), atol=1e-9, rtol=0)
        assert np.allclose(exact.predict(a), truth[t], atol=1e-9, rtol=0)
        exact.update(a, o)
        belief.update(a, o)


def test_impossible_observation_is_refused(pomdp_dir: Path) -> None:
    pomdp, exact = model(pomdp_dir, "shuttle.95")
    exact.reset_history()
    probabilities = exact.predict(0)
    impossible = int(np.argmin(probabilities))
    assert probabilities[impossible] < 1e-12
    with pytest.raises(PSRError):
        exact.update(0, impossible)
    exact.reset_history()


def test_exact_linear_psr_is_small(pomdp_dir: Path) -> None:
    pomdp, _ = model(pomdp_dir, "cheese.95")
    psr = exact_linear_psr(pomdp)
    assert psr.dimension == 11 and psr.m_ao.shape == (4, 7, 11)
    assert np.isclose(sum(psr.initial_state @ psr.m_ao[0, o] for o in range(7)), 1.0)


def test_sampled_frequencies_match_the_exact_model(pomdp_dir: Path) -> None:
    pomdp, _ = model(pomdp_dir, "tiger.95")
    trajectory = sample_trajectory(pomdp, 20_000, seed=3)
    truth = belief_predictions(pomdp, trajectory.actions, trajectory.observations)
    observed = np.eye(pomdp.n_observations)[trajectory.observations]
    # the mean of (indicator - predicted) is zero in expectation; 5 standard errors
    assert np.all(np.abs((observed - truth).mean(axis=0)) < 5 * 0.5 / np.sqrt(len(truth)))
    assert np.all(np.bincount(trajectory.actions, minlength=3) > 6_000)
    same = sample_trajectory(pomdp, 20_000, seed=3)
    assert np.array_equal(same.observations, trajectory.observations)
    assert not np.array_equal(sample_trajectory(pomdp, 20_000, seed=4).observations, trajectory.observations)
    with pytest.raises(PSRError):
        sample_trajectory(pomdp, 10, policy="greedy")
