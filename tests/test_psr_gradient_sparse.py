"""The gradient PSR for large alphabets (co-executed supports): the same linear PSR it
reports, learning a known system, and the interface of the dense learner."""

from __future__ import annotations

import numpy as np
import pytest

from psr.exceptions import PSRError
from psr.gradient_sparse import SparseGradientPSR


@pytest.mark.parametrize(("n_actions", "n_observations", "length"), [(2, 3, 2), (2, 2, 3), (3, 2, 2)])
def test_its_linear_psr_is_the_one_it_runs(n_actions: int, n_observations: int, length: int) -> None:
    rng = np.random.default_rng(1)
    learner = SparseGradientPSR(n_actions, n_observations, length)
    learner.fit(rng.integers(0, n_actions, 400), rng.integers(0, n_observations, 400))
    model, state = learner.linear_psr_, learner.state_
    for a in range(n_actions):
        assert np.allclose(model.observation_probabilities(state, a), learner.predict(a))
        for o in range(n_observations):
            assert np.allclose(model.next_state(state, a, o), learner._next_state(state, a, o))
    test = ((0, 1 % n_observations), (n_actions - 1, 0))
    assert learner.predict_test(test) == pytest.approx(model.predict_test(state, test))


def test_learns_an_action_dependent_coin() -> None:
    """o = a with probability 0.9 (three actions, three observations)."""
    rng = np.random.default_rng(2)
    actions = rng.integers(0, 3, 30_000)
    observations = np.where(rng.random(30_000) < 0.9, actions, (actions + 1) % 3)
    learner = SparseGradientPSR(3, 3, 2).fit(actions, observations)
    for a in range(3):
        assert learner.predict(a)[a] == pytest.approx(0.9, abs=0.05)


def test_fit_predict_equals_the_step_loop_and_refusals() -> None:
    rng = np.random.default_rng(3)
    actions, observations = rng.integers(0, 2, 300), rng.integers(0, 3, 300)
    batch, stepped = SparseGradientPSR(2, 3), SparseGradientPSR(2, 3)
    predictions = batch.fit_predict(actions, observations)
    for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())):
        assert np.allclose(predictions[t], stepped.predict(a))
        stepped.update(a, o)
    assert np.allclose(batch.weights_, stepped.weights_, rtol=0, atol=1e-12)
    with pytest.raises(PSRError):
        batch.update(2, 0)
    with pytest.raises(PSRError):
        batch.discover()
    with pytest.raises(PSRError, match="GiB"):
        SparseGradientPSR(8, 8, 3)


@pytest.mark.parametrize(("n_actions", "n_observations"), [(3, 4), (1, 3)])
def test_the_known_action_loop_equals_the_step_loop_in_pieces_and_with_weights(n_actions: int,
                                                                               n_observations: int) -> None:
    """fit_predict's length-2 loop (which computes only the state the next action uses) gives
    the predictions, weights and state of predict + update step by step, across calls of any
    length (1 to 400 steps) and with importance weights."""
    rng = np.random.default_rng(4)
    n = 900
    actions, observations = rng.integers(0, n_actions, n), rng.integers(0, n_observations, n)
    probabilities = rng.uniform(0.2, 1.0, n)
    for behaviour in (None, probabilities):
        batch, stepped = SparseGradientPSR(n_actions, n_observations), SparseGradientPSR(n_actions, n_observations)
        pieces, begin = [], 0
        for length in (1, 3, 2, 400, 4, 5, 485):
            part = slice(begin, begin + length)
            pieces.append(batch.fit_predict(actions[part], observations[part],
                                            None if behaviour is None else behaviour[part]))
            begin += length
        assert begin == n
        predictions = np.vstack(pieces)
        for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())):
            assert np.allclose(predictions[t], stepped.predict(a), rtol=0, atol=1e-12)
            stepped.update(a, o, None if behaviour is None else float(behaviour[t]))
        assert np.allclose(batch.weights_, stepped.weights_, rtol=0, atol=1e-12)
        assert np.allclose(batch.state_, stepped.state_, rtol=0, atol=1e-12)
        assert not np.isnan(batch.state_).any() and batch.n_steps_ == stepped.n_steps_
