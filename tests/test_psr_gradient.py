"""The online gradient PSR learner of paper III-C and the naive predictor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.exceptions import PSRError
from psr.gradient import GradientPSR
from psr.naive import NaivePredictor
from psr.sequences import enumerate_tests


def coin(rng: np.random.Generator, steps: int, p: float) -> tuple[np.ndarray, np.ndarray]:
    return rng.integers(0, 2, steps), (rng.random(steps) < p).astype(int)


def test_paper_defaults() -> None:
    learner = GradientPSR()
    assert len(learner.tests_) == 20 and learner.core_tests_ == enumerate_tests(2, 2, 2)
    assert learner.learning_rate(0) == pytest.approx(0.1) and learner.learning_rate(900) == pytest.approx(0.01)
    # uniform initialisation: every test of length l is predicted |O|^-l
    assert np.allclose(learner.state_, [0.5] * 4 + [0.25] * 16)
    assert np.allclose(learner.predict(1), [0.5, 0.5])
    assert learner.predict_test(((0, 1), (1, 0), (1, 1))) == pytest.approx(0.125)


def test_coin_converges_to_its_probability() -> None:
    rng = np.random.default_rng(1)
    learner = GradientPSR().fit(*coin(rng, 20_000, 0.3))
    for action in (0, 1):
        assert learner.predict(action)[1] == pytest.approx(0.3, abs=0.04)
    assert learner.predict_test(((0, 1), (1, 1))) == pytest.approx(0.09, abs=0.03)
    assert learner.predict_test(((1, 0), (0, 0))) == pytest.approx(0.49, abs=0.05)


def test_alternating_system_is_learned_and_has_rank_two() -> None:
    """o_t = t mod 2 whatever the action: two core tests suffice (linear dimension 2)."""
    rng = np.random.default_rng(2)
    steps = 4_000
    actions, observations = rng.integers(0, 2, steps), np.arange(steps) % 2
    learner = GradientPSR().fit(actions, observations)
    errors = []
    for t in range(steps, steps + 200):
        errors.append(learner.predict(int(actions[t % steps]))[t % 2] <= 0.5)
        learner.update(int(actions[t % steps]), t % 2)
    assert not any(errors)
    for method in ("qr", "svd", "condition"):
        copy = GradientPSR().fit(actions, observations)
        assert copy.discover(method).rank == 2
        assert len(copy.core_tests_) == 2
        assert copy.predict(0)[steps % 2] > 0.9  # still right after the restriction


def test_off_policy_learning_with_behaviour_probabilities() -> None:
    """Action 1 is rare (10 %); o = a with probability 0.9: the rare action is still learned."""
    rng = np.random.default_rng(3)
    steps = 30_000
    actions = (rng.random(steps) < 0.1).astype(int)
    observations = np.where(rng.random(steps) < 0.9, actions, 1 - actions)
    behaviour = np.where(actions == 1, 0.1, 0.9)
    learner = GradientPSR().fit(actions, observations, behaviour)
    assert learner.predict(1)[1] == pytest.approx(0.9, abs=0.06)
    assert learner.predict(0)[0] == pytest.approx(0.9, abs=0.06)
    assert learner.predict_test(((1, 1), (1, 1))) == pytest.approx(0.81, abs=0.1)


def test_fit_equals_update_loop_and_reset_restores_the_initial_state() -> None:
    rng = np.random.default_rng(4)
    actions, observations = coin(rng, 500, 0.4)
    fitted = GradientPSR().fit(actions, observations)
    stepped = GradientPSR()
    for a, o in zip(actions, observations):
        stepped.update(int(a), int(o))
    assert np.array_equal(fitted.extension_parameters_, stepped.extension_parameters_)
    assert np.array_equal(fitted.state_, stepped.state_)
    assert fitted.n_steps_ == 500 and fitted.prediction_history.shape == (500, 20)
    fitted.reset_history()
    assert np.array_equal(fitted.state_, fitted.initial_state_)


def test_discovery_keeps_predictions_close() -> None:
    """'No significant change in prediction error after discovery' (III-C)."""
    rng = np.random.default_rng(5)
    actions = rng.integers(0, 2, 3_000)
    observations = np.where(rng.random(3_000) < 0.9, actions, 1 - actions)
    learner = GradientPSR().fit(actions, observations)
    before = [learner.predict(a) for a in (0, 1)]
    result = learner.discover("qr")
    assert 1 <= result.rank < 20 and len(learner.core_tests_) == result.rank
    assert result.orthogonality_error < 1e-8
    for a in (0, 1):
        assert np.allclose(learner.predict(a), before[a], atol=0.05)
    learner.fit(actions[:500], observations[:500])
    assert learner.predict(1)[1] > 0.8


def test_history_limit_keeps_recent_rows() -> None:
    learner = GradientPSR(history_limit=50).fit(*coin(np.random.default_rng(6), 120, 0.5))
    history = learner.prediction_history
    assert history.shape == (50, 20)
    assert np.array_equal(history[-1], learner.state_)


@pytest.mark.parametrize(
    "arguments",
    [{"n_actions": 0}, {"learning_rate_scale": 0.0}, {"history_limit": 0}, {"tests": [()]}, {"tests": [((3, 0),)]}],
)
def test_constructor_validates(arguments: dict) -> None:
    with pytest.raises(PSRError):
        GradientPSR(**arguments)


def test_bad_steps_raise() -> None:
    learner = GradientPSR()
    with pytest.raises(PSRError):
        learner.update(2, 0)
    with pytest.raises(PSRError):
        learner.update(0, 0, behaviour_probability=0.0)
    with pytest.raises(PSRError):
        learner.fit([0, 1], [0])


@settings(max_examples=25, deadline=None)
@given(
    pairs=st.lists(st.tuples(st.integers(0, 2), st.integers(0, 1), st.floats(0.05, 1.0)), max_size=60),
    action=st.integers(0, 2),
)
def test_predictions_are_distributions(pairs: list[tuple[int, int, float]], action: int) -> None:
    learner = GradientPSR(n_actions=3, n_observations=2)
    for a, o, p in pairs:
        learner.update(a, o, behaviour_probability=p)
    probabilities = learner.predict(action)
    assert probabilities.shape == (2,) and probabilities.sum() == pytest.approx(1.0)
    assert np.all((probabilities >= 0) & (probabilities <= 1))
    assert np.all((learner.state_ >= 1e-4) & (learner.state_ <= 1))
    assert 1e-4 <= learner.predict_test(((action, 1), (0, 0))) <= 1


def test_naive_predictor_repeats_the_last_observation() -> None:
    naive = NaivePredictor(n_actions=2, n_observations=3)
    assert np.allclose(naive.predict(0), 1 / 3)
    naive.update(1, 2)
    assert naive.predict(0).argmax() == 2 and naive.predict(1)[2] == pytest.approx(1 - 2e-4)
    assert naive.predict(0).sum() == pytest.approx(1.0)
    assert naive.predict_test(((0, 2), (1, 2))) == pytest.approx((1 - 2e-4) ** 2)
    assert naive.predict_test(((0, 1),)) == pytest.approx(1e-4)
    naive.reset_history()
    assert np.allclose(naive.predict(1), 1 / 3)
    with pytest.raises(PSRError):
        naive.update(0, 3)


def test_advance_moves_the_state_without_learning() -> None:
    rng = np.random.default_rng(8)
    actions, observations = rng.integers(0, 2, 2_000), np.arange(2_000) % 2
    learner = GradientPSR().fit(actions, observations)
    parameters = learner.extension_parameters_.copy()
    steps = learner.n_steps_
    for t in range(2_000, 2_010):
        assert learner.predict(0)[t % 2] > 0.9
        learner.advance(int(rng.integers(2)), t % 2)
    assert np.array_equal(parameters, learner.extension_parameters_) and learner.n_steps_ == steps
    learner.update(0, 0)  # learning resumes after unlearned steps
    assert learner.n_steps_ == steps + 1


def test_discovery_from_counts_of_the_trajectory() -> None:
    from psr.discovery import dynamics_matrix_from_counts

    rng = np.random.default_rng(9)
    actions, observations = rng.integers(0, 2, 20_000), (rng.random(20_000) < 0.3).astype(int)
    learner = GradientPSR().fit(actions, observations)
    counts = dynamics_matrix_from_counts(actions, observations, learner.core_tests_, 2, 2, max_history_length=2)
    result = learner.discover("svd", dynamics=counts)
    assert result.rank == 1 and len(learner.core_tests_) == 1  # an i.i.d. coin has linear dimension 1
    assert learner.predict(0)[1] == pytest.approx(0.3, abs=0.05)


def test_fit_after_weighted_updates_equals_the_update_loop() -> None:
    rng = np.random.default_rng(10)
    actions, observations = coin(rng, 300, 0.4)
    fitted, stepped = GradientPSR(), GradientPSR()
    for learner in (fitted, stepped):
        for a, o in zip(actions[:5], observations[:5]):
            learner.update(int(a), int(o), behaviour_probability=0.8)
    fitted.fit(actions[5:], observations[5:])
    for a, o in zip(actions[5:], observations[5:]):
        stepped.update(int(a), int(o))
    assert np.array_equal(fitted.extension_parameters_, stepped.extension_parameters_)
    assert np.array_equal(fitted.state_, stepped.state_)
    assert np.array_equal(fitted.executions_, stepped.executions_)


def test_bounded_cache_gives_the_same_learning(monkeypatch: pytest.MonkeyPatch) -> None:
    import psr.gradient_fast as gradient_fast
    import psr.gradient_tables as gradient_tables

    rng = np.random.default_rng(11)
    actions, observations = rng.integers(0, 3, 400), rng.integers(0, 3, 400)
    reference = GradientPSR(n_actions=3, n_observations=3).fit(actions, observations)
    monkeypatch.setattr(gradient_tables, "CACHE_LIMIT", 8)
    monkeypatch.setattr(gradient_fast, "NODE_LIMIT", 8)
    bounded = GradientPSR(n_actions=3, n_observations=3).fit(actions, observations)
    assert len(bounded._table.entries) <= 8 and len(bounded._fast.nodes) <= 8
    assert np.array_equal(reference.extension_parameters_, bounded.extension_parameters_)
    assert np.array_equal(reference.executions_, bounded.executions_)


@settings(max_examples=25, deadline=None)
@given(pairs=st.lists(st.tuples(st.integers(0, 1), st.integers(0, 2)), max_size=30), action=st.integers(0, 1))
def test_naive_predictions_are_distributions(pairs: list[tuple[int, int]], action: int) -> None:
    naive = NaivePredictor(n_actions=2, n_observations=3)
    for a, o in pairs:
        naive.update(a, o)
    probabilities = naive.predict(action)
    assert probabilities.sum() == pytest.approx(1.0) and np.all((probabilities > 0) & (probabilities < 1))
    if pairs:
        assert probabilities.argmax() == pairs[-1][1]


@pytest.mark.parametrize("alphabet", [(2, 2, 2), (3, 2, 2), (2, 2, 1)])
def test_fast_unweighted_path_equals_the_general_step(alphabet: tuple[int, int, int]) -> None:
    """psr.gradient_fast (fit and unit-weight update) reproduces the general step to 1e-12."""
    n_a, n_o, length = alphabet
    rng = np.random.default_rng(12)
    actions, observations = rng.integers(0, n_a, 1_500), rng.integers(0, n_o, 1_500)
    fast, general = GradientPSR(n_a, n_o, length), GradientPSR(n_a, n_o, length)
    fast.fit(actions[:700], observations[:700])
    fast.advance(int(actions[700]), int(observations[700]))
    for a, o in zip(actions[701:800], observations[701:800]):
        fast.update(int(a), int(o))
    fast.reset_history()
    fast.fit(actions[800:], observations[800:])
    for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())):
        if t == 700:
            general.advance(a, o)
            continue
        if t == 800:
            general.reset_history()
        general._step(a, o, 1.0)  # the reference arithmetic of III-C
    assert np.allclose(fast.extension_parameters_, general.extension_parameters_, rtol=0, atol=1e-12)
    assert np.allclose(fast.state_, general.state_, rtol=0, atol=1e-12)
    assert np.allclose(fast.prediction_history, general.prediction_history, rtol=0, atol=1e-12)
    assert np.array_equal(fast.executions_, general.executions_) and fast.n_steps_ == general.n_steps_


def test_fast_path_keeps_its_store_invariants_and_matches_after_discovery() -> None:
    """The marker column of psr.gradient_fast stays exactly 1 on parameters, both ring copies
    hold the same state, and a fast fit continued after discovery still equals the general step."""
    rng = np.random.default_rng(5)
    actions = rng.integers(0, 2, 3_000)
    observations = np.where(rng.random(3_000) < 0.85, actions, 1 - actions)
    fast, general = GradientPSR(), GradientPSR()
    fast.fit(actions[:1_500], observations[:1_500])
    for a, o in zip(actions[:1_500].tolist(), observations[:1_500].tolist()):
        general._step(a, o, 1.0)
    fast.discover()
    general.discover()
    assert fast.core_tests_ == general.core_tests_ and len(fast.core_tests_) < 20
    fast.fit(actions[1_500:], observations[1_500:])
    for a, o in zip(actions[1_500:].tolist(), observations[1_500:].tolist()):
        general._step(a, o, 1.0)
    k, n_ext = len(fast.core_tests_), len(fast.extension_tests_)
    store = fast._s.store
    assert np.array_equal(store[:n_ext, k], np.ones(n_ext))
    pairs = store[n_ext:].reshape(-1, 2, k + 1)
    assert np.array_equal(pairs[:, 0, :k], pairs[:, 1, :k])
    assert np.array_equal(pairs[:, :, k], np.tile([0.0, 1.0], (pairs.shape[0], 1)))
    assert np.array_equal(fast.state_, fast._s.ring[fast._s.pos - 1])
    assert np.allclose(fast.extension_parameters_, general.extension_parameters_, rtol=0, atol=1e-12)
    assert np.allclose(fast.prediction_history, general.prediction_history, rtol=0, atol=1e-12)
    assert np.array_equal(fast.executions_, general.executions_)


def test_copies_and_pickles_learn_on_their_own_store() -> None:
    import copy
    import pickle

    rng = np.random.default_rng(8)
    actions, observations = rng.integers(0, 2, 800), rng.integers(0, 2, 800)
    original = GradientPSR().fit(actions[:400], observations[:400])
    for clone in (copy.deepcopy(original), pickle.loads(pickle.dumps(original))):
        assert clone.extension_parameters_.base is clone._s.store and clone._s.ring.base is clone._s.store
        assert np.array_equal(clone.executions_, original.executions_)
        clone.fit(actions[400:], observations[400:])
        reference = GradientPSR().fit(actions, observations)
        assert np.array_equal(clone.extension_parameters_, reference.extension_parameters_)
        assert np.array_equal(clone.executions_, reference.executions_)
    assert np.array_equal(original.extension_parameters_, GradientPSR().fit(actions[:400], observations[:400]).extension_parameters_)


@pytest.mark.parametrize("alphabet", [(2, 2, 2), (3, 2, 2), (2, 3, 1)])
def test_fit_predict_gives_the_online_predictions(alphabet: tuple[int, int, int]) -> None:
    """fit_predict's row t is what predict(a_t) said just before step t was learned."""
    n_a, n_o, length = alphabet
    rng = np.random.default_rng(13)
    actions, observations = rng.integers(0, n_a, 600), rng.integers(0, n_o, 600)
    batch, stepped = GradientPSR(n_a, n_o, length), GradientPSR(n_a, n_o, length)
    predictions = batch.fit_predict(actions, observations)
    expected = []
    for a, o in zip(actions.tolist(), observations.tolist()):
        expected.append(stepped.predict(a).copy())
        stepped.update(a, o)
    assert np.allclose(predictions, np.array(expected), rtol=0, atol=1e-9)
    assert np.array_equal(batch.extension_parameters_, stepped.extension_parameters_)


