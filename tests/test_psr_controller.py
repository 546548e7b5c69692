"""Algorithm 1 (paper IV-A) driving the gradient PSR against simulated partners."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.controller import STAGES, Algorithm1Controller, exploration_utilities
from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.tests import enumerate_tests, parse_test


def run(controller: Algorithm1Controller, steps: int, respond) -> list:
    decisions = []
    for _ in range(steps):
        decision = controller.act()
        decisions.append(decision)
        controller.observe(respond(decision.action))
    return decisions


def test_exploration_utility_counts_contained_tests() -> None:
    tests = enumerate_tests(2, 2, 2)
    utility = dict(zip(tests, exploration_utilities(tests)))
    assert utility[parse_test("[0 0]")] == 1
    assert utility[parse_test("[0 0][0 0]")] == 2  # itself and [0 0]
    assert utility[parse_test("[0 0][1 1]")] == 3  # itself, [0 0] and [1 1]


def test_same_seed_same_decisions() -> None:
    def partner(seed: int):
        rng = np.random.default_rng(seed)
        return lambda action: int(rng.random() < 0.2)

    first = run(Algorithm1Controller(GradientPSR(), seed=7), 300, partner(1))
    second = run(Algorithm1Controller(GradientPSR(), seed=7), 300, partner(1))
    assert first == second
    other = run(Algorithm1Controller(GradientPSR(), seed=8), 300, partner(1))
    assert [d.action for d in other] != [d.action for d in first]


def test_stages_and_exploitation_of_an_imitating_partner() -> None:
    """A partner who (90 %) matches the robot makes o = 0 the reliable outcome; after
    discovery the controller exploits tests whose observations are all 0."""
    rng = np.random.default_rng(2)
    learner = GradientPSR()
    controller = Algorithm1Controller(learner, exploration_decay=0.99, seed=3)
    first = controller.act()
    assert (first.stage, first.origin, first.exploration_probability) == ("exploration", "exploration", 1.0)
    controller.observe(0)
    decisions = run(controller, 2_000, lambda action: int(rng.random() < 0.1))
    stages = [d.stage for d in decisions]
    assert stages.count("discovery") == 1
    switch = stages.index("discovery")
    assert set(stages[:switch]) == {"exploration"} and set(stages[switch + 1 :]) == {"exploitation"}
    assert len(learner.core_tests_) < 20
    late = decisions[-500:]
    exploited = [d for d in late if d.origin == "exploitation"]
    assert len(exploited) > 450
    assert all(o == 0 for d in exploited for _, o in d.test)
    predictions = controller.core_test_predictions()
    assert set(predictions) == {"".join(f"[{a} {o}]" for a, o in q) for q in learner.core_tests_}
    assert all(0 < p <= 1 for p in predictions.values())


def test_protocol_errors_and_validation() -> None:
    controller = Algorithm1Controller(GradientPSR(), seed=0)
    with pytest.raises(PSRError):
        controller.observe(0)
    controller.act()
    with pytest.raises(PSRError):
        controller.act()
    with pytest.raises(PSRError):
        controller.observe(5)
    with pytest.raises(PSRError):
        Algorithm1Controller(GradientPSR(), exploration_decay=0.0)


@pytest.mark.parametrize("reliable_action", [0, 1])
def test_exploitation_follows_the_predictable_response(reliable_action: int) -> None:
    """The partner answers one action predictably (95 %) and the other at random: the
    controller learns this and, exploiting, mostly takes the predictable action."""
    rng = np.random.default_rng(reliable_action)

    def partner(action: int) -> int:
        if action == reliable_action:
            return reliable_action if rng.random() < 0.95 else 1 - reliable_action
        return int(rng.random() < 0.5)

    controller = Algorithm1Controller(GradientPSR(), exploration_decay=0.99, seed=11)
    decisions = run(controller, 2_000, partner)
    late = [d.action for d in decisions[-500:] if d.origin == "exploitation"]
    assert len(late) > 400
    assert late.count(reliable_action) > 0.9 * len(late)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), responses=st.lists(st.integers(0, 1), min_size=1, max_size=120))
def test_decisions_are_well_formed(seed: int, responses: list[int]) -> None:
    controller = Algorithm1Controller(GradientPSR(), exploration_decay=0.97, min_steps_before_discovery=40, error_window=20, seed=seed)
    previous_alpha = 1.0
    for observation in responses:
        decision = controller.act()
        assert decision.action in (0, 1) and decision.origin in ("exploration", "exploitation")
        assert decision.stage in STAGES and 0.0 <= decision.exploration_probability <= previous_alpha
        assert decision.action in [a for a, _ in decision.test]
        previous_alpha = decision.exploration_probability
        controller.observe(observation)
    assert controller.n_steps_ == len(responses)
