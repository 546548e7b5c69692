"""The two-state interaction model of paper Fig. 2 as a generating model with a Bayes filter.

States (hidden in general, III-C): S0 = "matching" (runs of [0 0]) and S1 = "not matching"
(runs of [1 1]). Player 1 (the agent) picks A_t from a state-dependent policy; player 2
answers with O_t; the next state is the one O_t points to (O_t = 0: the players now match).

Parameters of one pair (all in (0, 1), the small ones << 1 as in Fig. 2):
- ``leave_match``  Pr(A = 1 | S0): player 1 breaks a match (ends a [0 0] run with [1 1]).
- ``copy_partner`` Pr(A = 0 | S1): player 1 copies player 2 (ends a [1 1] run with [0 0]).
- ``alpha``   Pr(O = 1 | S0, A = 0): player 2 breaks a match (ends a [0 0] run with [0 1]).
- ``beta``    Pr(O = 0 | S0, A = 1): player 2 switches to player 1's new behaviour at once ([1 0], rare).
- ``delta``   Pr(O = 0 | S1, A = 1): player 2 copies player 1 (ends a [1 1] run with [1 0]).
- ``epsilon`` Pr(O = 1 | S1, A = 0): player 2 moves away just as player 1 copies ([0 1], rare).
Run lengths are geometric (the discrete Poisson process the paper's run-length analysis saw).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from psr.pomdp import POMDP
from sessions.exceptions import SessionError

N_STATES, N_ACTIONS, N_OBSERVATIONS = 2, 2, 2


@dataclass(frozen=True)
class PairParameters:
    """The Fig. 2 parameters of one human-human pair (see the module docstring)."""

    leave_match: float
    copy_partner: float
    alpha: float
    beta: float
    delta: float
    epsilon: float

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not 0.0 < float(value) < 1.0:
                raise SessionError(f"pair parameter {name} must be in (0, 1), got {value!r}")

    @classmethod
    def draw(cls, rng: np.random.Generator) -> PairParameters:
        """Parameters that vary from pair to pair, in ranges that give runs of about 1-3 s at 8 Hz."""
        return cls(
            leave_match=float(rng.uniform(0.04, 0.12)),
            copy_partner=float(rng.uniform(0.04, 0.12)),
            alpha=float(rng.uniform(0.02, 0.08)),
            beta=float(rng.uniform(0.005, 0.03)),
            delta=float(rng.uniform(0.04, 0.12)),
            epsilon=float(rng.uniform(0.005, 0.03)),
        )

    def policy(self) -> np.ndarray:
        """Player 1's behaviour policy Pr(a | s).  # (n_states, n_actions)"""
        return np.array([[1 - self.leave_match, self.leave_match], [self.copy_partner, 1 - self.copy_partner]])

    def to_pomdp(self, name: str = "fig2-pair") -> POMDP:
        """The same model as a psr.pomdp.POMDP (state after the step = S_o), so psr.exact's
        belief filter and exact PSR apply: T[a, s, s'] = Pr(o = s' | s, a), O[a, s', o] = [o = s']."""
        z = self.observation_model()
        return POMDP(
            states=("match", "differ"),
            actions=("0", "1"),
            observations=("0", "1"),
            start=np.array([1.0, 0.0]),
            T=np.transpose(z, (1, 0, 2)).copy(),
            O=np.stack([np.eye(N_STATES), np.eye(N_STATES)]),
            name=name,
        )

    def observation_model(self) -> np.ndarray:
        """Pr(o | s, a) of player 2's answer.  # (n_states, n_actions, n_observations)"""
        z = np.empty((N_STATES, N_ACTIONS, N_OBSERVATIONS))
        z[0, 0] = (1 - self.alpha, self.alpha)
        z[0, 1] = (self.beta, 1 - self.beta)
        z[1, 0] = (1 - self.epsilon, self.epsilon)
        z[1, 1] = (self.delta, 1 - self.delta)
        return z


class PairFilter:
    """Bayes-optimal online predictor of O_t given the history and A_t under a known pair model.

    A forward (belief) filter: Pr(o | h, a) = sum_s b(s) Pr(o | s, a); after (a, o) the belief
    moves to the state o points to, weighted by the evidence. It has the ``OnlineLearner``
    methods ``predict`` / ``update`` / ``reset_history`` so it runs side by side with the PSR.
    """

    n_actions = N_ACTIONS
    n_observations = N_OBSERVATIONS

    def __init__(self, parameters: PairParameters, initial_belief: tuple[float, float] = (1.0, 0.0)) -> None:
        self.parameters = parameters
        self.initial_belief = np.asarray(initial_belief, dtype=float)  # (n_states,)
        self._z = parameters.observation_model()
        self.belief_ = self.initial_belief.copy()

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) for o in {0, 1}.  # (n_observations,)"""
        return self.belief_ @ self._z[:, action, :]

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Advance the belief by (a, o): the next state is S_o whatever the current one (Fig. 2)."""
        evidence = float(self.belief_ @ self._z[:, action, observation])
        if evidence <= 0.0:
            raise SessionError(f"pair model gives probability 0 to the pair [{action} {observation}]")
        self.belief_ = np.zeros(N_STATES)
        self.belief_[observation] = 1.0

    def reset_history(self) -> None:
        self.belief_ = self.initial_belief.copy()


def sample_coded(parameters: PairParameters, n_steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample (actions (T,), observations (T,), states (T,)) from the model, starting in S0."""
    if n_steps < 1:
        raise SessionError(f"n_steps must be at least 1, got {n_steps}")
    policy, z = parameters.policy(), parameters.observation_model()
    actions = np.zeros(n_steps, dtype=np.int64)
    observations = np.zeros(n_steps, dtype=np.int64)
    states = np.zeros(n_steps, dtype=np.int64)
    state = 0
    uniforms = rng.random((n_steps, 2))
    for t in range(n_steps):
        states[t] = state
        action = int(uniforms[t, 0] >= policy[state, 0])
        observation = int(uniforms[t, 1] >= z[state, action, 0])
        actions[t], observations[t] = action, observation
        state = observation
    return actions, observations, states


def bayes_error_rate(parameters: PairParameters) -> float:
    """Expected long-run 0/1 error of the Bayes predictor under the model's own policy.

    Stationary distribution of the state chain, then sum_s pi(s) sum_a Pr(a|s) min_o Pr(o|s,a).
    """
    policy, z = parameters.policy(), parameters.observation_model()
    to_s1 = np.array([sum(policy[s, a] * z[s, a, 1] for a in range(N_ACTIONS)) for s in range(N_STATES)])
    stationary_s1 = to_s1[0] / (to_s1[0] + (1 - to_s1[1]))
    pi = np.array([1 - stationary_s1, stationary_s1])
    return float(sum(pi[s] * policy[s, a] * z[s, a].min() for s in range(N_STATES) for a in range(N_ACTIONS)))
