"""The spectral PSR learner: accuracy on a known system, valid predictions, online refits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psr.evaluation import advance_without_learning, evaluate_online, naive_error_rate
from psr.exact import ExactPSR, belief_predictions
from psr.exceptions import PSRError
from psr.pomdp import parse_pomdp
from psr.sampling import sample_trajectory
from psr.spectral import SpectralPSR


@pytest.fixture
def tiger(pomdp_dir: Path):
    return parse_pomdp((pomdp_dir / "tiger.95.POMDP").read_text(), "tiger.95")


def test_spectral_learns_tiger_close_to_exact(tiger) -> None:
    train = sample_trajectory(tiger, 30_000, seed=1)
    test = sample_trajectory(tiger, 2_000, seed=2)
    truth = belief_predictions(tiger, test.actions, test.observations)
    model = SpectralPSR(3, 2, rank=2).fit(train.actions, train.observations)
    assert model.rank_ == 2
    model.reset_history()
    learned = evaluate_online(model, test.actions, test.observations, truth, learn=False)
    uniform = float(np.mean((truth - 0.5) ** 2))
    assert learned.mse < 2e-3 < uniform  # far better than knowing nothing
    # the exact model is the floor
    exact = evaluate_online(ExactPSR(tiger), test.actions, test.observations, truth, learn=False)
    assert exact.mse < 1e-20


def test_observation_window_and_refinement_fit(tiger) -> None:
    train = sample_trajectory(tiger, 20_000, seed=6)
    test = sample_trajectory(tiger, 1_000, seed=7)
    truth = belief_predictions(tiger, test.actions, test.observations)
    model = SpectralPSR(3, 2, rank=2, observation_history_length=3, refinements=1, min_count=5)
    model.fit(train.actions, train.observations).reset_history()
    assert evaluate_online(model, test.actions, test.observations, truth, learn=False).mse < 3e-3


def test_rank_from_the_data_finds_tiger_dimension(tiger) -> None:
    train = sample_trajectory(tiger, 50_000, seed=5)
    assert SpectralPSR(3, 2).fit(train.actions, train.observations).rank_ == 2


def test_online_refits_on_a_doubling_schedule(tiger) -> None:
    data = sample_trajectory(tiger, 5_000, seed=3)
    model = SpectralPSR(3, 2, rank=2, first_fit=1_000)
    assert np.allclose(model.predict(0), 0.5)  # nothing learned yet: uniform
    for a, o in zip(data.actions.tolist(), data.observations.tolist()):
        model.update(a, o, behaviour_probability=1 / 3)
    assert model.n_fitted_ == 4_000  # fits after 1000, 2000 and 4000 steps
    probabilities = model.predict(0)
    assert np.isclose(probabilities.sum(), 1.0) and 0.3 < probabilities[0] < 0.7


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n_actions=st.integers(1, 3), n_observations=st.integers(2, 4),
       rank=st.integers(1, 6))
def test_predictions_are_probabilities_on_any_data(seed: int, n_actions: int, n_observations: int, rank: int) -> None:
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, n_actions, 400)
    observations = rng.integers(0, n_observations, 400)
    model = SpectralPSR(n_actions, n_observations, rank=rank, first_fit=50, test_length=2, history_length=2,
                        observation_history_length=0).fit(actions, observations)
    for a, o in zip(actions[:60].tolist(), observations[:60].tolist()):
        for action in range(n_actions):
            p = model.predict(action)
            assert np.all((p >= 0) & (p <= 1)) and np.isclose(p.sum(), 1.0)
        assert 0.0 <= model.predict_test(((a, o), (a, o))) <= 1.0
        model.update(a, o)


def test_advance_does_not_learn(tiger) -> None:
    data = sample_trajectory(tiger, 3_000, seed=4)
    model = SpectralPSR(3, 2, rank=2).fit(data.actions, data.observations)
    before = model.B_ao_.copy()
    advance = advance_without_learning(model)
    for a, o in zip(data.actions[:100].tolist(), data.observations[:100].tolist()):
        advance(a, o)
    assert np.array_equal(before, model.B_ao_)


@pytest.mark.parametrize(
    "kwargs",
    [dict(rank=0), dict(test_length=0), dict(history_length=0), dict(first_fit=0), dict(refinements=-1),
     dict(test_length=9), dict(observation_history_length=-1)],
)
def test_constructor_validates(kwargs) -> None:
    with pytest.raises(PSRError):
        SpectralPSR(3, 2, **kwargs)


def test_bad_updates_are_refused() -> None:
    model = SpectralPSR(2, 2)
    with pytest.raises(PSRError):
        model.update(2, 0)
    with pytest.raises(PSRError):
        model.update(0, 0, behaviour_probability=0.0)
    with pytest.raises(PSRError):
        model.fit(np.array([0, 1]), np.array([0]))


def test_naive_error_rate_by_hand() -> None:
    assert naive_error_rate(np.array([0, 0, 1, 1, 1, 0])) == pytest.approx(3 / 6)


def test_selection_finds_the_rank_of_a_random_system() -> None:
    """A 4-state aliased system with linear dimension 4: the held-out likelihood picks rank 4."""
    from psr.exact import linear_dimension
    from psr.random_systems import random_pomdp

    system = random_pomdp(np.random.default_rng(3), 4, 2, 2, "noisy")
    assert linear_dimension(system).rank == 4
    train = sample_trajectory(system, 40_000, seed=3)
    model = SpectralPSR(2, 2).fit(train.actions, train.observations)
    assert model.rank_ == 4
    report = model.selection_report()
    assert report["chosen"]["rank"] == 4 and report["validation_steps"] == 8_000
    assert len(report["candidates"]) > 1 and all("log_likelihood_by_rank" in c for c in report["candidates"])


def test_selection_searches_test_lengths_a_cycle_needs() -> None:
    """A deterministic 7-state cycle showing two observations: its phase shows only in six
    steps of the past, so lengths 1-3 cannot reach its linear dimension 7. The upward search
    over test lengths goes on until it does, and the model then predicts exactly."""
    from psr.exact import linear_dimension
    from psr.random_systems import random_pomdp

    system = random_pomdp(np.random.default_rng(3), 7, 1, 2, "deterministic")
    assert linear_dimension(system).rank == 7
    train = sample_trajectory(system, 5_000, seed=3)
    test = sample_trajectory(system, 1_000, seed=4)
    model = SpectralPSR(1, 2).fit(train.actions, train.observations)
    assert model.rank_ == 7 and model.test_length_ == 6
    tried = {c["test_length"] for c in model.selection_report()["candidates"]}
    assert tried == set(range(1, 7))  # and stops at the first length that predicts the held-back part perfectly
    short = SpectralPSR(1, 2, test_length=3).fit(train.actions, train.observations)
    truth = belief_predictions(system, test.actions, test.observations)
    for learner, bound in ((model, 1e-9), (short, None)):
        learner.reset_history()
        mse = evaluate_online(learner, test.actions, test.observations, truth, learn=False).mse
        if bound is not None:
            assert mse < bound
        else:
            assert mse > 1e-3


def test_candidate_lengths_grow_with_a_small_alphabet_only() -> None:
    """Lengths 1-3 are always candidates where the matrices fit (shuttle's 3 x 5 pairs: 3615
    tests of length 3); longer ones only while the tests stay few (one action, two
    observations: up to length 10, 2046 tests)."""
    from psr.spectral_selection import SEARCH_TESTS, candidate_configs

    def lengths(n_actions: int, n_observations: int) -> set[int]:
        return {c.test_length for c in candidate_configs(n_actions, n_observations, None, None, None)}

    assert lengths(3, 5) == {1, 2, 3}
    assert lengths(1, 2) == set(range(1, 11)) and SEARCH_TESTS < 2 ** 12 - 2  # length 11: 4094 tests
    assert lengths(2, 2) == {1, 2, 3, 4, 5}
    assert all(c.observation_history_length == 0 for c in candidate_configs(1, 3, None, None, None))
    assert {c.test_length for c in candidate_configs(2, 2, 2, None, None)} == {2}


def test_selection_never_reads_the_test_file(pomdp_dir: Path, tmp_path: Path, capsys) -> None:
    """The same training file with two different test files: the same choice of rank and
    lengths, and the same training figures."""
    learner, train_steps = "spectral", 6_000
    import json

    from app.cli import main

    model = str(pomdp_dir / "tiger.95.POMDP")
    files = {}
    for name, steps, seed in (("train", train_steps, 1), ("test_a", 2_000, 2), ("test_b", 500, 3)):
        files[name] = tmp_path / f"{name}.csv"
        assert main(["psr", "sample", model, "--steps", str(steps), "--seed", str(seed), "-o", str(files[name])]) == 0
    capsys.readouterr()
    reports = []
    for test in ("test_a", "test_b"):
        assert main(["psr", "evaluate", str(files["train"]), "--learner", learner, "--model", model,
                     "--test", str(files[test]), "--json"]) == 0
        reports.append(json.loads(capsys.readouterr().out))
    assert reports[0]["test"]["steps"] == 2_000 and reports[1]["test"]["steps"] == 500
    assert reports[0]["selection"] == reports[1]["selection"] and reports[0]["rank"] == reports[1]["rank"]
    assert reports[0]["selection"] is not None and reports[0]["train"] == reports[1]["train"]
    assert reports[0]["test"]["mse"] != reports[1]["test"]["mse"]  # the test files did differ