def test_discovery_threshold_chosen_from_the_learners_own_data() -> None:
    """The recorded pairs line up with the recorded states, and the noise factor of discovery's
    threshold is chosen by held-out likelihood (on a rank-2 system it keeps few tests)."""
    rng = np.random.default_rng(14)
    actions = rng.integers(0, 2, 6_000)
    observations = np.where(rng.random(6_000) < 0.85, actions, 1 - actions)
    learner = GradientPSR(history_limit=3_000).fit(actions, observations)
    assert np.array_equal(learner.recent_pairs, (actions * 2 + observations)[-3_000:])
    stepped = GradientPSR(history_limit=3_000)
    for a, o in zip(actions[:50].tolist(), observations[:50].tolist()):
        stepped.update(a, o, behaviour_probability=0.5)
    assert np.array_equal(stepped.recent_pairs, (actions * 2 + observations)[:50])
    choice = learner.select_noise_factor()
    assert choice["noise_factor"] in (0.5, 1.0, 2.0, 4.0, 8.0) and len(choice["candidates"]) >= 3
    assert all(np.isfinite(c["log_likelihood"]) for c in choice["candidates"])
    result = learner.discover("qr", noise_factor="select")
    assert learner.discovery_selection_["noise_factor"] == choice["noise_factor"]
    assert 1 <= result.rank < 20 and len(learner.core_tests_) == result.rank
    assert learner.predict(0)[0] > 0.75
    with pytest.raises(PSRError):
        GradientPSR().fit(actions[:200], observations[:200]).discover(noise_factor=-1.0)


