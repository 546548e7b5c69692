"""Online gradient learning of a linear PSR (paper III-C, after Singh et al. [14] and
McCracken & Bowling [5]).

The state is the vector of predictions p(Q | h) of the core tests Q (initially every test up
to ``max_length``: the paper's 20 for two actions, two observations and length 2). The
parameters are one projection vector per *extension test* x in X = {ao} U {a o q : q in Q}
(rows of ``extension_parameters_``), so that Pr(x | h) = p(Q | h)^T m_x.

Each step t (strictly sequential, nothing of the future is used):

1. every extension test x whose action sequence was just completed, i.e. x of length
   l + 1 with actions a_{t-l} .. a_t, started at history h_{t-l-1}; its outcome
   chi = [o_{t-l} .. o_t match x's observations] is now known, and

       m_x <- m_x + alpha_t * w * (chi - p(Q | h_{t-l-1})^T m_x) * p(Q | h_{t-l-1})

   (the gradient of the squared prediction error; off-policy: every executed test learns,
   whatever policy chose the actions). ``w`` is the importance weight of the test's action
   sequence, prod_j 1 / (n_actions * pi(a_j)) with pi the behaviour probability where it
   is given (1 per step otherwise), so w = 1 under the uniform random policy. A weighted
   step is capped at alpha_t * w <= 1 / ||p||^2 so that no single step overshoots its
   target (III-C: a rate below the per-step error prevents over-correction).
2. the state advances by the linear PSR update p(Q | h a o) = p^T M_ao / p^T m_ao with the
   new parameters, restricted to [1e-4, 1].

alpha_t = 10 / (100 + t) (III-C). Initialisation is uniform: p(q | empty) = |O|^-|q| and every
m_x is constant over Q ("each test contributes equally to the prediction of any other test")
with p0^T m_x = |O|^-|x|.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from psr.discovery import DiscoveryResult
from psr.exceptions import PSRError
from psr.gradient_discovery import DiscoveryMixin
from psr.gradient_fast import FastTables, fits, unit_step, unweighted_steps
from psr.gradient_state import GradientState
from psr.gradient_step import general_step, matvec
from psr.gradient_tables import CompletionTable, action_groups
from psr.learner import OnlineLearner
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN, LinearPSR
from psr.sequences import Test, enumerate_tests

_P_MIN = PROBABILITY_MIN
_P_MAX = PROBABILITY_MAX
_PIECE = 1 << 20  # steps handed to the fast path at once
MAX_MEMORY = 2 * 2**30  # [bytes] parameters and history a learner may need (refused above)


class GradientPSR(DiscoveryMixin, OnlineLearner):
    """The paper's online PSR learner (III-C) with discovery (II-B) at a time of your choosing.

    ``tests`` (default: all tests up to ``max_length``) is the initial core set Q.
    ``learning_rate_scale / (learning_rate_offset + t)`` is the step size (paper: 10 / (100 + t)).
    ``history_limit`` is how many recent states p(Q | h_t) are kept as rows of the
    system-dynamics matrix the learner's discovery uses (the paper builds D from its own
    predictions over time).

    Cost: k = |Q| tests give |A| |O| (k + 1) parameter vectors of length k and a
    (k + 1) x k product per step. The paper's binary case (k = 20) runs about 100,000 unit-weight
    steps per second on one core through :mod:`psr.gradient_fast` (``fit`` and ``fit_predict``;
    eleven numpy calls a step, whose call overhead sets the speed; see
    benchmarks/psr_gradient_speed.py); large alphabets at length 2 are heavy here (cheese.95:
    k = 812, about 150 MB of parameters): :class:`psr.gradient_sparse.SparseGradientPSR` is the
    same rule at a cost per step that grows with the tests the step touches.
    """

    def __init__(
        self,
        n_actions: int = 2,
        n_observations: int = 2,
        max_length: int = 2,
        tests: Sequence[Test] | None = None,
        learning_rate_scale: float = 10.0,
        learning_rate_offset: float = 100.0,
        history_limit: int = 10_000,
        seed: int | None = None,
    ) -> None:
        if n_actions < 1 or n_observations < 1:
            raise PSRError(f"gradient PSR: need at least one action and one observation, got {n_actions}, {n_observations}")
        if not learning_rate_scale > 0 or not learning_rate_offset > 0:
            raise PSRError(f"gradient PSR: learning rate {learning_rate_scale} / ({learning_rate_offset} + t) must be positive")
        if history_limit < 1:
            raise PSRError(f"gradient PSR: history_limit must be at least 1, got {history_limit}")
        self.n_actions = int(n_actions)
        self.n_observations = int(n_observations)
        self.max_length = int(max_length)
        self.learning_rate_scale = float(learning_rate_scale)
        self.learning_rate_offset = float(learning_rate_offset)
        self.history_limit = int(history_limit)
        self.seed = seed  # the learner is deterministic; kept for a uniform learner interface
        if tests is None:
            initial = enumerate_tests(self.n_actions, self.n_observations, self.max_length)
        else:
            # Pairs of any length pass here and are refused by the alphabet check below.
            initial = cast("list[Test]", [tuple(tuple(int(x) for x in pair) for pair in q) for q in tests])
            if not initial or any(len(q) == 0 for q in initial) or len(set(initial)) != len(initial):
                raise PSRError("gradient PSR: tests must be non-empty, distinct and not the empty test")
            for q in initial:
                if any(not (0 <= a < self.n_actions and 0 <= o < self.n_observations) for a, o in q):
                    raise PSRError(f"gradient PSR: test {q} uses a symbol outside the alphabet")
        k = len(initial)
        needed = 8 * ((self.n_actions * self.n_observations + 2) * (k + 1) ** 2 + self.history_limit * k)
        if needed > MAX_MEMORY:
            raise PSRError(f"gradient PSR: {k:,} core tests need {needed / 2**30:,.1f} GiB of parameters and "
                           f"history; the limit is {MAX_MEMORY / 2**30:.0f} GiB (use shorter tests)")
        self.tests_: list[Test] = list(initial)
        self.discovery_: DiscoveryResult | None = None
        n_o = self.n_observations
        state = np.array([float(n_o) ** -len(q) for q in self.tests_])
        self._install(self.tests_, self._uniform_parameters(self.tests_, state), state)

    # ----------------------------------------------------------------------------- layout
    def _extension_tests(self, core: Sequence[Test]) -> list[Test]:
        """X = {ao} then {a o q_i}, ordered (a, o, [ao, q_1 .. q_k]): row a*n_o*(k+1) + o*(k+1) + j."""
        rows: list[Test] = []
        for a in range(self.n_actions):
            for o in range(self.n_observations):
                rows.append(((a, o),))
                rows.extend(((a, o),) + q for q in core)
        return rows

    def _uniform_parameters(self, core: Sequence[Test], state: np.ndarray) -> np.ndarray:
        n_o = float(self.n_observations)
        lengths = np.array([len(x) for x in self._extension_tests(core)], dtype=float)
        return np.outer(n_o ** -lengths / state.sum(), np.ones(len(core)))

    def _install(self, core: Sequence[Test], parameters: np.ndarray, state: np.ndarray,
                 steps: int = 0) -> None:
        """Set Q, the parameters and the index tables; clear the lag window."""
        core = list(core)
        k = len(core)
        extension = self._extension_tests(core)
        n_ext = len(extension)
        lags = max(len(x) for x in extension)
        store = np.zeros((n_ext + 2 * lags, k + 1))
        store[:n_ext, :k] = parameters
        store[:n_ext, k] = 1.0
        store[n_ext + 1 :: 2, k] = 1.0  # the marker-1 copy of every ring slot
        by_actions, core_by_actions = action_groups(extension, core, self.n_observations)
        self._s = GradientState(
            n_actions=self.n_actions, n_observations=self.n_observations, core_tests=core, extension_tests=extension,
            lags=lags, rate_scale=self.learning_rate_scale, rate_offset=self.learning_rate_offset,
            history_limit=self.history_limit, by_actions=by_actions, core_by_actions=core_by_actions, store=store,
            state=np.array(state, dtype=float), steps=steps, history=np.empty((self.history_limit, k)),
            history_pairs=np.zeros(self.history_limit, dtype=np.int64),
        )
        self._s.make_views()
        self.initial_state_ = np.array(state, dtype=float)
        self._table = CompletionTable(self._s)
        self._fast: FastTables | None = None
        self._fast_size = fits(self._s)  # psr.gradient_fast's buffers fit in memory
        self._unit_weights = (1.0,) * (lags - 1)
        self._observation_bounds = [np.full(self.n_observations, bound) for bound in (_P_MAX, _P_MIN, 1.0)]
        self.reset_history(keep_state=True)

    def __getstate__(self) -> dict[str, Any]:
        """Copies and pickles hold the store and counts, not the caches (rebuilt on use)."""
        state = self.__dict__.copy()
        state["_executions"] = self._table.executions()
        del state["_table"], state["_fast"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        executions = state.pop("_executions")
        self.__dict__.update(state)
        self._table = CompletionTable(self._s)
        self._table.dropped_executions = executions
        self._fast = None

    # ------------------------------------------------------------------- public state
    @property
    def core_tests_(self) -> list[Test]:
        """The current core tests Q."""
        return self._s.core_tests

    @property
    def extension_tests_(self) -> list[Test]:
        """X = {ao} U {a o q : q in Q}, the rows of ``extension_parameters_``."""
        return self._s.extension_tests

    @property
    def extension_parameters_(self) -> np.ndarray:
        """m_x for every extension test x (a view of the store).  # (n_ext, k)"""
        return self._s.parameters

    @property
    def state_(self) -> np.ndarray:
        """p(Q | h): the predictions of the core tests at the current history.  # (k,)"""
        return self._s.state

    @state_.setter
    def state_(self, value: np.ndarray) -> None:
        self._s.state = np.asarray(value, dtype=float)

    @property
    def n_steps_(self) -> int:
        """Learning steps taken (the t of the rate alpha_t)."""
        return self._s.steps

    @property
    def executions_(self) -> np.ndarray:
        """How many times each core test's action sequence was executed since Q was set.  # (k,)"""
        return self._table.executions()

    def reset_history(self, keep_state: bool = False) -> None:
        """Back to the empty history (initial state); no test spans the reset."""
        s = self._s
        if not keep_state:
            s.state = self.initial_state_.copy()
        s.pos = 1 % s.lags
        s.set_ring(0, s.state)
        s.window, s.weights = (), ()

    # ------------------------------------------------------------------------- prediction
    def learning_rate(self, t: int) -> float:
        """alpha_t = scale / (offset + t) (paper III-C: 10 / (100 + t))."""
        return self.learning_rate_scale / (self.learning_rate_offset + t)

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) = clip(p^T m_ao), normalised over o.  # (n_observations,)"""
        if not 0 <= action < self.n_actions:
            self._check_action(action)
        k = self._s.k
        rows = self._s.parameters[action * self.n_observations * (k + 1) :: k + 1][: self.n_observations]
        values = matvec(rows, self._s.state)
        bounds = self._observation_bounds  # arrays, not Python floats: no scalar conversion per call
        np.minimum(values, bounds[0], out=values)
        np.maximum(values, bounds[1], out=values)
        np.divide(values, values.dot(bounds[2]), out=values)
        return values

    def predict_test(self, test: Test) -> float:
        """Pr(test | h) through the learned linear PSR, restricted to [1e-4, 1]."""
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
        if len(test) == 0:
            return 1.0
        vector = self._s.state
        for a, o in test[:-1]:  # unnormalised forward chain p^T M_a1o1 ... m_anon
            vector = matvec(self._s.block(a, o)[1:], vector)
        a, o = test[-1]
        return float(min(max(float(self._s.block(a, o)[0] @ vector), _P_MIN), _P_MAX))

    @property
    def linear_psr_(self) -> LinearPSR:
        """The current parameters as a :class:`LinearPSR` (m_ao, M_ao over Q)."""
        k = self._s.k
        block = self._s.parameters.reshape(self.n_actions, self.n_observations, k + 1, k)
        return LinearPSR(
            self.core_tests_,
            block[:, :, 0, :].copy(),
            np.swapaxes(block[:, :, 1:, :], 2, 3).copy(),
            self.initial_state_,
        )

    @property
    def prediction_history(self) -> np.ndarray:
        """Recent states p(Q | h_t), oldest first: the learner's system-dynamics matrix.  # (rows, k)"""
        s = self._s
        if s.history_rows < s.history_limit:
            return s.history[: s.history_rows].copy()
        return np.roll(s.history, -s.history_pos, axis=0)

    @property
    def recent_pairs(self) -> np.ndarray:
        """The pair a |O| + o behind each row of :attr:`prediction_history`, oldest first.  # (rows,)"""
        s = self._s
        if s.history_rows < s.history_limit:
            return s.history_pairs[: s.history_rows].copy()
        return np.roll(s.history_pairs, -s.history_pos)

    # --------------------------------------------------------------------------- learning
    def _fast_tables(self) -> FastTables:
        fast = self._fast
        if fast is None or not fast.current_for(self._s, self._table):
            fast = self._fast = FastTables(self._s, self._table)
        return fast

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Learn from (a, o) (every extension test it completes), then advance the state."""
        self._check_action(action)
        self._check_observation(observation)
        weight = 1.0
        if behaviour_probability is not None:
            if not 0.0 < behaviour_probability <= 1.0:
                raise PSRError(f"behaviour probability must be in (0, 1], got {behaviour_probability}")
            weight = 1.0 / (self.n_actions * behaviour_probability)
        if weight == 1.0 and self._fast_ready():
            unit_step(self._fast_tables(), self._s, int(action), int(observation))
        else:
            self._step(int(action), int(observation), weight)

    def advance(self, action: int, observation: int) -> None:
        """Advance the state by (a, o) without learning (evaluation on held-out data)."""
        self._check_action(action)
        self._check_observation(observation)
        s = self._s
        block = self._s.block(action, observation)
        denominator = max(float(block[0] @ s.state), _P_MIN)
        s.state = np.clip(matvec(block[1:], s.state) / denominator, _P_MIN, _P_MAX)
        s.window, s.weights = (), ()  # no test spans unlearned steps
        s.pos = (s.pos + 1) % s.lags
        s.set_ring(s.pos - 1, s.state)

    def fit(
        self,
        actions: Sequence[int] | np.ndarray,
        observations: Sequence[int] | np.ndarray,
        behaviour_probabilities: Sequence[float] | np.ndarray | None = None,
    ) -> GradientPSR:
        """Run :meth:`update` over a whole sequence (same result, less call overhead)."""
        self._learn(actions, observations, behaviour_probabilities, None)
        return self

    def fit_predict(self, actions: Sequence[int] | np.ndarray, observations: Sequence[int] | np.ndarray,
                    behaviour_probabilities: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
        """:meth:`fit`, returning Pr(o | h_t, a_t) of every step as :meth:`predict` gave it just
        before that step was learned (online predictions).  # (N, n_observations)"""
        predictions = np.empty((len(actions), self.n_observations))
        self._learn(actions, observations, behaviour_probabilities, predictions)
        return predictions

    def _learn(self, actions: Sequence[int] | np.ndarray, observations: Sequence[int] | np.ndarray,
               behaviour_probabilities: Sequence[float] | np.ndarray | None, predictions: np.ndarray | None) -> None:
        actions = np.asarray(actions, dtype=np.intp)
        observations = np.asarray(observations, dtype=np.intp)
        if actions.shape != observations.shape or actions.ndim != 1:
            raise PSRError(f"gradient PSR: actions {actions.shape} and observations {observations.shape} must be equal-length 1-D")
        if actions.size and (actions.min() < 0 or actions.max() >= self.n_actions):
            raise PSRError(f"gradient PSR: action index out of range 0..{self.n_actions - 1}")
        if observations.size and (observations.min() < 0 or observations.max() >= self.n_observations):
            raise PSRError(f"gradient PSR: observation index out of range 0..{self.n_observations - 1}")
        if behaviour_probabilities is None:
            codes = actions * self.n_observations + observations
            for begin in range(0, codes.size, _PIECE):  # pieces: the Python list of codes stays small
                piece = codes[begin : begin + _PIECE]
                self._fit_unweighted(piece.tolist(), None if predictions is None else predictions[begin : begin + _PIECE],
                                     piece)
            return
        probabilities = np.asarray(behaviour_probabilities, dtype=float)
        if probabilities.shape != actions.shape or np.any(probabilities <= 0) or np.any(probabilities > 1):
            raise PSRError("gradient PSR: behaviour probabilities must be in (0, 1], one per step")
        weights = (1.0 / (self.n_actions * probabilities)).tolist()
        for t, (a, o, w) in enumerate(zip(actions.tolist(), observations.tolist(), weights)):
            if predictions is not None:
                predictions[t] = self.predict(a)
            self._step(a, o, w)

    def _fast_ready(self) -> bool:
        """Whether the next unit-weight step can take the fast path (:mod:`psr.gradient_fast`):
        parameters small enough and the lag window (after this step) full of unit weights."""
        weights, keep = self._s.weights, self._s.lags - 1
        return self._fast_size and len(weights) >= keep and weights[len(weights) - keep :] == self._unit_weights

    def _fit_unweighted(self, pairs: list[int], predictions: np.ndarray | None = None,
                        codes: np.ndarray | None = None) -> None:
        """:meth:`_step` with weight 1 over codes a * |O| + o (fast path once the window allows;
        ``codes``: the same codes as an array, if at hand)."""
        n_o, done = self.n_observations, 0
        while done < len(pairs) and not self._fast_ready():
            a, o = divmod(pairs[done], n_o)
            if predictions is not None:
                predictions[done] = self.predict(a)
            self._step(a, o, 1.0)
            done += 1
        if done < len(pairs):
            unweighted_steps(self._fast_tables(), self._s, pairs[done:],
                             None if predictions is None else predictions[done:], None if codes is None else codes[done:])

    def _step(self, a: int, o: int, weight: float) -> None:
        """The general step (any weights; the reference arithmetic of III-C, :mod:`psr.gradient_step`)."""
        general_step(self._s, self._table, a, o, weight)
