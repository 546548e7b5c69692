"""Random POMDPs with aliased states: test worlds wider than any one benchmark file.

Each system has ``n_states`` hidden states but fewer distinct observation profiles than
states (aliasing: several states look alike, so a learner must use memory). Two kinds:

- ``"deterministic"``: every action maps each state to one next state (a random function,
  made a permutation on half the actions so the chain does not collapse) and every state
  emits its profile's observation with certainty;
- ``"noisy"``: transition rows are sparse Dirichlet draws (a few likely successors), and each
  state emits its profile's observation with probability 0.6-0.9, the rest spread at random.

Every system is irreducible under the uniform random policy (each state reaches every
other): one trajectory then visits all of it, so a model learned from one trajectory can be
measured on another from the start distribution. A draw that is not (several closed classes,
e.g. a permutation with two cycles and one action) is drawn again from the same generator.

The start distribution is uniform. Used by benchmarks/psr_random_family.py and the tests.
"""

from __future__ import annotations

import numpy as np

from psr.exceptions import PSRError
from psr.pomdp import POMDP

KINDS = ("deterministic", "noisy")
MAX_DRAWS = 1000


def random_pomdp(rng: np.random.Generator, n_states: int, n_actions: int, n_observations: int,
                 kind: str, name: str = "random") -> POMDP:
    """One random aliased POMDP (see the module docstring)."""
    if kind not in KINDS:
        raise PSRError(f"unknown kind {kind!r}; known: {', '.join(KINDS)}")
    if n_states < 2 or n_actions < 1 or n_observations < 2:
        raise PSRError(f"need >= 2 states, >= 1 action and >= 2 observations, got {n_states}, {n_actions}, {n_observations}")
    for _ in range(MAX_DRAWS):
        T, O, profile, labels = _draw(rng, n_states, n_actions, n_observations, kind)
        if irreducible(T.mean(axis=0)):
            break
    else:
        raise PSRError(f"no irreducible {kind} system of {n_states} states in {MAX_DRAWS} draws")
    return POMDP(
        states=tuple(f"s{i}" for i in range(n_states)),
        actions=tuple(f"a{i}" for i in range(n_actions)),
        observations=tuple(f"o{i}" for i in range(n_observations)),
        start=np.full(n_states, 1.0 / n_states), T=T, O=O, name=name,
    )


def irreducible(transition: np.ndarray) -> bool:
    """Whether every state reaches every other under the (n, n) transition matrix."""
    n = transition.shape[0]
    reach = (transition > 0) | np.eye(n, dtype=bool)
    for _ in range(max(1, int(np.ceil(np.log2(n))))):  # paths of length up to 2^k
        reach = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
    return bool(reach.all())


def _draw(rng: np.random.Generator, n_states: int, n_actions: int, n_observations: int,
          kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One draw of (T, O, state profiles, profile labels) (module docstring)."""
    n_profiles = max(2, min(n_observations, n_states - 1))  # fewer profiles than states: aliasing
    profile = np.concatenate([np.arange(n_profiles), rng.integers(0, n_profiles, n_states - n_profiles)])
    rng.shuffle(profile)
    labels = rng.permutation(n_observations)[:n_profiles]  # observation shown by each profile
    T = np.zeros((n_actions, n_states, n_states))
    O = np.zeros((n_actions, n_states, n_observations))
    for a in range(n_actions):
        if kind == "deterministic":
            successor = rng.permutation(n_states) if a % 2 == 0 else rng.integers(0, n_states, n_states)
            T[a, np.arange(n_states), successor] = 1.0
            O[a, np.arange(n_states), labels[profile]] = 1.0
        else:
            for s in range(n_states):
                support = rng.choice(n_states, size=min(n_states, 3), replace=False)
                T[a, s, support] = rng.dirichlet(np.full(support.size, 0.7))
            for s in range(n_states):
                keep = rng.uniform(0.6, 0.9)
                O[a, s] = (1.0 - keep) * rng.dirichlet(np.ones(n_observations))
                O[a, s, labels[profile[s]]] += keep
    return T, O, profile, labels
