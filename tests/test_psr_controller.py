"""Algorithm 1 (paper IV-A) driving the gradient PSR against simulated partners."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.controller import STAGES, Algorithm1Controller, exploration_utilities
from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.sequences import enumerate_tests, parse_test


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


def test_discovery_waits_for_evidence_of_every_test() -> None:
    """Discovery runs only once every candidate test's action sequence was executed min_samples times."""
    rng = np.random.default_rng(4)
    stats = {}
    for needed in (0, 80):
        controller = Algorithm1Controller(GradientPSR(), error_window=50, min_steps_before_discovery=50,
                                          min_samples=needed, seed=1)
        for _ in range(3000):
            decision = controller.act()
            controller.observe(int(rng.random() < (0.1 if decision.action == 0 else 0.8)))
            if decision.stage == "discovery":
                break
        stats[needed] = (controller.n_steps_, int(controller.samples_.min()))
    assert stats[80][1] >= 80 and stats[80][0] > stats[0][0]


def test_exploitation_keeps_a_choice_for_every_outcome() -> None:
    narrow = GradientPSR(tests=[parse_test("[1 1]")])  # a core set of one test
    covered = Algorithm1Controller(narrow, tests=enumerate_tests(2, 2, 2), seed=0)
    assert set(covered.exploitation_candidates()) == {parse_test(t) for t in ("[1 1]", "[0 0]", "[0 1]", "[1 0]")}
    literal = Algorithm1Controller(narrow, tests=enumerate_tests(2, 2, 2), seed=0, paper_exact=True)
    assert literal.exploitation_candidates() == [parse_test("[1 1]")]


def _switching_partner(rng: np.random.Generator, switch_at: int):  # type: ignore[no-untyped-def]
    """Matches the robot (o = 0) 95 % of the time, then after ``switch_at`` steps never again."""
    count = [0]

    def respond(action: int) -> int:
        count[0] += 1
        matched = rng.random() < 0.95
        return (0 if matched else 1) if count[0] <= switch_at else (1 if matched else 0)

    return respond


def test_rediscovery_and_exploration_when_the_person_changes() -> None:
    """A person who changes strategy makes the model wrong: its windowed error rises, the
    learner is rebuilt and re-discovered, and exploration comes back; as written (paper_exact)
    neither happens."""
    outcomes = {}
    for exact in (False, True):
        controller = Algorithm1Controller(GradientPSR(), exploration_decay=0.98, error_window=50,
                                          min_steps_before_discovery=50, seed=2, paper_exact=exact)
        first_learner = controller.learner
        decisions = run(controller, 1500, _switching_partner(np.random.default_rng(9), 700))
        alpha_late = [d.exploration_probability for d in decisions[700:900]]
        outcomes[exact] = (controller.n_discoveries_, controller.learner is first_learner, max(alpha_late))
    discoveries, same_learner, alpha = outcomes[False]
    assert discoveries >= 2 and not same_learner and alpha > 0.05
    assert outcomes[True][0] == 1 and outcomes[True][1] and outcomes[True][2] < 1e-3


def test_paper_exact_switches_every_interpretation_off() -> None:
    controller = Algorithm1Controller(GradientPSR(), paper_exact=True)
    assert (controller.min_samples, controller.cover_outcomes, controller.rediscover, controller.exploration_floor,
            controller.pre_discovery_exploration, controller.per_step_scores, controller.importance_weights) == (
        0, False, False, 0.0, 0.0, False, False)
