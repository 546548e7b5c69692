"""Exact predictions of a known POMDP: belief filter, system-dynamics matrix, exact linear PSR.

The outcome vector of a test t = a1 o1 ... ak ok is u(t) = M_{a1 o1} ... M_{ak ok} 1 with
M_ao[s, s'] = T[a, s, s'] O[a, s', o], so Pr(t | h) = b_h^T u(t) for the belief b_h
(Littman, Sutton and Singh's outcome matrix). The system-dynamics matrix D (paper II-B) has
D[i, j] = Pr(t_j | h_i); its rank is the linear dimension. Its row space is spanned by the
reachable beliefs (closed under b -> b^T M_ao) and its column space by the outcome vectors
(closed under u -> M_ao u), so core tests are found by extending core tests one pair at a
time (a test that is a linear combination of others stays one after any prefix), without
enumerating every test. The exact linear PSR (II-A) then has state p(h) = b_h^T U_Q and
parameters m_t solving G U_Q m_t = G u(t), G coordinates of D's column space; it is returned
as the shared :class:`psr.linear.LinearPSR` structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.linear import LinearPSR
from psr.pomdp import POMDP
from psr.sequences import Test

RANK_TOLERANCE = 1e-8
"""Relative singular-value threshold for spans and ranks. On every file in
../shared/data/pomdp the computed ranks are the same for any threshold from 1e-5 to 1e-10
(the files round to 6 decimals; numerical noise is near 1e-16), so the choice is not critical."""


class BeliefFilter:
    """Ground-truth Pr(o | h, a) by Bayes' rule on the hidden-state belief."""

    def __init__(self, pomdp: POMDP) -> None:
        self.pomdp = pomdp
        self.belief_ = pomdp.start.copy()  # (S,)

    def reset(self) -> None:
        self.belief_ = self.pomdp.start.copy()

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) for every o.  # (O,)"""
        probabilities: npt.NDArray[np.float64] = (self.belief_ @ self.pomdp.T[action]) @ self.pomdp.O[action]
        return probabilities

    def update(self, action: int, observation: int) -> None:
        """b <- b^T M_ao / Pr(o | h, a); an impossible observation raises PSRError."""
        unnormalised = self.belief_ @ self.pomdp.observable_operator(action, observation)
        total = unnormalised.sum()
        if total <= 0:
            raise PSRError(
                f"{self.pomdp.name}: observation {self.pomdp.observations[observation]!r} after action "
                f"{self.pomdp.actions[action]!r} is impossible in this model"
            )
        self.belief_ = unnormalised / total


def belief_predictions(pomdp: POMDP, actions: np.ndarray, observations: np.ndarray) -> np.ndarray:
    """Pr(o | h_t, a_t) for every step t of one sequence from the start.  # (N, O)"""
    operators = np.stack([[pomdp.observable_operator(a, o) for o in range(pomdp.n_observations)]
                          for a in range(pomdp.n_actions)])  # (A, O, S, S)
    step_matrices = np.einsum("aij,ajo->aio", pomdp.T, pomdp.O)  # (A, S, O)
    out = np.empty((len(actions), pomdp.n_observations))
    belief = pomdp.start.copy()
    for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())):
        out[t] = belief @ step_matrices[a]
        belief = belief @ operators[a, o]
        total = belief.sum()
        if total <= 0:
            raise PSRError(f"{pomdp.name}: step {t}: observation {o} after action {a} is impossible")
        belief /= total
    return out


def outcome_vector(pomdp: POMDP, test: Test) -> np.ndarray:
    """u(t)[s] = Pr(t succeeds | s): M_{a1 o1} ... M_{ak ok} 1.  # (S,)"""
    vector = np.ones(pomdp.n_states)
    for a, o in reversed(test):
        vector = pomdp.observable_operator(a, o) @ vector
    return vector


def history_belief(pomdp: POMDP, history: Test) -> tuple[np.ndarray, float]:
    """The belief after a history and its probability given its actions (0 if impossible)."""
    belief = pomdp.start.copy()
    for a, o in history:
        belief = belief @ pomdp.observable_operator(a, o)
    total = float(belief.sum())
    return (belief / total if total > 0 else belief), total


def system_dynamics_matrix(pomdp: POMDP, histories: list[Test], tests: list[Test]) -> np.ndarray:
    """D[i, j] = Pr(t_j | h_i) (II-B); rows of impossible histories are NaN.  # (H, T)"""
    outcomes = np.stack([outcome_vector(pomdp, t) for t in tests], axis=1) if tests else np.zeros((pomdp.n_states, 0))
    rows = []
    for history in histories:
        belief, probability = history_belief(pomdp, history)
        rows.append(belief @ outcomes if probability > 0 else np.full(len(tests), np.nan))
    return np.array(rows).reshape(len(histories), len(tests))


