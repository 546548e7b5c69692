"""The gradient PSR of paper III-C for large alphabets: cost per step grows with the tests the
step touches, not with all tests.

Q is every test up to length L >= 2 (the paper's initial core set). The linear PSR's
extension tests x = a o q split in two kinds:

- x of length <= L is itself a core test, so its projection vector is exact and fixed:
  m_x = e_x (Pr(x | h) = p(x | h)); nothing to learn;
- x of length L + 1 is learned by the paper's gradient rule, but over the core tests
  executed together with it: those whose action sequence is a prefix of x's (the tests a
  step touches when x's actions run; footnote 1 of IV-A), s = |O| + ... + |O|^L of them.

A step learns the |O|^(L+1) rows its window's actions complete (one matrix-vector product
and one rank-one update, both BLAS), against the state L + 1 steps back. The state is kept
only where the next step can use it: p(T_a | h) for T_a the core tests starting with the
next action a, since p(q | h a o) = p(a o q | h) / p(a o | h) is a ratio of entries of T_a for
|q| < L and a product of learned weights with entries of T_a for |q| = L. So a step costs
about |O|^(L+1) s + |A|^(L-1) |O|^L s multiply-adds (cheese.95 at L = 2: about 30,000,
against 800,000 for the dense learner), whatever |Q|. The rate (10 / (100 + t)), the
uniform start, the [1e-4, 1] restriction and the importance weights are those of
:class:`psr.gradient.GradientPSR`; :attr:`linear_psr_` gives the same model densely.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.linalg.blas import dgemm

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN, LinearPSR
from psr.sequences import Test, enumerate_tests

MAX_MEMORY = 2**30  # [bytes] of learned weights (refused above)


class SparseGradientPSR(OnlineLearner):
    """Gradient PSR over every test up to ``max_length`` with co-executed supports (module doc).

    ``weights_[a, g, a_L, o, m, o_L]`` (s,) is the learned row of x = (a o)(a_1 o_1)..(a_L o_L)
    with g = (a_1 .. a_{L-1}) and m = (o_1 .. o_{L-1}) as base-|A| and base-|O| numbers.
    """

    def __init__(self, n_actions: int, n_observations: int, max_length: int = 2,
                 learning_rate_scale: float = 10.0, learning_rate_offset: float = 100.0) -> None:
        if n_actions < 1 or n_observations < 1 or max_length < 2:
            raise PSRError(f"sparse gradient PSR: need >= 1 action and observation and length >= 2, got "
                           f"{n_actions}, {n_observations}, {max_length}")
        if not learning_rate_scale > 0 or not learning_rate_offset > 0:
            raise PSRError("sparse gradient PSR: the learning rate must be positive")
        A, O, L = int(n_actions), int(n_observations), int(max_length)
        self.n_actions, self.n_observations, self.max_length = A, O, L
        self.learning_rate_scale, self.learning_rate_offset = float(learning_rate_scale), float(learning_rate_offset)
        P = A * O
        self._offsets: list[int] = [sum(P**j for j in range(1, length)) for length in range(1, L + 2)]  # first index per length
        groups, middles, support = A ** (L - 1), O ** (L - 1), sum(O**j for j in range(1, L + 1))
        needed = 8 * A * groups * A * O * middles * O * support
        if needed > MAX_MEMORY:
            raise PSRError(f"sparse gradient PSR: {self._offsets[L]:,} tests need {needed / 2**30:,.1f} GiB of "
                           f"weights; the limit is {MAX_MEMORY / 2**30:.0f} GiB")
        self.tests_: list[Test] = enumerate_tests(A, O, L)
        # T_a: the core tests whose first action is a (contiguous ranges of Q), and local indices in it
        self._members = [np.concatenate([np.arange(self._offsets[l] + a * O * P**l, self._offsets[l] + (a + 1) * O * P**l)
                                         for l in range(L)]) for a in range(A)]
        local = [dict(zip(m.tolist(), range(m.size))) for m in self._members]
        self._n_short = sum(O * P**l for l in range(L - 1))  # tests of T_a shorter than L (they come first)
        # support[a, g]: local indices in T_a of the tests executed with the rows of (a, g)
        self._support = np.zeros((A, groups, support), dtype=np.intp)
        for a in range(A):
            for g in range(groups):
                actions = (a,) + _digits(g, A, L - 1)
                self._support[a, g] = [local[a][self._index(tuple(zip(actions[:length], _digits(obs, O, length))))]
                                       for length in range(1, L + 1) for obs in range(O**length)]
        # for the next action a': its groups, and where their rows (g, a_L, m, o_L) land in T_a'
        per = A ** (L - 2)
        self._groups = [(a * per, (a + 1) * per) for a in range(A)]
        self._place = []
        for a_next in range(A):
            positions = []
            for g in range(*self._groups[a_next]):
                head = _digits(g, A, L - 1)
                for a_last in range(A):
                    for m in range(middles):
                        for o_last in range(O):
                            y = tuple(zip(head + (a_last,), _digits(m, O, L - 1) + (o_last,)))
                            positions.append(local[a_next][self._index(y)])
            self._place.append(np.array(positions, dtype=np.intp))
        # short[a][o][a']: local indices in T_a of (a o) y for the short tests y of T_a' (in T_a' order)
        self._short = [[[np.array([local[a][self._index(((a, o),) + self.tests_[self._members[a_next][j]])]
                                   for j in range(self._n_short)], dtype=np.intp)
                         for a_next in range(A)] for o in range(O)] for a in range(A)]
        initial = np.array([float(O) ** -len(q) for q in self.tests_])
        self.initial_state_ = initial
        constant = float(O) ** -(L + 1) / initial[self._members[0][self._support[0, 0]]].sum()
        self.weights_ = np.full((A, groups, A, O, middles, O, support), constant)
        self.n_steps_ = 0
        self.reset_history()

    def _index(self, test: Test) -> int:
        code = 0
        for a, o in test:
            code = code * (self.n_actions * self.n_observations) + a * self.n_observations + o
        return self._offsets[len(test) - 1] + code

    @property
    def core_tests_(self) -> list[Test]:
        return self.tests_

    # -------------------------------------------------------------------------- state
    def reset_history(self) -> None:
        """Back to the empty history; no test spans the reset."""
        self._full: np.ndarray | None = self.initial_state_.copy()  # p(Q | h) when known whole
        self._last: tuple[np.ndarray, int, int] | None = None  # (p(T_a | h before), a, o) of the last step
        self._cached: tuple[int, np.ndarray] | None = None
        self._recent: list[tuple[np.ndarray, int, int, float]] = []  # (p(T_a | h before), a, o, weight)

    def _from(self, previous: np.ndarray, a: int, o: int, a_next: int) -> np.ndarray:
        """p(a o y | h) for every y in T_a', from p(T_a | h) (unnormalised).  # (|T_a'|,)"""
        values = np.empty(self._members[a_next].size)
        previous.take(self._short[a][o][a_next], out=values[: self._n_short])
        g0, g1 = self._groups[a_next]
        features = previous.take(self._support[a, g0:g1])  # (groups, s)
        learned = np.matmul(self.weights_[a, g0:g1, :, o], features[:, None, None, :, None])  # (G, A, m, O, 1)
        values[self._place[a_next]] = learned.reshape(-1)
        return values

    def _partial(self, a_next: int) -> np.ndarray:
        """p(T_a' | h) for the next action a' (all the next step can use).  # (|T_a'|,)"""
        cached = self._cached
        if cached is not None and cached[0] == a_next:
            return cached[1]
        if self._last is None:
            assert self._full is not None  # the whole state is known until the first step
            values: npt.NDArray[np.float64] = self._full[self._members[a_next]]
        else:
            previous, a, o = self._last
            values = self._from(previous, a, o, a_next)
            denominator = previous[o]
            values /= denominator if denominator > PROBABILITY_MIN else PROBABILITY_MIN
            np.clip(values, PROBABILITY_MIN, PROBABILITY_MAX, out=values)
        self._cached = (a_next, values)
        return values

    @property
    def state_(self) -> np.ndarray:
        """p(Q | h) whole (assembled on demand).  # (K,)"""
        if self._last is None:
            assert self._full is not None
            return self._full.copy()
        full = np.empty(len(self.tests_))
        for a in range(self.n_actions):
            full[self._members[a]] = self._partial(a)
        return full

    @state_.setter
    def state_(self, value: np.ndarray) -> None:
        self._full, self._last, self._cached, self._recent = np.array(value, dtype=float), None, None, []

    # --------------------------------------------------------------------- prediction
    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) = p(a o | h), restricted to [1e-4, 1] and normalised.  # (n_observations,)"""
        self._check_action(action)
        values = np.clip(self._partial(action)[: self.n_observations], PROBABILITY_MIN, PROBABILITY_MAX)
        probabilities: npt.NDArray[np.float64] = values / values.sum()
        return probabilities

    def predict_test(self, test: Test) -> float:
        """Pr(test | h) through the linear PSR (unnormalised forward chain), in [1e-4, 1]."""
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
        if not test:
            return 1.0
        vector = self._partial(test[0][0])  # over T_a of the test's first action
        for (a, o), (a_next, _) in zip(test[:-1], test[1:]):
            vector = self._from(vector, a, o, a_next)
        return float(np.clip(vector[test[-1][1]], PROBABILITY_MIN, PROBABILITY_MAX))

    # ----------------------------------------------------------------------- learning
    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        """Learn the rows this step completes, then advance the state."""
        self._check_action(action)
        self._check_observation(observation)
        weight = 1.0
        if behaviour_probability is not None:
            if not 0.0 < behaviour_probability <= 1.0:
                raise PSRError(f"behaviour probability must be in (0, 1], got {behaviour_probability}")
            weight = 1.0 / (self.n_actions * behaviour_probability)
        self._learn_step(int(action), int(observation), weight)

    def _learn_step(self, a: int, o: int, weight: float) -> None:
        L = self.max_length
        before = self._partial(a)
        recent = self._recent
        recent.append((before, a, o, weight))
        if len(recent) > L + 1:
            del recent[0]
        if len(recent) == L + 1:  # the rows with the window's actions are complete
            start, a0, o0, _ = recent[0]
            g = m = 0
            for step in recent[1:L]:
                g, m = g * self.n_actions + step[1], m * self.n_observations + step[2]
            features = start.take(self._support[a0, g])  # (s,)
            rows = self.weights_[a0, g, a].reshape(-1, features.size)  # (O^(L+1), s), contiguous
            alpha = self.learning_rate_scale / (self.learning_rate_offset + self.n_steps_)
            if weight != 1.0 or any(step[3] != 1.0 for step in recent[:-1]):
                product = float(np.prod([step[3] for step in recent]))
                alpha = min(alpha * product, 1.0 / float(features @ features))
            error = rows @ features
            error *= -alpha
            error[(o0 * self.n_observations ** (L - 1) + m) * self.n_observations + o] += alpha
            _rank_one(rows, error, features)
        self._last, self._cached = (before, a, o), None
        self.n_steps_ += 1

    def advance(self, action: int, observation: int) -> None:
        """Advance the state without learning (evaluation); no test spans unlearned steps."""
        self._check_action(action)
        self._check_observation(observation)
        self._last, self._cached = (self._partial(int(action)), int(action), int(observation)), None
        self._recent = []

    def fit(self, actions: Sequence[int] | np.ndarray, observations: Sequence[int] | np.ndarray,
            behaviour_probabilities: Sequence[float] | np.ndarray | None = None) -> SparseGradientPSR:
        """:meth:`update` over a whole sequence; returns self."""
        self.fit_predict(actions, observations, behaviour_probabilities)
        return self

    def fit_predict(self, actions: Sequence[int] | np.ndarray, observations: Sequence[int] | np.ndarray,
                    behaviour_probabilities: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
        """:meth:`fit`, returning each step's prediction made just before it was learned.  # (N, O)"""
        actions = np.asarray(actions, dtype=np.intp)
        observations = np.asarray(observations, dtype=np.intp)
        if actions.shape != observations.shape or actions.ndim != 1:
            raise PSRError("sparse gradient PSR: actions and observations must be equal-length 1-D")
        if actions.size and (actions.min() < 0 or actions.max() >= self.n_actions or observations.min() < 0
                             or observations.max() >= self.n_observations):
            raise PSRError("sparse gradient PSR: action or observation index out of range")
        if behaviour_probabilities is None:
            weights = [1.0] * actions.size
        else:
            probabilities = np.asarray(behaviour_probabilities, dtype=float)
            if probabilities.shape != actions.shape or np.any(probabilities <= 0) or np.any(probabilities > 1):
                raise PSRError("sparse gradient PSR: behaviour probabilities must be in (0, 1], one per step")
            weights = (1.0 / (self.n_actions * probabilities)).tolist()
        O = self.n_observations
        predictions = np.empty((actions.size, O))
        learn, partial = self._learn_step, self._partial
        action_list, observation_list = actions.tolist(), observations.tolist()
        fast = self.max_length == 2 and actions.size >= 4
        head = 2 if fast else actions.size
        for t, (a, o, w) in enumerate(zip(action_list[:head], observation_list[:head], weights[:head])):
            predictions[t] = partial(a)[:O]
            learn(a, o, w)
        if fast:
            self._fit_known_actions(action_list, observation_list, weights, predictions)
            t = actions.size - 1
            predictions[t] = partial(action_list[t])[:O]
            learn(action_list[t], observation_list[t], weights[t])
        np.clip(predictions, PROBABILITY_MIN, PROBABILITY_MAX, out=predictions)
        predictions /= predictions.sum(axis=1, keepdims=True)
        return predictions

    def _fit_known_actions(self, actions: list[int], observations: list[int], weights: list[float],
                           predictions: np.ndarray) -> None:
        """Steps 2 .. N-2 of :meth:`fit_predict` at L = 2, where the next action is known.

        The only entries of p(T_a | h_t) that later steps use are r_t = p(S(a_t, a_{t+1}) | h_t),
        S(a, a') = support[a, a'] (the tests (a o) and (a o)(a' o')): the prediction is its first
        |O| entries, the features of step t + 2 are r_t, and r_{t+1} needs only r_t:
        p(a' o' | h a o) = r_t[(o, o')] / r_t[o] and p(a' o' a'' o'' | h a o) =
        weights_[a, a', a'', o] r_t / r_t[o]. So a step computes |O|^2 learned rows, not
        |A| |O|^2, with the same arithmetic as :meth:`_partial` and :meth:`_learn_step` (the
        state between calls stays the whole-T_a form those use).
        """
        O, A, n = self.n_observations, self.n_actions, len(actions)
        support, W, recent = self._support, self.weights_, self._recent
        low, high = PROBABILITY_MIN, PROBABILITY_MAX
        scale, offset = self.learning_rate_scale, self.learning_rate_offset
        s = support.shape[2]
        rows_of = [[[W[x, y, z].reshape(-1, s) for z in range(A)] for y in range(A)] for x in range(A)]  # (O^3, s)
        columns_of = [[[rows.T for rows in by_z] for by_z in by_y] for by_y in rows_of]  # the same, Fortran order
        blocks_of = [[[[W[x, y, z, u] for u in range(O)] for z in range(A)] for y in range(A)] for x in range(A)]
        # three state buffers in turn (r_t, r_{t-1}, r_{t-2}): (s, 1) column, its (s,) view, the learned part
        ring = [np.empty((s, 1)) for _ in range(3)]
        views = [(column, column[:, 0], column[O:].reshape(O, O, 1)) for column in ring]
        error_row = np.empty((1, O ** 3))  # (1, O^3)
        error = error_row[0]
        a2, o2, w2 = actions[0], observations[0], weights[0]  # step t - 2
        a1, o1, w1 = actions[1], observations[1], weights[1]  # step t - 1
        c2, r2, _ = views[0]
        c1, r1, _ = views[1]
        r2[:] = recent[-2][0].take(support[a2, a1])  # r_{t-2}
        r1[:] = recent[-1][0].take(support[a1, actions[2]])  # r_{t-1}
        steps = self.n_steps_
        for t in range(2, n - 1):
            a, o, w, a_next = actions[t], observations[t], weights[t], actions[t + 1]
            c, r, learned = views[t % 3]
            denominator = r1[o1]
            if not denominator > low:
                denominator = low
            r[:O] = r1[O + o1 * O : O + (o1 + 1) * O]
            np.matmul(blocks_of[a1][a][a_next][o1], c1, out=learned)  # as _from does
            r /= denominator
            np.maximum(r, low, out=r)
            np.minimum(r, high, out=r)
            predictions[t] = r[:O]
            rows = rows_of[a2][a1][a]  # (O^3, s) the rows this step completes
            alpha = scale / (offset + steps)
            if w != 1.0 or w2 != 1.0 or w1 != 1.0:
                alpha = min(alpha * (w2 * w1 * w), 1.0 / float(r2 @ r2))
            np.matmul(rows, r2, out=error)
            error *= -alpha
            error[(o2 * O + o1) * O + o] += alpha
            dgemm(1.0, c2, error_row, 1.0, columns_of[a2][a1][a], overwrite_c=1)  # as _rank_one does
            steps += 1
            a2, o2, w2, r2, c2 = a1, o1, w1, r1, c1
            a1, o1, w1, r1, c1 = a, o, w, r, c
        self.n_steps_ = steps
        # back to the whole-T_a form for the last step (entries outside S(a, a') are never read)
        state2, state1 = self._scatter(r2, a2, a1), self._scatter(r1, a1, actions[n - 1])
        self._recent = [(state2, a2, o2, w2), (state1, a1, o1, w1)]
        self._last, self._cached = (state1, a1, o1), None

    def _scatter(self, values: np.ndarray, a: int, a_next: int) -> np.ndarray:
        """A p(T_a | h) vector holding ``values`` on S(a, a_next) (NaN elsewhere).  # (|T_a|,)"""
        state = np.full(self._members[a].size, np.nan)
        state[self._support[a, a_next]] = values
        return state

    # ------------------------------------------------------------------- dense view
    @property
    def linear_psr_(self) -> LinearPSR:
        """The same model as a dense :class:`LinearPSR` (|A| |O| K^2 numbers: large for big alphabets)."""
        A, O, K = self.n_actions, self.n_observations, len(self.tests_)
        m_ao = np.zeros((A, O, K))
        M_ao = np.zeros((A, O, K, K))
        members = self._members
        for a in range(A):
            for o in range(O):
                m_ao[a, o, a * O + o] = 1.0
                for a_next in range(A):
                    columns = members[a_next]
                    M_ao[a, o, members[a][self._short[a][o][a_next]], columns[: self._n_short]] = 1.0
                    g0, g1 = self._groups[a_next]
                    rows = self.weights_[a, g0:g1, :, o].reshape(-1, self._support.shape[2])  # (rows, s)
                    targets = columns[self._place[a_next]]
                    for g_index, g in enumerate(range(g0, g1)):
                        block = rows[g_index * (rows.shape[0] // (g1 - g0)) : (g_index + 1) * (rows.shape[0] // (g1 - g0))]
                        part = targets[g_index * block.shape[0] : (g_index + 1) * block.shape[0]]
                        M_ao[a, o][np.ix_(members[a][self._support[a, g]], part)] += block.T
        return LinearPSR(self.tests_, m_ao, M_ao, self.initial_state_)

    def _next_state(self, state: np.ndarray, a: int, o: int) -> np.ndarray:
        """p(Q | h a o) from a whole p(Q | h) (the reference of the partial state update)."""
        previous = state[self._members[a]]
        full = np.empty(len(self.tests_))
        for a_next in range(self.n_actions):
            full[self._members[a_next]] = self._from(previous, a, o, a_next)
        return np.clip(full / max(float(previous[o]), PROBABILITY_MIN), PROBABILITY_MIN, PROBABILITY_MAX)

    def discover(self, method: str = "qr", threshold: float | None = None) -> None:
        raise PSRError("sparse gradient PSR: discovery runs on the dense learner (GradientPSR with the "
                       "parameters of linear_psr_); large alphabets keep every test")


def _rank_one(rows: np.ndarray, error: np.ndarray, features: np.ndarray) -> None:
    """rows += error features^T in place (rows C-contiguous (n, s)).

    A k = 1 matrix product rather than BLAS ger: OpenBLAS runs ger on several threads from
    about 10^4 entries, which on a busy 2-core machine made a step a hundred times slower;
    its matrix product stays on one thread at these sizes and costs the same.
    """
    dgemm(1.0, features[:, None], error[None, :], 1.0, rows.T, overwrite_c=1)


def _digits(code: int, base: int, count: int) -> tuple[int, ...]:
    out = []
    for _ in range(count):
        code, digit = divmod(code, base)
        out.append(digit)
    return tuple(reversed(out))
