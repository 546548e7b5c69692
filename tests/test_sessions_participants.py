"""Statistics of the simulated participants: Fig. 2 pairs and intent players."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sessions.coding import code_sequence
from sessions.exceptions import SessionError
from sessions.pair_model import PairParameters
from sessions.participants import HumanHumanPair, IntentParticipant, load_behaviour_csv


def _run_lengths(observations: np.ndarray, value: int) -> list[int]:
    runs, current = [], 0
    for o in observations.tolist():
        if o == value:
            current += 1
        elif current:
            runs.append(current)
            current = 0
    return runs


def test_pair_streams_code_back_and_have_the_fig2_pattern() -> None:
    pair = HumanHumanPair(seed=3)
    stream = pair.generate(20000)
    actions, observations = code_sequence(stream.xs, stream.ys)
    assert np.array_equal(actions, stream.actions) and np.array_equal(observations, stream.observations)
    pairs = list(zip(stream.actions.tolist(), stream.observations.tolist()))
    # after [0 0], [1 0] is rare (beta); after [1 1], [0 1] is rare (epsilon) - III-C
    after00 = [pairs[t + 1] for t in range(len(pairs) - 1) if pairs[t] == (0, 0)]
    after11 = [pairs[t + 1] for t in range(len(pairs) - 1) if pairs[t] == (1, 1)]
    assert after00.count((1, 0)) < 0.05 * len(after00) and after00.count((0, 0)) > 0.7 * len(after00)
    assert after11.count((0, 1)) < 0.05 * len(after11) and after11.count((1, 1)) > 0.7 * len(after11)
    # run lengths of matching are geometric: mean ~ 1 / Pr(leave S0)
    p = pair.parameters
    leave0 = (1 - p.leave_match) * p.alpha + p.leave_match * (1 - p.beta)
    runs = _run_lengths(stream.observations, 0)
    assert abs(np.mean(runs) - 1 / leave0) < 0.15 / leave0


def test_pairs_vary_and_bayes_filter_beats_the_naive_predictor() -> None:
    params = {HumanHumanPair(seed=s).parameters for s in range(6)}
    assert len(params) == 6
    pair = HumanHumanPair(seed=0)
    stream = pair.generate(5000)
    bayes = pair.bayes_predictor()
    errors = []
    for a, o in zip(stream.actions.tolist(), stream.observations.tolist()):
        errors.append(bayes.predict(a)[o] <= 0.5)
        bayes.update(a, o)
    naive = np.mean(stream.observations[1:] != stream.observations[:-1])
    assert abs(np.mean(errors) - pair.expected_bayes_error()) < 0.015
    assert np.mean(errors) < naive - 0.03


def test_pair_parameters_are_validated() -> None:
    with pytest.raises(SessionError, match="alpha"):
        PairParameters(0.1, 0.1, 1.5, 0.01, 0.1, 0.01)


def test_load_behaviour_csv_reads_and_reports_errors(tmp_path: Path) -> None:
    good = tmp_path / "pair.csv"
    good.write_text("x,y\nNone,Nod\nNod,Nod\nNod,Talk\n")
    stream = load_behaviour_csv(good)
    assert stream.actions.tolist() == [0, 0, 0] and stream.observations.tolist() == [1, 0, 1]
    bad_header = tmp_path / "h.csv"
    bad_header.write_text("a,b\nNod,Nod\n")
    with pytest.raises(SessionError, match=r"h.csv:1: header"):
        load_behaviour_csv(bad_header)
    bad_symbol = tmp_path / "s.csv"
    bad_symbol.write_text("x,y\nNod,Nod\nNod,Wave\n")
    with pytest.raises(SessionError, match=r"s.csv:3: unknown behaviour 'Wave'"):
        load_behaviour_csv(bad_symbol)
    with pytest.raises(SessionError, match="no such file"):
        load_behaviour_csv(tmp_path / "missing.csv")


def _play_against(participant: IntentParticipant, robot_copies: bool, n: int = 2000) -> float:
    """A robot that copies (or never copies) the participant's last behaviour; fraction of changes."""
    rng = np.random.default_rng(1)
    robot = "None"
    changes = 0
    previous = participant.behaviour
    for _ in range(n):
        if robot_copies:
            robot = previous
        else:
            robot = [b for b in ("Nod", "Talk", "None") if b != previous][int(rng.integers(2))]
        now = participant.step(robot)
        changes += now != previous
        previous = now
    return changes / n