@pytest.mark.parametrize("discover", [False, True])
def test_fast_online_predictions_equal_the_reference_step(discover: bool) -> None:
    """fit_predict's predictions and parameters (psr.gradient_fast) equal predict + the general
    step (the reference arithmetic of III-C) to 1e-12, with the paper's 20 tests and after
    discovery (windows that complete different numbers of rows), across several runs."""
    rng = np.random.default_rng(21)
    actions = rng.integers(0, 2, 9_000)
    observations = np.where(rng.random(9_000) < 0.85, actions, 1 - actions)
    fast, reference = GradientPSR(), GradientPSR()
    start = 0
    if discover:
        fast.fit(actions[:3_000], observations[:3_000])
        for a, o in zip(actions[:3_000].tolist(), observations[:3_000].tolist()):
            reference._step(a, o, 1.0)
        fast.discover()
        reference.discover()
        assert fast.core_tests_ == reference.core_tests_ and len(fast.core_tests_) < 20
        start = 3_000
    pieces = [fast.fit_predict(actions[i : i + 2_500], observations[i : i + 2_500]) for i in range(start, 9_000, 2_500)]
    expected = []
    for a, o in zip(actions[start:].tolist(), observations[start:].tolist()):
        expected.append(reference.predict(a).copy())
        reference._step(a, o, 1.0)
    assert np.allclose(np.concatenate(pieces), np.array(expected), rtol=0, atol=1e-12)
    assert np.allclose(fast.extension_parameters_, reference.extension_parameters_, rtol=0, atol=1e-12)
    assert np.allclose(fast.state_, reference.state_, rtol=0, atol=1e-12)
    assert np.allclose(fast.prediction_history, reference.prediction_history, rtol=0, atol=1e-12)
    assert np.array_equal(fast.executions_, reference.executions_)


