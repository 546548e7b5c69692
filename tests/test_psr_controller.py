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
                                          min_samples=needed, exploitation_score="model", seed=1)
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
    assert (controller.exploitation_score, controller.exploitation_draw, controller.move_steps, controller.settle_steps,
            controller.evidence_wait) == ("model", False, 1, 0, 0)


def _delayed_partner(seed: int, lag: int = 3):  # type: ignore[no-untyped-def]
    """A partner who answers a pattern only after it has run ``lag`` steps (the embodied loop's
    arm latency and the person's allowance): until then she keeps doing what she did, so the
    robot's action 1 is answered by 1 (95 %) and action 0 by 0 only half the time; once a
    pattern has run, action 0 is answered by 0 (85 %) and action 1 by 1 only 60 % of the time."""
    rng = np.random.default_rng(seed)
    run = {"action": -1, "length": 0}

    def respond(action: int) -> int:
        run["length"] = run["length"] + 1 if action == run["action"] else 1
        run["action"] = action
        answered = (0.85, 0.6) if run["length"] > lag else (0.5, 0.95)
        return action if rng.random() < answered[action] else 1 - action

    return respond


def test_realised_success_finds_the_pattern_a_delayed_partner_answers() -> None:
    """Rules 5-7: moves that dwell on their test, successes counted once the partner has had
    time to answer, and exploitation on draws of each test's success posterior find the
    pattern that works when sustained (action 0), which the one-step model cannot see; the
    paper's rules lock into action 1 on at least one of the same runs."""
    improved, literal = [], []
    for seed in range(3):
        for exact, share in ((False, improved), (True, literal)):
            options = {} if exact else {"move_steps": 6, "settle_steps": 3, "exploitation_draw": True, "evidence_wait": 3}
            controller = Algorithm1Controller(GradientPSR(), exploration_decay=0.98, error_window=50,
                                              min_steps_before_discovery=100, seed=seed, paper_exact=exact, **options)
            decisions = run(controller, 1200, _delayed_partner(seed + 10))
            share.append(np.mean([d.action == 0 for d in decisions[-400:]]))
    assert min(improved) > 0.9
    assert min(literal) < 0.5


def test_realised_success_known_answer() -> None:
    """Every execution of a test's action sequence is a trial, a success when its observations
    followed; the estimate is (s + m Pr(q | h)) / (n + m); settle_steps skips a move's first steps."""
    controller = Algorithm1Controller(GradientPSR(), exploration_decay=1.0, prior_samples=4.0, seed=5)
    run(controller, 200, lambda action: 0)  # a partner who always matches
    for i, q in enumerate(controller.tests):
        all_matched = all(o == 0 for _, o in q)
        assert controller.trials_[i] == controller.samples_[i] > 0
        assert controller.successes_[i] == (controller.trials_[i] if all_matched else 0)
    q = parse_test("[1 0]")
    i = controller.tests.index(q)
    model = controller.learner.predict_test(q)
    expected = (controller.successes_[i] + 4.0 * model) / (controller.trials_[i] + 4.0)
    assert controller.success_estimate(q) == pytest.approx(expected)
    assert Algorithm1Controller(GradientPSR(), paper_exact=True).success_estimate(q) == pytest.approx(
        GradientPSR().predict_test(q))

    settled = Algorithm1Controller(GradientPSR(), exploration_decay=1.0, move_steps=4, settle_steps=2, seed=5)
    decisions = run(settled, 200, lambda action: 0)
    length_one = settled.tests.index(parse_test("[0 0]"))
    in_a_row, expected_trials = 0, 0
    for previous, decision in zip([None, *decisions[:-1]], decisions):
        # steps the same test has been executed in a row (a move of the same test continues the run)
        in_a_row = in_a_row + 1 if previous is not None and previous.test == decision.test else 1
        expected_trials += int(decision.action == 0 and in_a_row > 2)
    assert 0 < settled.trials_[length_one] < settled.samples_[length_one]
    assert settled.trials_[length_one] == expected_trials


def test_moves_dwell_on_their_test() -> None:
    """Rule 6: a move executes its test until it has lasted move_steps steps; alpha decays once
    per execution of the test."""
    controller = Algorithm1Controller(GradientPSR(), exploration_decay=0.9, move_steps=5, seed=3)
    decisions = run(controller, 300, lambda action: action)
    position = 0
    while position < len(decisions):
        test = decisions[position].test
        length = 5 if len(test) == 1 else 6  # [a o] five times, [a o][a' o'] three times
        assert all(d.test == test and d.exploration_probability == decisions[position].exploration_probability
                   for d in decisions[position:position + length])
        position += length
    second = next(d for d in decisions if d.exploration_probability < 1.0)
    first_length = 5 if len(decisions[0].test) == 1 else 6
    assert second.exploration_probability == pytest.approx(0.9 ** (first_length // len(decisions[0].test)))
    assert Algorithm1Controller(GradientPSR(), move_steps=5, paper_exact=True).move_steps == 1


def test_discovery_waits_for_evidence_only_while_the_error_still_changes() -> None:
    """evidence_wait: with min_samples out of reach, discovery runs once the error has been
    settled for that many windows; without it, never."""
    runs = {}
    for wait in (0, 3):
        controller = Algorithm1Controller(GradientPSR(), error_window=25, min_steps_before_discovery=25,
                                          min_samples=10**6, evidence_wait=wait, seed=1)
        decisions = run(controller, 400, lambda action: action)
        runs[wait] = [i for i, d in enumerate(decisions) if d.stage == "discovery"]
    assert runs[0] == [] and len(runs[3]) == 1 and runs[3][0] >= 3 * 25
