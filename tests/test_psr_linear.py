"""The linear PSR structure (paper II-A) on systems solvable by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.exceptions import PSRError
from psr.linear import PROBABILITY_MIN, LinearPSR


def alternating_psr() -> LinearPSR:
    """o_t alternates 0, 1, 0, ... whatever the action. Q = ([0 0], [0 1]); state e_0 when 0 is next."""
    core = [((0, 0),), ((0, 1),)]
    m_ao = np.zeros((2, 2, 2))
    m_ao[:, 0] = [1.0, 0.0]  # Pr(o = 0 | h, a) = Pr([0 0] | h)
    m_ao[:, 1] = [0.0, 1.0]
    M_ao = np.zeros((2, 2, 2, 2))
    # after o = 0 the next is 1: Pr(a0 q | h) = Pr(a0 | h) * [q is (., 1)]
    M_ao[:, 0][:, :, 1] = [1.0, 0.0]
    M_ao[:, 1][:, :, 0] = [0.0, 1.0]
    return LinearPSR(core, m_ao, M_ao, np.array([1.0, 0.0]))


def test_alternating_state_update_follows_the_system() -> None:
    psr = alternating_psr()
    state = psr.initial_state
    for t in range(6):
        expected = t % 2
        probabilities = psr.observation_probabilities(state, action=t % 2)
        assert probabilities[expected] == pytest.approx(1 - PROBABILITY_MIN, abs=1e-6)
        state = psr.next_state(state, t % 2, expected)
        assert np.allclose(state, [PROBABILITY_MIN, 1.0] if expected == 0 else [1.0, PROBABILITY_MIN], atol=1e-3)


def test_predict_long_tests_of_the_alternating_system() -> None:
    psr = alternating_psr()
    state = psr.initial_state
    assert psr.predict_test(state, ((0, 0), (1, 1), (0, 0))) == pytest.approx(1.0)
    assert psr.predict_test(state, ((0, 0), (1, 0))) == pytest.approx(PROBABILITY_MIN)
    assert psr.predict_test(state, ()) == 1.0
    assert np.allclose(psr.filter([(0, 0), (1, 1)]), [1.0, PROBABILITY_MIN], atol=1e-3)


def test_coin_psr_predicts_products() -> None:
    """An i.i.d. coin Pr(o = 1) = p: one core test [0 0] with Pr = 1 - p at every history."""
    p = 0.3
    m_ao = np.zeros((2, 2, 1))
    m_ao[:, 0, 0] = 1.0
    m_ao[:, 1, 0] = p / (1 - p)
    M_ao = np.zeros((2, 2, 1, 1))
    M_ao[:, 0, 0, 0] = 1 - p
    M_ao[:, 1, 0, 0] = p
    psr = LinearPSR([((0, 0),)], m_ao, M_ao, np.array([1 - p]))
    state = psr.filter([(0, 1), (1, 1), (1, 0)])
    assert state[0] == pytest.approx(1 - p)
    assert psr.predict_test(state, ((1, 1), (0, 1), (0, 0))) == pytest.approx(p * p * (1 - p))


@pytest.mark.parametrize(
    "change",
    [
        {"m_ao": np.zeros((2, 2, 3))},
        {"M_ao": np.zeros((2, 2, 2, 3))},
        {"initial_state": np.zeros(3)},
        {"initial_state": np.array([np.nan, 0.0])},
        {"core_tests": [((0, 0),), ((0, 0),)]},
        {"core_tests": [((0, 0),), ((5, 0),)]},
    ],
)
def test_constructor_rejects_inconsistent_parameters(change: dict) -> None:
    good = alternating_psr()
    arguments = {"core_tests": good.core_tests, "m_ao": good.m_ao, "M_ao": good.M_ao, "initial_state": good.initial_state}
    arguments.update(change)
    with pytest.raises(PSRError):
        LinearPSR(**arguments)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(0, 8))
def test_random_parameters_give_valid_probabilities(seed: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    k = 3
    psr = LinearPSR([((0, 0),), ((0, 1),), ((1, 0),)], rng.normal(size=(2, 2, k)), rng.normal(size=(2, 2, k, k)), rng.random(k))
    state = psr.initial_state
    for _ in range(steps):
        state = psr.next_state(state, int(rng.integers(2)), int(rng.integers(2)))
        assert np.all((state >= PROBABILITY_MIN) & (state <= 1.0))
    probabilities = psr.observation_probabilities(state, int(rng.integers(2)))
    assert probabilities.sum() == pytest.approx(1.0)
    assert np.all((probabilities >= 0) & (probabilities <= 1))