@pytest.mark.parametrize("name", ["1d.noisy", "ejs4"])
def test_fast_path_equals_the_plain_step_on_a_benchmark_file(pomdp_dir, name: str) -> None:
    """On a sampled sequence of a standard file with two actions and two observations (the
    paper's 20 tests), fit_predict (psr.gradient_fast) gives the predictions and parameters of
    predict + the plain per-step update (psr.gradient_step) to 1e-12."""
    from psr.pomdp import parse_pomdp
    from psr.sampling import sample_trajectory

    pomdp = parse_pomdp((pomdp_dir / f"{name}.POMDP").read_text(), name)
    data = sample_trajectory(pomdp, 6_000, seed=3)
    fast, plain = GradientPSR(), GradientPSR()
    assert len(fast.tests_) == 20
    predictions = np.concatenate([fast.fit_predict(data.actions[i : i + 2_000], data.observations[i : i + 2_000])
                                  for i in range(0, 6_000, 2_000)])
    expected = []
    for a, o in zip(data.actions.tolist(), data.observations.tolist()):
        expected.append(plain.predict(a).copy())
        plain._step(a, o, 1.0)
    assert np.allclose(predictions, np.array(expected), rtol=0, atol=1e-12)
    assert np.allclose(fast.extension_parameters_, plain.extension_parameters_, rtol=0, atol=1e-12)
    assert np.allclose(fast.prediction_history, plain.prediction_history, rtol=0, atol=1e-12)
    assert np.array_equal(fast.executions_, plain.executions_)
