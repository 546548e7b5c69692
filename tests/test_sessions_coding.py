"""Known-answer tests of the imitation coding of paper III-B."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sessions.coding import code_sequence, code_step, person_behaviour, robot_behaviour_for
from sessions.exceptions import SessionError
from sessions.records import BEHAVIOURS

behaviour = st.sampled_from(BEHAVIOURS)


def test_code_step_known_answers() -> None:
    # robot copies the person's last behaviour and the person keeps it: [0 0]
    assert code_step("Nod", "Nod", "Nod") == (0, 0)
    # robot copies, person changes away: [0 1]
    assert code_step("Nod", "Nod", "Talk") == (0, 1)
    # robot does something else, person follows the robot: [1 0]
    assert code_step("Talk", "Nod", "Talk") == (1, 0)
    # robot does something else, person keeps her own: [1 1]
    assert code_step("Talk", "Nod", "Nod") == (1, 1)
    # first step: Y_{-1} is "None" (at rest)
    assert code_step("None", None, "Nod") == (0, 1)


def test_code_sequence_follows_the_paper_example() -> None:
    # III-C: after [0 0], player 2 changes -> [0 1]; then [1 1] unless player 1 changes to match
    xs = ["None", "Nod", "Nod", "Nod", "Talk"]
    ys = ["Nod", "Nod", "Talk", "Talk", "Talk"]
    actions, observations = code_sequence(xs, ys)
    assert list(zip(actions.tolist(), observations.tolist())) == [(0, 1), (0, 0), (0, 1), (1, 1), (0, 0)]


def test_person_behaviour_majority_ties_and_no_hand() -> None:
    assert person_behaviour(["Nod", "Talk", "Nod", None]) == "Nod"
    # a tie goes to the label seen last among the tied ones
    assert person_behaviour(["Nod", "Talk", "Talk", "Nod"]) == "Nod"
    assert person_behaviour(["Talk", "Nod", None, "Talk", "Nod", None]) == "Nod"
    # no-hand frames do not vote; a step without any vote keeps the previous behaviour
    assert person_behaviour([None, None, "Talk"]) == "Talk"
    assert person_behaviour([None, None], previous="Talk") == "Talk"
    assert person_behaviour([]) == "None"
    with pytest.raises(SessionError, match="frame label 'Wave'"):
        person_behaviour(["Wave"])


@given(st.sampled_from([0, 1]), behaviour, st.one_of(st.none(), behaviour), st.integers(0, 2**31))
def test_robot_behaviour_realises_the_action(action: int, y_prev: str, current: str | None, seed: int) -> None:
    x_next = robot_behaviour_for(action, y_prev, np.random.default_rng(seed), current=current)
    assert x_next in BEHAVIOURS
    assert code_step(x_next, y_prev, "Nod")[0] == action


def test_robot_behaviour_rule_keeps_a_differing_behaviour_and_spreads_otherwise() -> None:
    rng = np.random.default_rng(0)
    assert robot_behaviour_for(1, "Nod", rng, current="Talk") == "Talk"
    picks = {robot_behaviour_for(1, "Nod", rng, current="Nod") for _ in range(50)}
    assert picks == {"Talk", "None"}
    with pytest.raises(SessionError):
        robot_behaviour_for(2, "Nod", rng)


@given(st.lists(st.tuples(behaviour, behaviour), min_size=1, max_size=40))
def test_code_sequence_agrees_with_definition(pairs: list[tuple[str, str]]) -> None:
    xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    actions, observations = code_sequence(xs, ys)
    for t in range(len(xs)):
        y_prev = "None" if t == 0 else ys[t - 1]
        assert actions[t] == int(xs[t] != y_prev)
        assert observations[t] == int(ys[t] != xs[t])
