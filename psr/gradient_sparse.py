"""The gradient PSR of paper III-C for large alphabets: cost per step grows with the tests the
step touches, not with all tests.

Q is every test up to length L (the paper's initial core set). The linear PSR's extension
tests x = a o q split in two kinds:

- x of length <= L is itself a core test, so its projection vector is exact and fixed:
  m_x = e_x (Pr(x | h) = p(x | h)); nothing to learn;
- x of length L + 1 is learned by the paper's gradient rule, but over the core tests
  executed together with it: those whose action sequence is a prefix of x's (the tests a
  step touches when x's actions run; footnote 1 of IV-A). Their number is
  s = |O| + ... + |O|^L, not |Q|.

So a step updates the |O|^(L+1) learned rows that the window's actions complete, each of s
weights, against the state L + 1 steps back; and the state update needs the learned rows of
the step's pair only: p(q | h a o) = p(a o q | h) / p(a o | h), a ratio of state entries for
|q| < L and a product of s weights for |q| = L. The step costs about |A|^(L-1) |O|^(L+1) s
multiply-adds (cheese.95 at L = 2: about 60,000, against 800,000 for the dense learner).
The rate (10 / (100 + t)), the uniform start, the [1e-4, 1] restriction and the importance
weights are those of :class:`psr.gradient.GradientPSR`. Discovery is the dense learner's
(:meth:`dense` gives it with the same parameters).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN, LinearPSR
from psr.tests import Test, enumerate_tests


class SparseGradientPSR(OnlineLearner):
    """Gradient PSR over every test up to ``max_length`` with co-executed supports (module doc)."""

    def __init__(self, n_actions: int, n_observations: int, max_length: int = 2,
                 learning_rate_scale: float = 10.0, learning_rate_offset: float = 100.0,
                 history_limit: int = 10_000) -> None:
        if n_actions < 1 or n_observations < 1 or max_length < 1:
            raise PSRError(f"sparse gradient PSR: need >= 1 action, observation and length, got "
                           f"{n_actions}, {n_observations}, {max_length}")
        if not learning_rate_scale > 0 or not learning_rate_offset > 0 or history_limit < 1:
            raise PSRError("sparse gradient PSR: the learning rate must be positive and history_limit >= 1")
        A, O, L = int(n_actions), int(n_observations), int(max_length)
        self.n_actions, self.n_observations, self.max_length = A, O, L
        self.learning_rate_scale, self.learning_rate_offset = float(learning_rate_scale), float(learning_rate_offset)
        self.history_limit = int(history_limit)
        P = A * O
        self._offsets = [sum(P**j for j in range(1, length)) for length in range(1, L + 2)]  # start of each length
        K = self._offsets[L]
        groups, rows_per_group = A ** (L - 1), O ** (L - 1) * A * O
        support = sum(O**j for j in range(1, L + 1))
        needed = 8 * (P * groups * rows_per_group * support + self.history_limit * K)
        if needed > 2 * 2**30:
            raise PSRError(f"sparse gradient PSR: {K:,} tests need {needed / 2**30:,.1f} GiB; the limit is 2 GiB")
        self.tests_: list[Test] = enumerate_tests(A, O, L)
        # support[a, g]: the core tests executed with a learned row whose first L actions are (a, g)
        self._support = np.zeros((A, groups, support), dtype=np.intp)
        for a in range(A):
            for g in range(groups):
                acts = (a,) + _digits(g, A, L - 1)
                indices = []
                for length in range(1, L + 1):
                    for obs in range(O**length):
                        os_ = _digits(obs, O, length)
                        indices.append(self._index(tuple(zip(acts[:length], os_))))
                self._support[a, g] = indices
        # rows of group g in (o_1..o_{L-1}, a_L, o_L) order -> position among the length-L tests
        self._order = np.zeros((groups, rows_per_group), dtype=np.intp)
        for g in range(groups):
            acts = _digits(g, A, L - 1)
            for r in range(rows_per_group):
                rest, o_last = divmod(r, O)
                obs_head, a_last = divmod(rest, A)
                q = tuple(zip(acts + (a_last,), _digits(obs_head, O, L - 1) + (o_last,)))
                self._order[g, r] = self._index(q) - self._offsets[L - 1]
        initial = np.array([float(O) ** -len(q) for q in self.tests_])
        self.initial_state_ = initial
        constant = float(O) ** -(L + 1) / initial[self._support[0, 0]].sum()
        self.weights_ = np.full((A, O, groups, rows_per_group, support), constant)  # learned rows, grouped
        self._identity = [np.array([self._index(((a, o),) + q) for q in self.tests_ if len(q) < L], dtype=np.intp)
                          for a in range(A) for o in range(O)]  # per pair: the core tests a o q with |q| < L
        self._in_order = bool(np.array_equal(self._order.ravel(), np.arange(self._order.size)))  # true for L <= 2
        self._history = np.empty((self.history_limit, K))
        self._history_rows = self._history_pos = 0
        self.n_steps_ = 0
        self.reset_history()

    # ------------------------------------------------------------------------- layout
    def _index(self, test: Test) -> int:
        code = 0
        for a, o in test:
            code = code * (self.n_actions * self.n_observations) + a * self.n_observations + o
        return self._offsets[len(test) - 1] + code

    @property
    def core_tests_(self) -> list[Test]:
        return self.tests_

    def reset_history(self) -> None:
        """Back to the empty history; no test spans the reset."""
        self.state_ = self.initial_state_.copy()
        self._recent: list[tuple[np.ndarray, int, int, float]] = []  # (state before, a, o, weight), newest last

    # -------------------------------------------------------------------- prediction
    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a) = p(a o | h), restricted to [1e-4, 1] and normalised.  # (n_observations,)"""
        self._check_action(action)
        values = np.clip(self.state_[action * self.n_observations : (action + 1) * self.n_observations],
                         PROBABILITY_MIN, PROBABILITY_MAX)
        return values / values.sum()

    def _numerators(self, state: np.ndarray, a: int, o: int) -> np.ndarray:
        """p(a o q | h) for every core test q, unnormalised.  # (K,)"""
        L = self.max_length
        out = np.empty_like(state)
        start = self._offsets[L - 1]
        state.take(self._identity[a * self.n_observations + o], out=out[:start])
        features = state.take(self._support[a])  # (groups, s)
        block = out[start:]
        if self._in_order:  # the learned rows come out in the core tests' order
            np.matmul(self.weights_[a, o], features[:, :, None], out=block.reshape(-1, self._order.shape[1], 1))
        else:
            block[self._order] = np.matmul(self.weights_[a, o], features[:, :, None])[:, :, 0]
        return out

    def _next_state(self, state: np.ndarray, a: int, o: int) -> np.ndarray:
        denominator = max(float(state[a * self.n_observations + o]), PROBABILITY_MIN)
        return np.clip(self._numerators(state, a, o) / denominator, PROBABILITY_MIN, PROBABILITY_MAX)

    def predict_test(self, test: Test) -> float:
        for a, o in test:
            self._check_action(a)
            self._check_observation(o)
        if not test:
            return 1.0
        vector = self.state_
        for a, o in test[:-1]:
            vector = self._numerators(vector, a, o)
        a, o = test[-1]
        return float(np.clip(vector[a * self.n_observations + o], PROBABILITY_MIN, PROBABILITY_MAX))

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
        L, A, O = self.max_length, self.n_actions, self.n_observations
        recent = self._recent
        recent.append((self.state_, a, o, weight))
        if len(recent) > L + 1:
            del recent[0]
        if len(recent) == L + 1:  # the rows with the window's actions are complete
            start, a0, o0, _ = recent[0]
            acts = [step[1] for step in recent]
            obs = [step[2] for step in recent]
            g = _code(acts[1:L], A)
            features = start[self._support[a0, g]]  # (s,)
            rows = self.weights_[a0, :, g].reshape(O, O ** (L - 1), A, O, -1)[:, :, acts[L]]  # (O, O^(L-1), O, s)
            alpha = self.learning_rate_scale / (self.learning_rate_offset + self.n_steps_)
            product = float(np.prod([step[3] for step in recent]))
            if product != 1.0:
                alpha = min(alpha * product, 1.0 / float(features @ features))
            error = -np.matmul(rows, features)
            error[o0, _code(obs[1:L], O), obs[L]] += 1.0
            rows += (alpha * error)[..., None] * features
        self.state_ = self._next_state(self.state_, a, o)
        self._history[self._history_pos] = self.state_
        self._history_pos = (self._history_pos + 1) % self.history_limit
        self._history_rows = min(self.history_limit, self._history_rows + 1)
        self.n_steps_ += 1

    def advance(self, action: int, observation: int) -> None:
        """Advance the state without learning (evaluation); no test spans unlearned steps."""
        self._check_action(action)
        self._check_observation(observation)
        self.state_ = self._next_state(self.state_, int(action), int(observation))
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
        for t, (a, o, w) in enumerate(zip(actions.tolist(), observations.tolist(), weights)):
            values = self.state_[a * O : (a + 1) * O]
            predictions[t] = values
            self._learn_step(a, o, w)
        np.clip(predictions, PROBABILITY_MIN, PROBABILITY_MAX, out=predictions)
        predictions /= predictions.sum(axis=1, keepdims=True)
        return predictions

    @property
    def prediction_history(self) -> np.ndarray:
        """Recent states p(Q | h_t), oldest first.  # (rows, K)"""
        if self._history_rows < self.history_limit:
            return self._history[: self._history_rows].copy()
        return np.roll(self._history, -self._history_pos, axis=0)

    @property
    def linear_psr_(self) -> LinearPSR:
        """The parameters as a dense :class:`LinearPSR` (|A| |O| K^2 numbers: large alphabets are big)."""
        A, O, K = self.n_actions, self.n_observations, len(self.tests_)
        m_ao = np.zeros((A, O, K))
        M_ao = np.zeros((A, O, K, K))
        L = self.max_length
        short = [i for i, q in enumerate(self.tests_) if len(q) < L]
        start = self._offsets[L - 1]
        for a in range(A):
            for o in range(O):
                m_ao[a, o, a * O + o] = 1.0
                M_ao[a, o, self._identity[a * O + o], short] = 1.0
                for g in range(self._order.shape[0]):
                    columns = start + self._order[g]
                    M_ao[a, o][np.ix_(self._support[a, g], columns)] += self.weights_[a, o, g].T
        return LinearPSR(self.tests_, m_ao, M_ao, self.initial_state_)

    def discover(self, method: str = "qr", threshold: float | None = None) -> None:
        raise PSRError("sparse gradient PSR: discovery runs on the dense learner (GradientPSR with the "
                       "parameters of linear_psr_); large alphabets keep every test")


def _digits(code: int, base: int, count: int) -> tuple[int, ...]:
    out = []
    for _ in range(count):
        code, digit = divmod(code, base)
        out.append(digit)
    return tuple(reversed(out))


def _code(digits: Sequence[int], base: int) -> int:
    code = 0
    for d in digits:
        code = code * base + int(d)
    return code