def _operators(pomdp: POMDP) -> np.ndarray:
    """M_ao for every pair, in (a, o) order.  # (A * O, S, S)"""
    return np.stack([pomdp.observable_operator(a, o) for a in range(pomdp.n_actions)
                     for o in range(pomdp.n_observations)])


def _closed_span(seed: np.ndarray, operators: np.ndarray, tolerance: float, rows: bool) -> np.ndarray:
    """Orthonormal basis (r, S) of the smallest span containing ``seed`` and closed under every
    operator: v -> v^T M (``rows``, beliefs) or v -> M v (outcome vectors). SVD at each round."""
    basis = (seed / np.linalg.norm(seed))[None, :]
    while True:
        images = basis @ operators if rows else np.einsum("mij,rj->mri", operators, basis)
        stacked = np.vstack([basis, images.reshape(-1, basis.shape[1])])
        triangular = np.linalg.qr(stacked, mode="r")  # same singular values, (S, S) at most
        _, singular, right = np.linalg.svd(triangular, full_matrices=False)
        size = int((singular > tolerance * singular[0]).sum())
        if size == basis.shape[0]:
            return right[:size]
        basis = right[:size]


def belief_span(pomdp: POMDP, tolerance: float = RANK_TOLERANCE) -> np.ndarray:
    """Orthonormal basis of the span of every reachable belief (the row space of D).  # (r_b, S)"""
    return _closed_span(pomdp.start, _operators(pomdp), tolerance, rows=True)


def outcome_span(pomdp: POMDP, tolerance: float = RANK_TOLERANCE) -> np.ndarray:
    """Orthonormal basis of the span of every outcome vector u(t).  # (r_u, S)"""
    return _closed_span(np.ones(pomdp.n_states), _operators(pomdp), tolerance, rows=False)


def _dynamics_coordinates(pomdp: POMDP, tolerance: float) -> tuple[np.ndarray, int]:
    """G (k, S): u -> G u maps an outcome vector to coordinates of its column of D.

    rank D = rank(B W^T) for the belief basis B and outcome basis W; G = L^T B with L the
    left singular vectors of B W^T kept at the tolerance.
    """
    beliefs = belief_span(pomdp, tolerance)
    outcomes = outcome_span(pomdp, tolerance)
    left, singular, _ = np.linalg.svd(beliefs @ outcomes.T, full_matrices=False)
    rank = int((singular > tolerance).sum())
    return left[:, :rank].T @ beliefs, beliefs.shape[0]


def _grow_span(basis: list[np.ndarray], vector: np.ndarray, tolerance: float) -> bool:
    """Add ``vector`` to the orthonormal ``basis`` if it leaves the span; returns whether it did."""
    norm = np.linalg.norm(vector)
    if norm <= 1e-300:
        return False
    residual = vector / norm
    if basis:
        matrix = np.array(basis)  # (n, k)
        for _ in range(2):  # Gram-Schmidt twice for numerical orthogonality
            residual = residual - matrix.T @ (matrix @ residual)
    size = np.linalg.norm(residual)
    if size <= tolerance:
        return False
    basis.append(residual / size)
    return True


@dataclass(frozen=True)
class LinearDimension:
    """The rank of the system-dynamics matrix and the core tests that realise it."""

    rank: int
    core_tests: tuple[Test, ...]
    belief_rank: int  # dimension of the span of reachable beliefs (>= rank)
    max_length: int | None


def _search_core_tests(pomdp: POMDP, coordinates: np.ndarray, max_length: int | None,
                       tolerance: float) -> list[Test]:
    """Core tests length by length: the candidates of length l + 1 are the one-pair prefix
    extensions a o q of the core tests q of length l (epsilon at the start); among them the
    one furthest from the span found so far is taken while its relative residual exceeds
    ``tolerance`` (column pivoting, which keeps the exact PSR well conditioned)."""
    operators = _operators(pomdp).reshape(pomdp.n_actions, pomdp.n_observations, pomdp.n_states, pomdp.n_states)
    rank = coordinates.shape[0]
    basis = np.zeros((0, rank))
    core: list[Test] = []
    level: list[tuple[Test, np.ndarray]] = [((), np.ones(pomdp.n_states))]
    length = 0
    while level and len(core) < rank and (max_length is None or length < max_length):
        length += 1
        tests = [((a, o),) + t for t, _ in level for a in range(pomdp.n_actions) for o in range(pomdp.n_observations)]
        outcomes = np.stack([operators[a, o] @ u for _, u in level for a in range(pomdp.n_actions)
                             for o in range(pomdp.n_observations)], axis=1)  # (S, m)
        columns = coordinates @ outcomes  # (k, m)
        norms = np.linalg.norm(columns, axis=0)
        usable = norms > 1e-300
        columns = columns[:, usable] / norms[usable]
        outcomes, tests = outcomes[:, usable], [t for t, keep in zip(tests, usable) if keep]
        residual = columns - basis.T @ (basis @ columns)
        level = []
        while len(core) < rank and residual.shape[1]:
            sizes = np.linalg.norm(residual, axis=0)
            best = int(np.argmax(sizes))
            if sizes[best] <= tolerance:
                break
            direction = residual[:, best] / sizes[best]
            direction -= basis.T @ (basis @ direction)  # re-orthogonalise
            direction /= np.linalg.norm(direction)
            basis = np.vstack([basis, direction])
            core.append(tests[best])
            level.append((tests[best], outcomes[:, best]))
            residual = residual - np.outer(direction, direction @ residual)
    return core


