"""Table II of paper IV-C: the most likely extension of each one-step prefix."""

from __future__ import annotations

import numpy as np
import pytest

from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.linear import LinearPSR
from psr.naive import NaivePredictor
from psr.table2 import extension_table, pseudo_probabilities
from psr.tests import parse_test


class _Fixed:
    """A learner stand-in exposing a hand-made linear PSR (the real structure, not a mock)."""

    def __init__(self, psr: LinearPSR) -> None:
        self.linear_psr_ = psr


def alternating() -> LinearPSR:
    m_ao = np.zeros((2, 2, 2))
    m_ao[:, 0] = [1.0, 0.0]
    m_ao[:, 1] = [0.0, 1.0]
    M_ao = np.zeros((2, 2, 2, 2))
    M_ao[:, 0][:, :, 1] = [1.0, 0.0]
    M_ao[:, 1][:, :, 0] = [0.0, 1.0]
    return LinearPSR([((0, 0),), ((0, 1),)], m_ao, M_ao, np.array([1.0, 0.0]))


def test_hand_made_alternating_system() -> None:
    """After o = 0 comes o = 1 and vice versa: the best extension of [a 0] is [0 1]."""
    rows = extension_table(_Fixed(alternating()))
    assert [r.prefix for r in rows] == [((0, 0),), ((0, 1),), ((1, 0),), ((1, 1),)]
    for row in rows:
        expected = parse_test("[0 1]") if row.prefix[0][1] == 0 else parse_test("[0 0]")
        assert row.best_test == expected and row.pseudo_probability == pytest.approx(1.0)
    assert np.allclose(pseudo_probabilities(_Fixed(alternating()))[0, 0], [0.0, 1.0])


@pytest.mark.parametrize("imitating", [True, False])
def test_learned_table_reflects_the_partner(imitating: bool) -> None:
    """A partner who matches the robot 90 % of the time (o = 0) makes all-0 tests most
    likely after every prefix; a partner who never does makes all-1 tests most likely."""
    rng = np.random.default_rng(7)
    steps = 6_000
    actions = rng.integers(0, 2, steps)
    matched = rng.random(steps) < 0.9
    observations = np.where(matched, 0, 1) if imitating else np.where(matched, 1, 0)
    learner = GradientPSR().fit(actions, observations)
    wanted = 0 if imitating else 1
    for row in extension_table(learner):
        assert all(o == wanted for _, o in row.best_test), row


def test_needs_a_linear_psr() -> None:
    with pytest.raises(PSRError):
        extension_table(NaivePredictor())
