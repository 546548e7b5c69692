"""Order-k Markov predictors and the suffix-history PSR, on streams whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from psr.exceptions import PSRError
from psr.markov import MarkovPredictor
from psr.suffix import SuffixHistoryPSR
from sessions.participants import MemoryHumanPair
from sessions.reproduce import _errors_of


def test_markov_counts_with_the_kt_prior() -> None:
    learner = MarkovPredictor(order=1)
    np.testing.assert_allclose(learner.predict(0), [0.5, 0.5])
    for a, o in [(0, 0), (0, 1), (0, 1), (0, 1)]:
        learner.update(a, o)
    # context: last pair (0, 1); after (0, 1) with a = 0 came o = 1 twice, o = 0 never
    np.testing.assert_allclose(learner.predict(0), [0.5 / 3, 2.5 / 3])
    np.testing.assert_allclose(learner.predict(1), [0.5, 0.5])  # never seen with a = 1
    zero = MarkovPredictor(order=0)
    for a, o in [(1, 0), (1, 0), (1, 1), (0, 1)]:
        zero.update(a, o)
    np.testing.assert_allclose(zero.predict(1), [2.5 / 4, 1.5 / 4])
    assert zero.predict_test(((1, 0), (1, 0))) == pytest.approx((2.5 / 4) ** 2)
    with pytest.raises(PSRError, match="order"):
        MarkovPredictor(order=-1)


def _period_three(n: int) -> tuple[np.ndarray, np.ndarray]:
    """o follows the pattern 0, 0, 1 whatever the (random) actions: the last pair is not enough."""
    rng = np.random.default_rng(0)
    return rng.integers(0, 2, n), np.array([1 if t % 3 == 2 else 0 for t in range(n)])


def test_order_two_learns_what_order_one_cannot() -> None:
    actions, observations = _period_three(3000)
    late = slice(1500, None)
    assert _errors_of(MarkovPredictor(order=1), actions, observations)[0][late].mean() > 0.25
    assert _errors_of(MarkovPredictor(order=2), actions, observations)[0][late].mean() == 0.0


def test_suffix_psr_finds_the_memory_it_needs() -> None:
    actions, observations = _period_three(1500)
    learner = SuffixHistoryPSR()
    errors = _errors_of(learner, actions, observations)[0]
    assert errors[500:].mean() == 0.0
    assert learner.chosen_history_length_ >= 2 and len(learner.core_tests_) >= 2
    assert all(len(q) <= 2 for q in learner.core_tests_) and learner.n_fits_ > 10


def test_suffix_psr_near_the_floor_of_a_pair_with_memory() -> None:
    pair = MemoryHumanPair(seed=90_001)  # a tuning seed, not a reported one
    stream = pair.generate(2000)
    a, o = stream.actions, stream.observations
    half = slice(1000, None)
    floor = _errors_of(pair.bayes_predictor(), a, o)[0][half].mean()
    psr = _errors_of(SuffixHistoryPSR(), a, o)[0][half].mean()
    order1 = _errors_of(MarkovPredictor(order=1), a, o)[0][half].mean()
    assert psr < order1 and psr - floor < 0.03


def test_propagated_state_and_long_tests() -> None:
    actions, observations = _period_three(900)
    learner = SuffixHistoryPSR(state="propagated", max_history_length=3)
    _errors_of(learner, actions, observations)
    # after ... 0 0 1 the next two observations are 0 then 0, whatever the actions
    assert learner.predict_test(((1, 0), (0, 0))) > 0.9
    assert learner.predict_test(((1, 1),)) < 0.1


def test_suffix_psr_validation() -> None:
    for options in ({"max_history_length": -1}, {"max_test_length": 5}, {"prior_strength": 0.0}, {"state": "x"}, {"first_fit": 1}):
        with pytest.raises(PSRError):
            SuffixHistoryPSR(**options)
    with pytest.raises(PSRError):
        SuffixHistoryPSR().predict(2)
