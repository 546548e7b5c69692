"""A Fig. 2 pair seen through an imperfect behaviour recogniser, with its exact Bayes filter.

The paper's human-human streams were coded from recognised behaviours (III-A), so now and
then a behaviour is misread. Here each player's true behaviour is recorded wrongly with
probability ``misread`` (as one of the two other behaviours, at random), and the III-B
coding is applied to the *recorded* behaviours. The true Fig. 2 state then becomes hidden.

Exact filter: the hidden state after step t is (x_t, y_t, recorded y_t), 27 states. One step
draws A*, O* from the Fig. 2 model in state [x_{t-1} != y_{t-1}], plays them out as true
behaviours (a player who need not change keeps its behaviour; one who must differ picks
one of the two others at random, as sessions.participants.render_behaviours), records both
with misreads and emits the coded pair (A_t, O_t) = ([x~_t != y~_{t-1}], [y~_t != x~_t]).
The kernel K[s, a, o, s'] is enumerated once; Pr(o | h, a) = Pr(a, o | h) / Pr(a | h).
"""

from __future__ import annotations

import itertools

import numpy as np

from sessions.exceptions import SessionError
from sessions.pair_model import PairParameters
from sessions.records import BEHAVIOURS

N_B = len(BEHAVIOURS)
STATES = list(itertools.product(range(N_B), range(N_B), range(N_B)))  # (x, y, recorded y)
STATE_INDEX = {state: i for i, state in enumerate(STATES)}
NONE_INDEX = BEHAVIOURS.index("None")


def _others(b: int) -> list[int]:
    return [c for c in range(N_B) if c != b]


def _read(true: int, misread: float) -> list[tuple[int, float]]:
    """(recorded behaviour, probability) for a true behaviour."""
    return [(true, 1.0 - misread)] + [(c, misread / 2) for c in _others(true)]


def noisy_kernel(parameters: PairParameters, misread: float) -> np.ndarray:
    """K[s, a, o, s'] = Pr(coded pair (a, o), next hidden state s' | hidden state s).  # (27, 2, 2, 27)"""
    if not 0.0 <= misread < 2.0 / 3.0:
        raise SessionError(f"misread must be in [0, 2/3), got {misread}")
    policy, z = parameters.policy(), parameters.observation_model()
    kernel = np.zeros((len(STATES), 2, 2, len(STATES)))
    for s, (x_prev, y_prev, y_rec_prev) in enumerate(STATES):
        fig2_state = int(x_prev != y_prev)
        for a_true in (0, 1):
            for o_true in (0, 1):
                p_ao = policy[fig2_state, a_true] * z[fig2_state, a_true, o_true]
                for x, p_x in _play(a_true, x_prev, y_prev):
                    for y, p_y in _play(o_true, y_prev, x):
                        for x_rec, p_xr in _read(x, misread):
                            for y_rec, p_yr in _read(y, misread):
                                a, o = int(x_rec != y_rec_prev), int(y_rec != x_rec)
                                kernel[s, a, o, STATE_INDEX[(x, y, y_rec)]] += p_ao * p_x * p_y * p_xr * p_yr
    return kernel


def _play(change: int, own_prev: int, partner: int) -> list[tuple[int, float]]:
    """A player's true behaviour: 0 -> copy ``partner``; 1 -> differ (keep own if it differs)."""
    if change == 0:
        return [(partner, 1.0)]
    if own_prev != partner:
        return [(own_prev, 1.0)]
    return [(c, 0.5) for c in _others(partner)]


class NoisyPairFilter:
    """Bayes-optimal Pr(o | h, a) for the coded stream of a misread Fig. 2 pair (OnlineLearner methods)."""

    n_actions = 2
    n_observations = 2

    def __init__(self, parameters: PairParameters, misread: float) -> None:
        self.parameters = parameters
        self.misread = float(misread)
        self._kernel = noisy_kernel(parameters, misread)  # (27, 2, 2, 27)
        self._emission = self._kernel.sum(axis=3)  # (27, 2, 2) Pr(a, o | s)
        start = STATE_INDEX[(NONE_INDEX, NONE_INDEX, NONE_INDEX)]
        self.initial_belief = np.zeros(len(STATES))
        self.initial_belief[start] = 1.0
        self.belief_ = self.initial_belief.copy()

    def predict(self, action: int) -> np.ndarray:
        joint = self.belief_ @ self._emission[:, action, :]  # (2,) Pr(a, o | h)
        total = joint.sum()
        return joint / total if total > 0 else np.full(2, 0.5)

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        belief = self.belief_ @ self._kernel[:, action, observation, :]
        total = belief.sum()
        if total <= 0:
            raise SessionError(f"misread pair model gives probability 0 to the pair [{action} {observation}]")
        self.belief_ = belief / total

    def reset_history(self) -> None:
        self.belief_ = self.initial_belief.copy()


def sample_noisy(parameters: PairParameters, misread: float, n_steps: int, rng: np.random.Generator) -> tuple[list[str], list[str]]:
    """Recorded behaviour streams (x~, y~) of ``n_steps`` steps of a misread Fig. 2 pair."""
    if n_steps < 1:
        raise SessionError(f"n_steps must be at least 1, got {n_steps}")
    policy, z = parameters.policy(), parameters.observation_model()
    x_prev = y_prev = NONE_INDEX
    xs: list[str] = []
    ys: list[str] = []
    for _ in range(n_steps):
        state = int(x_prev != y_prev)
        a_true = int(rng.random() >= policy[state, 0])
        o_true = int(rng.random() >= z[state, a_true, 0])
        x = _pick(_play(a_true, x_prev, y_prev), rng)
        y = _pick(_play(o_true, y_prev, x), rng)
        xs.append(BEHAVIOURS[_pick(_read(x, misread), rng)])
        ys.append(BEHAVIOURS[_pick(_read(y, misread), rng)])
        x_prev, y_prev = x, y
    return xs, ys


def _pick(options: list[tuple[int, float]], rng: np.random.Generator) -> int:
    u, cumulative = rng.random(), 0.0
    for value, probability in options:
        cumulative += probability
        if u < cumulative:
            return value
    return options[-1][0]