def test_intent_participant_changes_when_unsatisfied_and_answers_the_survey() -> None:
    # imitate intent: a copying robot keeps her calm, a contrary robot makes her change often
    calm = _play_against(IntentParticipant("imitate", seed=1), robot_copies=True)
    restless = _play_against(IntentParticipant("imitate", seed=1), robot_copies=False)
    assert restless > 1.2 * calm
    impatient = _play_against(IntentParticipant("imitate", seed=1, adapt_to_partner=False), robot_copies=False)
    assert impatient > 2 * restless  # without allowing the robot its reaction time she changes far sooner
    # non-imitate: the other way round
    happy = IntentParticipant("non-imitate", seed=2)
    calm_n = _play_against(happy, robot_copies=False)
    unhappy = IntentParticipant("non-imitate", seed=2)
    restless_n = _play_against(unhappy, robot_copies=True)
    assert restless_n > 2 * max(calm_n, 1e-3)
    assert happy.survey().q2 > unhappy.survey().q2
    answers = unhappy.survey()
    assert 1 <= answers.q1 <= 6 and 1 <= answers.q2 <= 6 and answers.simulated
    assert "simulated" in answers.q3


def _slow_copier(participant: IntentParticipant, delay: int, n: int = 600) -> float:
    """A robot that shows her gesture ``delay`` steps after she shows it; her satisfaction."""
    shown = [participant.behaviour] * delay
    robot = "None"
    for _ in range(n):
        shown.append(participant.behaviour)
        robot = shown.pop(0) if len(shown) > delay else robot
        participant.step(robot)
    return participant.satisfaction()


def test_she_allows_a_slow_robot_its_reaction_time() -> None:
    """A robot that shows her gesture three steps after her change (1 Hz): she learns to wait
    that long and is satisfied far more often than if she judged at once (docs/sessions-loop.md)."""
    patient = IntentParticipant("imitate", seed=3, step_rate_hz=1.0)
    assert patient.grace_steps() == 2  # REACTION_PRIOR_S before any answer
    satisfied = _slow_copier(patient, delay=2)
    assert patient.grace_steps() == 3 and set(patient.reaction_steps_) == {3}
    impatient = IntentParticipant("imitate", seed=3, step_rate_hz=1.0, adapt_to_partner=False)
    assert satisfied > _slow_copier(impatient, delay=2) + 0.2


def test_tendency_to_mimic_makes_her_copy_the_robot() -> None:
    mimic = IntentParticipant("non-imitate", tendency_to_mimic=0.5, seed=4)
    copies = 0
    robot = "Talk"
    for t in range(400):
        robot = ("Nod", "Talk", "None")[(t // 10) % 3]
        copies += mimic.step(robot) == robot
    plain = IntentParticipant("non-imitate", tendency_to_mimic=0.0, seed=4)
    plain_copies = sum(plain.step(("Nod", "Talk", "None")[(t // 10) % 3]) == ("Nod", "Talk", "None")[(t // 10) % 3] for t in range(400))
    assert copies > plain_copies + 50
    with pytest.raises(SessionError, match="intent"):
        IntentParticipant("dance")


def test_pair_filter_equals_the_psr_belief_filter_of_the_same_pomdp() -> None:
    from psr.exact import BeliefFilter

    pair = HumanHumanPair(seed=5)
    stream = pair.generate(300)
    ours, exact = pair.bayes_predictor(), BeliefFilter(pair.parameters.to_pomdp())
    for a, o in zip(stream.actions.tolist(), stream.observations.tolist()):
        np.testing.assert_allclose(ours.predict(a), exact.predict(a), atol=1e-12)
        ours.update(a, o)
        exact.update(a, o)


def test_misread_pair_filter_reduces_to_the_clean_one_and_beats_it_on_misread_data() -> None:
    from sessions.pair_model import PairFilter
    from sessions.pair_noise import NoisyPairFilter

    pair = HumanHumanPair(seed=3)
    stream = pair.generate(300)
    clean, zero = PairFilter(pair.parameters), NoisyPairFilter(pair.parameters, 0.0)
    for a, o in zip(stream.actions.tolist(), stream.observations.tolist()):
        np.testing.assert_allclose(zero.predict(a), clean.predict(a), atol=1e-12)
        clean.update(a, o)
        zero.update(a, o)
    noisy_pair = HumanHumanPair(seed=3, misread=0.08)
    noisy = noisy_pair.generate(4000)
    coded = code_sequence(noisy.xs, noisy.ys)
    assert np.array_equal(coded[0], noisy.actions) and np.array_equal(coded[1], noisy.observations)
    exact, naive_model = noisy_pair.bayes_predictor(), PairFilter(pair.parameters)
    loss_exact = loss_naive = 0.0
    for a, o in zip(noisy.actions.tolist(), noisy.observations.tolist()):
        p_exact, p_naive = exact.predict(a), naive_model.predict(a)
        assert abs(p_exact.sum() - 1) < 1e-9
        loss_exact -= np.log(p_exact[o])
        loss_naive -= np.log(max(p_naive[o], 1e-12))
        exact.update(a, o)
        try:
            naive_model.update(a, o)
        except SessionError:
            naive_model.reset_history()
    assert loss_exact < loss_naive  # the exact filter of the misread model is the better model of misread data
    with pytest.raises(SessionError, match="misread"):
        HumanHumanPair(seed=1, misread=0.9)