def linear_dimension(pomdp: POMDP, max_length: int | None = None,
                     tolerance: float = RANK_TOLERANCE) -> LinearDimension:
    """Linear dimension and core tests from the exact system-dynamics matrix (II-B).

    The rank is that of D over every history and every test (see the module docstring).
    Core tests are searched breadth first (shortest first, lexicographic within a length).
    ``max_length`` limits the core tests to that length; the rank reported is then that of D
    over every history and the tests up to ``max_length`` (possibly below the full one).
    """
    if max_length is not None and max_length < 1:
        raise PSRError(f"max_length must be at least 1, got {max_length}")
    coordinates, belief_rank = _dynamics_coordinates(pomdp, tolerance)
    core: list[Test] = []
    for relative in (1e-6, tolerance):  # loosen only if the first threshold misses some
        core = _search_core_tests(pomdp, coordinates, max_length, relative)
        if len(core) == coordinates.shape[0]:
            break
    core.sort(key=lambda t: (len(t), t))
    return LinearDimension(len(core), tuple(core), belief_rank, max_length)


def exact_linear_psr(pomdp: POMDP, tolerance: float = RANK_TOLERANCE) -> LinearPSR:
    """Build the exact linear PSR: core tests from :func:`linear_dimension`, weights solving
    G U_Q m_t = G u(t) in the coordinates G of D's columns (a k x k system)."""
    found = linear_dimension(pomdp, tolerance=tolerance)
    coordinates, _ = _dynamics_coordinates(pomdp, tolerance)  # (k, S)
    core_outcomes = np.stack([outcome_vector(pomdp, q) for q in found.core_tests], axis=1)  # (S, k)
    inverse = np.linalg.inv(coordinates @ core_outcomes)  # (k, k)
    n_a, n_o, k = pomdp.n_actions, pomdp.n_observations, found.rank
    m_ao = np.zeros((n_a, n_o, k))
    M_ao = np.zeros((n_a, n_o, k, k))
    for a in range(n_a):
        for o in range(n_o):
            operator = pomdp.observable_operator(a, o)
            m_ao[a, o] = inverse @ (coordinates @ operator.sum(axis=1))
            M_ao[a, o] = inverse @ (coordinates @ (operator @ core_outcomes))
    initial = pomdp.start @ core_outcomes
    return LinearPSR(found.core_tests, m_ao, M_ao, initial)


class ExactPSR(OnlineLearner):
    """The Bayes-optimal predictor of a known POMDP, as its exact linear PSR (II-A).

    The parameters live in a :class:`psr.linear.LinearPSR` (``model_``), but the state is
    updated *without* the [1e-4, 1] restriction of III-C (it would bias an exact model):
    p(hao) = p(h)^T M_ao / p(h)^T m_ao. Predictions are clipped to [0, 1] against rounding.
    ``update`` only advances the state (there is nothing to learn); ``advance`` is the same.
    """

    def __init__(self, pomdp: POMDP, tolerance: float = RANK_TOLERANCE) -> None:
        self.pomdp = pomdp
        self.tolerance = tolerance
        self.n_actions = pomdp.n_actions
        self.n_observations = pomdp.n_observations
        self.model_ = exact_linear_psr(pomdp, tolerance)
        self.core_tests_ = self.model_.core_tests
        self.state_ = self.model_.initial_state.copy()  # Pr(Q | h)  (k,)

    def predict(self, action: int) -> np.ndarray:
        self._check_action(action)
        probabilities: npt.NDArray[np.float64] = self.model_.m_ao[action] @ self.state_  # (O,)
        return np.clip(probabilities, 0.0, 1.0)

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        self.advance(action, observation)

    def advance(self, action: int, observation: int) -> None:
        """p(hao) = p(h)^T M_ao / p(h)^T m_ao (II-A); an impossible observation raises PSRError."""
        self._check_action(action)
        self._check_observation(observation)
        normaliser = float(self.state_ @ self.model_.m_ao[action, observation])
        if normaliser <= 1e-300:
            raise PSRError(f"{self.pomdp.name}: observation {observation} after action {action} is impossible")
        self.state_ = (self.state_ @ self.model_.M_ao[action, observation]) / normaliser

    def predict_test(self, test: Test) -> float:
        if not test:
            return 1.0
        return float(np.clip(self.state_ @ self.model_.test_vector(test), 0.0, 1.0))

    def reset_history(self) -> None:
        self.state_ = self.model_.initial_state.copy()
