"""The input-output HMM (EM, SQUAREM, short-run screening) and the refined PSR built on it."""

from __future__ import annotations

import numpy as np
import pytest

from psr.exact import belief_predictions
from psr.exceptions import PSRError
from psr.iohmm import InputOutputHMM
from psr.random_systems import random_pomdp
from psr.refined import RefinedPSR
from psr.sampling import sample_trajectory
from psr.spectral import SpectralPSR


def _system(seed: int, n_states: int = 3, n_actions: int = 2, n_observations: int = 2, steps: int = 8_000):
    pomdp = random_pomdp(np.random.default_rng(seed), n_states, n_actions, n_observations, "noisy", name="t")
    return pomdp, sample_trajectory(pomdp, steps, seed=seed + 1)


def _true_log_likelihood(pomdp, trajectory) -> float:
    """Mean log Pr(o_t | h_t, a_t) under the generating system (the exact filter)."""
    predictions = belief_predictions(pomdp, trajectory.actions, trajectory.observations)  # (N, O)
    return float(np.mean(np.log(predictions[np.arange(trajectory.actions.size), trajectory.observations])))


def test_the_true_model_scores_as_the_exact_filter() -> None:
    """With the generating (T, E) as its parameters, the IO-HMM's likelihood is the filter's."""
    pomdp, trajectory = _system(11)
    model = InputOutputHMM(pomdp.n_actions, pomdp.n_observations, pomdp.n_states, n_init=0, max_iter=1)
    model.fit(trajectory.actions, trajectory.observations, initial=(pomdp.T, pomdp.O))
    model.T_, model.E_, model.start_ = pomdp.T.copy(), pomdp.O.copy(), pomdp.start.copy()
    assert model.log_likelihood(trajectory.actions, trajectory.observations) == pytest.approx(
        _true_log_likelihood(pomdp, trajectory), abs=1e-9)


@pytest.mark.parametrize("accelerate", [False, True])
def test_em_fits_the_training_data_at_least_as_well_as_the_truth(accelerate: bool) -> None:
    """Maximum likelihood: with as many states as the system, EM's training likelihood reaches
    the generating model's (less a little: EM stops at a local optimum short of the maximum)."""
    pomdp, trajectory = _system(12)
    model = InputOutputHMM(pomdp.n_actions, pomdp.n_observations, pomdp.n_states, n_init=2, max_iter=150,
                           seed=0, accelerate=accelerate).fit(trajectory.actions, trajectory.observations)
    assert model.log_likelihood_ is not None
    assert model.log_likelihood_ >= _true_log_likelihood(pomdp, trajectory) - 2e-3


def test_squarem_gets_further_than_plain_em_in_the_same_number_of_steps() -> None:
    """On an aliased system where EM crawls, SQUAREM's likelihood after 60 EM steps is higher."""
    pomdp, trajectory = _system(13, n_states=6, n_actions=2, n_observations=2, steps=10_000)
    scores = {}
    for accelerate in (False, True):
        model = InputOutputHMM(2, 2, 6, n_init=1, max_iter=60, tol=0.0, seed=4, accelerate=accelerate)
        model.fit(trajectory.actions, trajectory.observations)
        assert model.n_iter_ <= 60
        scores[accelerate] = model.log_likelihood_
    assert scores[True] > scores[False]


def test_screening_continues_the_most_likely_start() -> None:
    """Short-run EM: with the generating model among the starts, screening keeps it and ends
    at least as likely as the truth, within the total step budget."""
    pomdp, trajectory = _system(14)
    model = InputOutputHMM(pomdp.n_actions, pomdp.n_observations, pomdp.n_states, n_init=4, max_iter=100,
                           seed=1, screen_iter=5)
    model.fit(trajectory.actions, trajectory.observations, initial=(pomdp.T, pomdp.O))
    assert model.n_iter_ <= 100
    assert model.log_likelihood_ is not None
    assert model.log_likelihood_ >= _true_log_likelihood(pomdp, trajectory) - 1e-4


@pytest.mark.parametrize("options", [{"n_init": -1}, {"max_iter": 0}, {"screen_iter": 0}, {"tol": float("nan")}])
def test_bad_settings_are_refused(options: dict) -> None:
    with pytest.raises(PSRError):
        InputOutputHMM(2, 2, 3, **options)


def test_refined_is_no_worse_than_spectral_and_reports_its_candidates() -> None:
    """The refinement is chosen on held-out training likelihood, so it predicts a fresh test
    sequence at least about as well as the spectral model it starts from (and here better)."""
    pomdp, trajectory = _system(15, n_states=4, n_actions=2, n_observations=3, steps=20_000)
    test = sample_trajectory(pomdp, 5_000, seed=99)
    truth = belief_predictions(pomdp, test.actions, test.observations)

    def mse(learner) -> float:
        learner.reset_history()
        errors = []
        for t, (a, o) in enumerate(zip(test.actions.tolist(), test.observations.tolist())):
            errors.append(np.mean((learner.predict(a) - truth[t]) ** 2))
            learner.advance(a, o)
        return float(np.mean(errors))

    spectral = SpectralPSR(2, 3).fit(trajectory.actions, trajectory.observations)
    refined = RefinedPSR(2, 3, max_iter=150).fit(trajectory.actions, trajectory.observations)
    report = refined.selection_report()
    assert report is not None and report["chosen"] in report["candidates"]
    assert {c["model"] for c in report["candidates"]} == {"spectral", "iohmm"}
    assert mse(refined) <= mse(spectral)
