"""The random test worlds of the family benchmark: aliased, valid, irreducible, reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from psr.exceptions import PSRError
from psr.random_systems import irreducible, random_pomdp


def test_irreducibility_by_hand() -> None:
    assert irreducible(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))  # a 3-cycle
    assert not irreducible(np.eye(3))  # three closed classes
    assert not irreducible(np.array([[0.5, 0.5], [0.0, 1.0]]))  # state 1 never returns to 0


@pytest.mark.parametrize("kind", ["deterministic", "noisy"])
@pytest.mark.parametrize(("n_states", "n_actions", "n_observations"), [(3, 1, 2), (5, 1, 4), (7, 2, 3), (12, 3, 4)])
def test_systems_are_valid_aliased_and_irreducible(kind: str, n_states: int, n_actions: int,
                                                   n_observations: int) -> None:
    for seed in range(20):
        system = random_pomdp(np.random.default_rng(seed), n_states, n_actions, n_observations, kind)
        assert np.allclose(system.T.sum(axis=2), 1.0) and np.allclose(system.O.sum(axis=2), 1.0)
        assert irreducible(system.T.mean(axis=0))
        likeliest = system.O.argmax(axis=2)  # the observation each state mostly shows
        assert len(np.unique(likeliest[0])) < n_states  # aliasing: two states look alike
        again = random_pomdp(np.random.default_rng(seed), n_states, n_actions, n_observations, kind)
        assert np.array_equal(system.T, again.T) and np.array_equal(system.O, again.O)


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(PSRError):
        random_pomdp(np.random.default_rng(0), 1, 1, 2, "noisy")
    with pytest.raises(PSRError):
        random_pomdp(np.random.default_rng(0), 3, 1, 2, "chaotic")
