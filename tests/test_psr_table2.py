"""Table II of paper IV-C on hand-made learners: best extensions, marks, the bold entry, verdicts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.linear import LinearPSR
from psr.naive import NaivePredictor
from psr.table2 import (
    Table2Inputs, extension_table, most_likely_overall, phase_verdict, pseudo_probabilities, table2_inputs,
)
from psr.sequences import parse_test

RUN00, RUN11 = parse_test("[0 0]"), parse_test("[1 1]")
CORE = (RUN00, parse_test("[0 1]"), RUN11, parse_test("[0 0][0 0]"), parse_test("[1 1][1 1]"))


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


def inputs(numerators: dict[str, list[float]], denominators: dict[str, float], counts: dict[str, int]) -> Table2Inputs:
    """Table II inputs written per prefix: sums of m_aoq over CORE, of m_ao, and prefix counts."""
    num, den, cnt = np.zeros((2, 2, len(CORE))), np.zeros((2, 2)), np.zeros((2, 2), dtype=int)
    for prefix in ("[0 0]", "[0 1]", "[1 0]", "[1 1]"):
        (a, o), = parse_test(prefix)
        num[a, o], den[a, o], cnt[a, o] = numerators[prefix], denominators[prefix], counts[prefix]
    return Table2Inputs(CORE, num, den, cnt)


IMITATING = inputs(  # [0 0] is frequent and followed by more [0 0]; [1 0] is rare with a huge ratio
    {"[0 0]": [0.9, 0.05, 0.1, 0.8, 0.0], "[0 1]": [0.5, 0.2, 0.3, 0.4, 0.1], "[1 0]": [9.0, 0.1, 0.1, 8.0, 0.0],
     "[1 1]": [0.2, 0.1, 0.7, 0.1, 0.5]},
    {"[0 0]": 1.0, "[0 1]": 1.0, "[1 0]": 1.0, "[1 1]": 1.0},
    {"[0 0]": 200, "[0 1]": 20, "[1 0]": 3, "[1 1]": 40},
)


def test_hand_made_alternating_system() -> None:
    """After o = 0 comes o = 1 and vice versa: the best extension of [a 0] is [0 1]."""
    rows = extension_table(_Fixed(alternating()))
    assert [r.prefix for r in rows] == [((0, 0),), ((0, 1),), ((1, 0),), ((1, 1),)]
    for row in rows:
        expected = parse_test("[0 1]") if row.prefix[0][1] == 0 else parse_test("[0 0]")
        assert row.best_test == expected and row.pseudo_probability == pytest.approx(1.0) and row.valid
    assert np.allclose(pseudo_probabilities(_Fixed(alternating()))[0, 0], [0.0, 1.0])


def test_rare_prefix_with_a_huge_ratio_does_not_win_the_bold_entry() -> None:
    rows = extension_table(IMITATING)
    assert rows[2].best_test == RUN00 and rows[2].pseudo_probability == pytest.approx(9.0)  # per row, as the paper
    best = most_likely_overall(rows)
    assert best is rows[0] and best.best_test == RUN00  # 200 / 263 * 0.9 beats 3 / 263 * min(1, 9)
    assert phase_verdict("imitate", rows) == "ideal"
    assert phase_verdict("non-imitate", rows) == "not ideal"
    assert phase_verdict("pilot", rows) == "undetermined"


def test_non_imitate_phase_ideal_on_runs_of_one_one() -> None:
    rows = extension_table(inputs(
        {"[0 0]": [0.6, 0.3, 0.1, 0.5, 0.0], "[0 1]": [0.1, 0.1, 0.8, 0.0, 0.6], "[1 0]": [0.5, 0.1, 0.4, 0.2, 0.1],
         "[1 1]": [0.05, 0.05, 0.9, 0.0, 0.85]},
        {"[0 0]": 1.0, "[0 1]": 1.0, "[1 0]": 1.0, "[1 1]": 1.0},
        {"[0 0]": 10, "[0 1]": 30, "[1 0]": 10, "[1 1]": 200},
    ))
    assert most_likely_overall(rows).prefix == RUN11 and phase_verdict("non-imitate", rows) == "ideal"
    # a transitional prefix or test makes it "not ideal" (the paper's subject 6: [0 0][1 0][1 1])
    transitional = extension_table(inputs(
        {"[0 0]": [0.2, 0.9, 0.1, 0.0, 0.0], "[0 1]": [0.1, 0.1, 0.8, 0.0, 0.6], "[1 0]": [0.5, 0.1, 0.4, 0.2, 0.1],
         "[1 1]": [0.05, 0.05, 0.3, 0.0, 0.25]},
        {"[0 0]": 1.0, "[0 1]": 1.0, "[1 0]": 1.0, "[1 1]": 1.0},
        {"[0 0]": 200, "[0 1]": 30, "[1 0]": 10, "[1 1]": 50},
    ))
    assert most_likely_overall(transitional).best_test == parse_test("[0 1]")
    assert phase_verdict("non-imitate", transitional) == phase_verdict("imitate", transitional) == "not ideal"


def test_unseen_nan_and_negative_entries_are_marked_and_never_chosen() -> None:
    table = extension_table(inputs(
        {"[0 0]": [-3.0, 0.4, np.nan, 0.2, 0.1], "[0 1]": [0.5, 0.2, 0.3, 0.4, 0.1], "[1 0]": [0.9, 0.9, 0.9, 0.9, 0.9],
         "[1 1]": [0.2, 0.1, 0.7, 0.1, 0.5]},
        {"[0 0]": 1.0, "[0 1]": 0.0, "[1 0]": 1.0, "[1 1]": -2.0},
        {"[0 0]": 50, "[0 1]": 20, "[1 0]": 0, "[1 1]": 40},
    ))
    first, second, third, fourth = table
    assert first.valid and first.best_test == parse_test("[0 1]") and set(first.invalid_tests) == {CORE[0], CORE[2]}
    assert second.status == "invalid" and second.best_test == () and np.isnan(second.pseudo_probability)  # denominator 0
    assert third.status == "unseen" and third.count == 0  # never occurred: no best test
    assert fourth.status == "invalid"  # a negative denominator reverses the order of the ratios
    assert most_likely_overall(table) is first
    none_valid = extension_table(inputs({p: [np.nan] * 5 for p in ("[0 0]", "[0 1]", "[1 0]", "[1 1]")},
                                        {p: 1.0 for p in ("[0 0]", "[0 1]", "[1 0]", "[1 1]")},
                                        {p: 5 for p in ("[0 0]", "[0 1]", "[1 0]", "[1 1]")}))
    assert most_likely_overall(none_valid) is None and phase_verdict("imitate", none_valid) == "undetermined"


def test_inputs_round_trip_through_json() -> None:
    data = json.loads(json.dumps(IMITATING.to_dict()))
    back = Table2Inputs.from_dict(data)
    assert back.core_tests == CORE and np.allclose(back.numerators, IMITATING.numerators)
    assert extension_table(back) == extension_table(IMITATING)
    with pytest.raises(PSRError, match="shapes"):
        Table2Inputs.from_dict({**data, "core_tests": ["[0 0]"]})
    with pytest.raises(PSRError, match="malformed"):
        Table2Inputs.from_dict({"core_tests": ["[0 0]"]})


@pytest.mark.parametrize("imitating", [True, False])
def test_learned_table_reflects_the_partner(imitating: bool) -> None:
    """A partner who matches the robot 90 % of the time (o = 0) makes all-0 tests most likely
    after every prefix and the phase ideal for imitation; one who never does, all-1 tests."""
    rng = np.random.default_rng(7)
    steps = 6_000
    actions = rng.integers(0, 2, steps)
    matched = rng.random(steps) < 0.9
    observations = np.where(matched, 0, 1) if imitating else np.where(matched, 1, 0)
    learner = GradientPSR().fit(actions, observations)
    wanted = 0 if imitating else 1
    rows = extension_table(learner, list(zip(actions.tolist(), observations.tolist())))
    for row in rows:
        assert all(o == wanted for _, o in row.best_test), row
    assert sum(r.count for r in rows) == steps
    assert most_likely_overall(rows).best_test[0][1] == wanted
    assert table2_inputs(learner).counts is None


def test_needs_a_linear_psr() -> None:
    with pytest.raises(PSRError):
        extension_table(NaivePredictor())


def test_the_literal_overall_rule_lets_a_rare_prefix_win() -> None:
    """The switch back to comparing pseudo-probabilities across prefixes (unbounded)."""
    rows = extension_table(IMITATING)
    assert most_likely_overall(rows, "pseudo-probability").prefix == parse_test("[1 0]")  # 3 of 263 steps
    assert phase_verdict("imitate", rows, "pseudo-probability") == "not ideal"
    with pytest.raises(PSRError, match="rule"):
        most_likely_overall(rows, "largest")
