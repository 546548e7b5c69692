"""Table I statistics against known answers, and Table II of a phase from a final learner or a refit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from psr.gradient import GradientPSR
from psr.table2 import table2_inputs
from sessions.analysis import phase_table2, rating_stats, table1


def test_table1_reproduces_the_papers_phase_two_figures() -> None:
    """Seven whole-number ratings give the paper's phase 2 rows exactly with the sample variance."""
    q1 = rating_stats([1, 3, 5, 5, 5, 6, 6])
    assert (round(q1.mean, 2), round(q1.variance, 2), round(q1.std, 2), q1.n) == (4.43, 3.29, 1.81, 7)
    q2 = rating_stats([1, 2, 3, 5, 5, 5, 6])
    assert (round(q2.mean, 2), round(q2.variance, 2), round(q2.std, 2)) == (3.86, 3.48, 1.86)
    # a hand-computed case: mean 2, squared deviations 1 + 0 + 1, over n - 1 = 2
    assert rating_stats([1, 2, 3]).variance == pytest.approx(1.0)


def test_one_answer_has_no_variance_and_none_has_no_mean() -> None:
    one = rating_stats([5])
    assert one.n == 1 and one.mean == 5.0 and math.isnan(one.variance) and math.isnan(one.std)
    assert rating_stats([]).n == 0 and math.isnan(rating_stats([]).mean)


def test_table1_groups_real_and_simulated_and_phases_by_name() -> None:
    surveys = [
        {"phase": "non-imitate", "q1": 2, "q2": 3, "simulated": False},
        {"phase": "imitate", "q1": 5, "q2": 6, "simulated": False},
        {"phase": "imitate", "q1": 4, "q2": 4, "simulated": False},
        {"phase": "imitate", "q1": 1, "q2": 1, "simulated": True},
    ]
    table = table1(surveys)
    assert list(table["real"]) == ["imitate", "non-imitate"]  # imitation first, whatever the order run
    assert table["real"]["imitate"]["q1"].mean == 4.5 and table["real"]["imitate"]["q2"].variance == pytest.approx(2.0)
    assert table["real"]["non-imitate"]["q1"].n == 1 and math.isnan(table["real"]["non-imitate"]["q1"].variance)
    assert table["simulated"]["imitate"]["q1"].mean == 1.0  # never pooled with the real participants


def test_phase_table2_from_the_final_learner_or_a_refit() -> None:
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 2, 600)
    observations = np.where(rng.random(600) < 0.9, 1, 0)  # the person (almost) never matches: [a 1]
    pairs = list(zip(actions.tolist(), observations.tolist()))
    final = table2_inputs(GradientPSR().fit(actions, observations), pairs)
    stored = phase_table2("non-imitate", pairs, final)
    assert stored.source == "final learner" and stored.best is not None and stored.best.best_test[-1][1] == 1
    refit = phase_table2("non-imitate", pairs)
    assert refit.source == "refit" and sum(row.count for row in refit.rows) == 600
    assert stored.verdict in ("ideal", "not ideal") and phase_table2("pilot", pairs, final).verdict == "undetermined"
