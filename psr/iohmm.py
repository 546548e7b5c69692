"""An input-output hidden Markov model learned by EM (Baum-Welch with actions as inputs).

The model is the POMDP's own form: s_t ~ T[a_t, s_{t-1}, :], o_t ~ E[a_t, s_t, :] (the
actions are inputs, not emitted), so with as many states as a POMDP it can represent it
exactly. It is the likelihood peer of the PSR learners (benchmarks/psr_random_family.py) and
the model :mod:`psr.refined` refines a spectral estimate into.

EM (Bengio and Frasconi's input-output HMM; Rabiner's scaled forward-backward):

- E-step: alpha_t = Pr(s_t | a_1..t, o_1..t), beta_t the scaled backward messages, c_t the
  one-step normalisers (log-likelihood sum_t log c_t); gamma_t = alpha_t beta_t and
  xi_t(s, s') = alpha_{t-1}(s) T[a_t, s, s'] E[a_t, s', o_t] beta_t(s') / c_t.
- M-step: T[a] proportional to sum_{t: a_t = a} xi_t, E[a, s, o] to sum over t with
  (a_t, o_t) = (a, o) of gamma_t(s), each with ``pseudo_count`` added to every cell.

The passes run over ``chunks`` contiguous pieces of the sequence at once (one numpy call per
position inside a piece, the pieces side by side), so an iteration on 10^6 steps takes well
under a second. Each piece starts from the boundary message of the previous iteration
(exact at a fixed point; the first iteration starts from uniform messages), so an
iteration's E-step is exact up to how far the filter remembers one iteration's change.

Prediction starts from the average state occupancy sum_t gamma_t / N (like the spectral
learner's b_*: a test sequence need not start where training started).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.sequences import Test


class InputOutputHMM(OnlineLearner):
    """An IO-HMM with ``n_states`` hidden states fitted by EM from ``n_init`` starts.

    ``initial`` (optional): (T (A, S, S), E (A, S, O)) to start EM from (e.g. the spectral
    model's clustering in :mod:`psr.refined`); it is tried first, then ``n_init`` random
    starts (Dirichlet rows) from ``seed``; the run with the highest training likelihood is kept.
    ``accelerate``: SQUAREM extrapolation between EM steps (same fixed points, far fewer steps
    to reach them on slowly converging, aliased systems); off by default (plain Baum-Welch).
    ``screen_iter``: with several starts, run each only this many EM steps, then continue only
    the most likely one to ``max_iter`` (short-run EM, Biernacki, Celeux and Govaert, CSDA 41,
    2003): nearly the cost of one start. None (default): every start runs to ``max_iter``.
    """

    def __init__(self, n_actions: int, n_observations: int, n_states: int, n_init: int = 3,
                 max_iter: int = 300, tol: float = 1e-7, pseudo_count: float = 1e-3,
                 seed: int | None = None, chunks: int | None = None, accelerate: bool = False,
                 screen_iter: int | None = None) -> None:
        if n_actions < 1 or n_observations < 1 or n_states < 1:
            raise PSRError(f"IO-HMM: need at least one action, observation and state, got "
                           f"{n_actions}, {n_observations}, {n_states}")
        if n_init < 0 or max_iter < 1 or not tol >= 0 or not pseudo_count >= 0:
            raise PSRError("IO-HMM: n_init >= 0, max_iter >= 1, tol >= 0 and pseudo_count >= 0 are required")
        if screen_iter is not None and screen_iter < 1:
            raise PSRError(f"IO-HMM: screen_iter must be >= 1 or None, got {screen_iter}")
        self.n_actions, self.n_observations, self.n_states = int(n_actions), int(n_observations), int(n_states)
        self.n_init, self.max_iter, self.tol, self.pseudo_count = int(n_init), int(max_iter), float(tol), float(pseudo_count)
        self.seed, self.chunks, self.accelerate = seed, chunks, bool(accelerate)
        self.screen_iter = None if screen_iter is None else int(screen_iter)
        self.T_: np.ndarray | None = None  # (A, S, S)
        self.E_: np.ndarray | None = None  # (A, S, O)
        self.start_: np.ndarray | None = None  # (S,) average occupancy
        self.log_likelihood_: float | None = None  # per step, training data
        self.n_iter_: int = 0
        self.belief_: np.ndarray | None = None

    # ------------------------------------------------------------------------------ fitting
    def fit(self, actions: np.ndarray, observations: np.ndarray,
            initial: tuple[np.ndarray, np.ndarray] | None = None) -> InputOutputHMM:
        """EM on one trajectory from every start; keeps the best; returns self."""
        actions = np.asarray(actions, dtype=np.int64)
        observations = np.asarray(observations, dtype=np.int64)
        if actions.shape != observations.shape or actions.ndim != 1 or actions.size < 2:
            raise PSRError("IO-HMM: actions and observations must be equal-length 1-D sequences of 2 or more steps")
        if actions.min() < 0 or actions.max() >= self.n_actions or observations.min() < 0 \
                or observations.max() >= self.n_observations:
            raise PSRError("IO-HMM: action or observation index out of range")
        rng = np.random.default_rng(self.seed)
        starts = [] if initial is None else [tuple(np.array(x, dtype=float) for x in initial)]
        A, S, O = self.n_actions, self.n_states, self.n_observations
        for _ in range(self.n_init):
            starts.append((rng.dirichlet(np.ones(S), size=(A, S)), rng.dirichlet(np.ones(O), size=(A, S))))
        if not starts:
            raise PSRError("IO-HMM: no start (n_init = 0 and no initial model)")
        for T, E in starts:
            if T.shape != (A, S, S) or E.shape != (A, S, O):
                raise PSRError(f"IO-HMM: initial model shapes {T.shape}, {E.shape} differ from {(A, S, S)}, {(A, S, O)}")
        screen = self.screen_iter if self.screen_iter is not None and len(starts) > 1 else None
        best: tuple[np.ndarray, np.ndarray, np.ndarray, float, int] | None = None
        for T, E in starts:
            result = self._em(actions, observations, _normalised(T), _normalised(E), screen or self.max_iter)
            if best is None or result[3] > best[3]:
                best = result
        assert best is not None  # starts is not empty
        if screen is not None and screen < self.max_iter:  # short-run EM: only the winner goes on
            ran = best[4]
            best = self._em(actions, observations, best[0], best[1], self.max_iter - ran)
            best = best[:4] + (best[4] + ran,)
        self.T_, self.E_, self.start_, self.log_likelihood_, self.n_iter_ = best
        self.reset_history()
        return self

    def _em(self, actions: np.ndarray, observations: np.ndarray, T: np.ndarray, E: np.ndarray,
            max_iter: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
        """EM from (T, E) until the likelihood gains less than ``tol`` a step or ``max_iter``
        EM steps ran: plain, or SQUAREM-accelerated (``accelerate``)."""
        em = _EMStep(actions, observations, self.n_states, self.n_actions, self.n_observations,
                     self.pseudo_count, self.chunks)
        if self.accelerate and max_iter >= 3:  # a SQUAREM cycle is 3 EM steps
            return _squarem(em, T, E, max_iter, self.tol)
        previous, iteration = -np.inf, 0
        log_likelihood, occupancy = -np.inf, np.full(self.n_states, 1.0 / self.n_states)
        for iteration in range(1, max(max_iter, 1) + 1):  # noqa: B007 (read after the loop: the iterations run)
            T, E, log_likelihood, occupancy = em(T, E)
            if log_likelihood - previous < self.tol:
                break
            previous = log_likelihood
        return T, E, occupancy, log_likelihood, iteration

    # ------------------------------------------------------------------ the online interface
    def _fitted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(T, E, start, belief) of a fitted model; PSRError before :meth:`fit`."""
        if self.T_ is None or self.E_ is None or self.start_ is None or self.belief_ is None:
            raise PSRError("IO-HMM: fit() first")
        return self.T_, self.E_, self.start_, self.belief_

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) = belief^T T[a] E[a].  # (n_observations,)"""
        self._check_action(action)
        T, E, _, belief = self._fitted()
        probabilities: npt.NDArray[np.float64] = (belief @ T[action]) @ E[action]
        return probabilities

    def advance(self, action: int, observation: int) -> None:
        """Bayes' rule on the belief; an (almost) impossible step restarts from the occupancy."""
        self._check_action(action)
        self._check_observation(observation)
        T, E, start, belief = self._fitted()
        belief = (belief @ T[action]) * E[action, :, observation]
        total = belief.sum()
        self.belief_ = belief / total if total > 1e-300 else start.copy()

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Advance only: the model is fitted in batch (:meth:`fit`)."""
        self.advance(action, observation)

    def predict_test(self, test: Test) -> float:
        T, E, _, vector = self._fitted()
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
            vector = (vector @ T[a]) * E[a, :, o]
        return float(np.clip(vector.sum(), 0.0, 1.0))

    def reset_history(self) -> None:
        self.belief_ = None if self.start_ is None else self.start_.copy()

    def log_likelihood(self, actions: np.ndarray, observations: np.ndarray) -> float:
        """Mean log Pr(o_t | h_t, a_t) of a sequence from the occupancy start (no learning)."""
        T, E, start, _ = self._fitted()
        belief, total = start.copy(), 0.0
        for a, o in zip(np.asarray(actions).tolist(), np.asarray(observations).tolist()):
            belief = (belief @ T[a]) * E[a, :, o]
            c = belief.sum()
            total += float(np.log(max(c, 1e-300)))
            belief = belief / c if c > 1e-300 else start.copy()
        return total / max(len(actions), 1)


class _EMStep:
    """One EM step (E-step on the whole sequence, then the M-step) as a map (T, E) -> (T', E').

    Holds the sequence laid out in pieces and each piece's boundary messages, which every call
    moves on (see the module docstring)."""

    def __init__(self, actions: np.ndarray, observations: np.ndarray, n_states: int, n_actions: int,
                 n_observations: int, pseudo_count: float, chunks: int | None) -> None:
        n, S, A, O = actions.size, n_states, n_actions, n_observations
        self.n, self.S, self.A, self.O, self.pseudo_count = n, S, A, O, pseudo_count
        self.chunks = chunks or max(1, min(4096, n // 64))
        length = -(-n // self.chunks)
        pad = self.chunks * length - n
        # padded steps use a pseudo action A with T = identity and E = 1 (they change nothing)
        self.a_grid = np.concatenate([actions, np.full(pad, A)]).reshape(self.chunks, length)
        self.o_grid = np.concatenate([observations, np.zeros(pad, dtype=np.int64)]).reshape(self.chunks, length)
        self.order = np.argsort(actions * O + observations, kind="stable")  # steps grouped by pair
        self.pair_bounds = np.searchsorted((actions * O + observations)[self.order], np.arange(A * O + 1))
        self.forward_start = np.full((self.chunks, S), 1.0 / S)
        self.backward_end = np.ones((self.chunks, S))

    def __call__(self, T: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """(T', E', the per-step log-likelihood of (T, E), the state occupancy under (T, E))."""
        n, S, A, O, order, pair_bounds = self.n, self.S, self.A, self.O, self.order, self.pair_bounds
        T_pad = np.concatenate([T, np.eye(S)[None]], axis=0)
        E_pad = np.concatenate([E, np.ones((1, S, O))], axis=0)
        emission = E_pad[self.a_grid, :, self.o_grid]  # (C, L, S)
        alpha, scale = _forward(T_pad, emission, self.a_grid, self.forward_start)
        beta, entering = _backward(T_pad, emission, self.a_grid, self.backward_end)
        log_likelihood = float(np.log(scale.reshape(-1)[:n]).sum()) / n
        # the first n flattened steps are the sequence (padding is at the end)
        alpha_prev = np.concatenate([self.forward_start[:, None, :], alpha[:, :-1]], axis=1).reshape(-1, S)[:n][order]
        gamma = (alpha * beta).reshape(-1, S)[:n][order]  # (N, S), grouped by pair
        gamma /= gamma.sum(axis=1, keepdims=True)
        occupancy = gamma.mean(axis=0)
        weighted = (emission * beta).reshape(-1, S)[:n][order]  # E[a_t, :, o_t] beta_t
        T_counts = np.zeros_like(T)
        E_counts = np.zeros_like(E)
        for a in range(A):
            lo, hi = pair_bounds[a * O], pair_bounds[(a + 1) * O]
            if hi == lo:
                continue
            # xi_t = alpha_{t-1} (x) T[a] (x) weighted_t, normalised per step
            before, after = alpha_prev[lo:hi], weighted[lo:hi]
            totals = np.einsum("ts,ts->t", before @ T[a], after)
            after = after / np.where(totals > 0, totals, 1.0)[:, None]
            T_counts[a] = T[a] * (before.T @ after)
            for o in range(O):
                lo_o, hi_o = pair_bounds[a * O + o], pair_bounds[a * O + o + 1]
                if hi_o > lo_o:
                    E_counts[a, :, o] = gamma[lo_o:hi_o].sum(axis=0)
        # boundary messages for the next step: each piece starts where its left neighbour ended
        self.forward_start = np.vstack([self.forward_start[:1], alpha[:-1, -1]])
        self.backward_end = np.vstack([entering[1:], self.backward_end[-1:]])
        return (_normalised(T_counts + self.pseudo_count), _normalised(E_counts + self.pseudo_count),
                log_likelihood, occupancy)


def _squarem(em: _EMStep, T: np.ndarray, E: np.ndarray, max_steps: int,
             tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """EM accelerated by SQUAREM (Varadhan and Roland, Scand. J. Statist. 35, 2008, scheme S3).

    From theta_0: theta_1 = F(theta_0), theta_2 = F(theta_1), r = theta_1 - theta_0,
    v = theta_2 - theta_1 - r, step alpha = -|r| / |v| (at most -1, which is theta_2 itself),
    extrapolated theta' = theta_0 - 2 alpha r + alpha^2 v, clipped to the simplex of each row,
    then one EM step from theta' (which keeps the iterate a fixed-point candidate). Where
    theta' is less likely than theta_1, alpha is halved towards -1 (at most ``_BACKTRACKS``
    times), then the cycle falls back to plain EM from theta_2. Stops when a cycle gains less
    than ``tol`` per step of log-likelihood (a loss, which only the chunked E-step's stale
    boundary messages can cause after a long jump, does not stop it) or after ``max_steps``
    EM steps, counted as plain EM's ``max_iter`` is."""
    size_T = T.size
    shape_T, shape_E = T.shape, E.shape

    def simplex(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (_normalised(theta[:size_T].reshape(shape_T)), _normalised(theta[size_T:].reshape(shape_E)))

    steps, previous = 0, -np.inf
    log_likelihood, occupancy = -np.inf, np.full(T.shape[1], 1.0 / T.shape[1])
    while steps + 3 <= max_steps:
        T1, E1, _, _ = em(T, E)
        T2, E2, likelihood_1, _ = em(T1, E1)  # likelihood of theta_1
        steps += 2
        theta0 = np.concatenate([T.reshape(-1), E.reshape(-1)])
        r = np.concatenate([T1.reshape(-1), E1.reshape(-1)]) - theta0
        v = np.concatenate([T2.reshape(-1), E2.reshape(-1)]) - theta0 - 2.0 * r
        v_norm = float(np.linalg.norm(v))
        alpha = min(-float(np.linalg.norm(r)) / v_norm, -1.0) if v_norm > 0 else -1.0
        accepted = None
        for _ in range(_BACKTRACKS):
            if alpha >= -1.0 or steps >= max_steps:
                break
            candidate = em(*simplex(theta0 - 2.0 * alpha * r + alpha**2 * v))  # its likelihood is theta''s
            steps += 1
            if candidate[2] >= likelihood_1:
                accepted = candidate
                break
            alpha = (alpha - 1.0) / 2.0
        if accepted is None:  # plain EM from theta_2
            accepted = em(T2, E2)
            steps += 1
        T, E, log_likelihood, occupancy = accepted
        if 0.0 <= log_likelihood - previous < tol or float(np.abs(r).max()) < _PARAMETER_TOL:
            break
        previous = max(previous, log_likelihood)
    return T, E, occupancy, log_likelihood, max(steps, 1)


_BACKTRACKS = 3  # SQUAREM step halvings before a cycle falls back to plain EM
_PARAMETER_TOL = 1e-9  # SQUAREM stops when no parameter moves more than this in an EM step


def _normalised(counts: np.ndarray) -> np.ndarray:
    """Rows (last axis) scaled to sum to 1; an all-zero row becomes uniform."""
    counts = np.maximum(np.asarray(counts, dtype=float), 0.0)
    sums = counts.sum(axis=-1, keepdims=True)
    return np.where(sums > 0, counts / np.where(sums > 0, sums, 1.0), 1.0 / counts.shape[-1])


def _forward(T: np.ndarray, emission: np.ndarray, a_grid: np.ndarray,
             start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scaled forward messages of every piece side by side.  # (C, L, S), (C, L)"""
    C, L, S = emission.shape
    n_a = T.shape[0]
    wide = np.ascontiguousarray(T.transpose(1, 0, 2).reshape(S, n_a * S))  # [s, a S + s'] = T[a, s, s']
    alpha = np.empty((C, L, S))
    scale = np.empty((C, L))
    rows = np.arange(C)
    current = start
    for j in range(L):
        predicted = (current @ wide).reshape(C, n_a, S)[rows, a_grid[:, j]]  # (C, S): the step's action
        joint = predicted * emission[:, j]
        total = joint.sum(axis=1)
        np.maximum(total, 1e-300, out=total)
        current = joint / total[:, None]
        alpha[:, j], scale[:, j] = current, total
    return alpha, scale


def _backward(T: np.ndarray, emission: np.ndarray, a_grid: np.ndarray,
              end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scaled backward messages beta_t of every piece, and the message each piece sends to the
    end of its left neighbour (normalised).  # (C, L, S), (C, S)"""
    C, L, S = emission.shape
    n_a = T.shape[0]
    wide = np.ascontiguousarray(T.transpose(2, 0, 1).reshape(S, n_a * S))  # [s', a S + s] = T[a, s, s']
    beta = np.empty((C, L, S))
    rows = np.arange(C)
    current = end
    for j in range(L - 1, -1, -1):
        beta[:, j] = current
        current = ((emission[:, j] * current) @ wide).reshape(C, n_a, S)[rows, a_grid[:, j]]
        current = current / current.sum(axis=1, keepdims=True)  # scale is free: xi and gamma are normalised per step
    return beta, current
