"""Discovery inside the online gradient learner (paper II-B applied as in III-C).

Half-way through a sequence the paper runs discovery on the learner's own system-dynamics
matrix (its predictions of Q over time) and continues learning with the reduced core set.
This mixin holds that step for :class:`psr.gradient.GradientPSR`, which provides
``prediction_history``, ``executions_``, the parameters, its typed state ``_s``
(:class:`psr.gradient_state.GradientState`) and ``_install``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from psr.discovery import DiscoveryResult, DynamicsMatrix, discover_core_tests
from psr.exceptions import PSRError
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN

if TYPE_CHECKING:
    from psr.gradient_state import GradientState
    from psr.gradient_tables import CompletionTable
    from psr.sequences import Test

NOISE_FACTORS = (0.5, 1.0, 2.0, 4.0, 8.0)  # candidates of select_noise_factor


class DiscoveryMixin:
    """``dynamics_matrix`` and ``discover`` of the gradient PSR."""

    discovery_: DiscoveryResult | None
    discovery_selection_: dict[str, Any] | None

    if TYPE_CHECKING:  # provided by psr.gradient.GradientPSR
        n_actions: int
        n_observations: int
        history_limit: int
        initial_state_: np.ndarray
        _s: GradientState
        _table: CompletionTable

        @property
        def prediction_history(self) -> np.ndarray: ...
        @property
        def recent_pairs(self) -> np.ndarray: ...
        @property
        def executions_(self) -> np.ndarray: ...
        @property
        def core_tests_(self) -> list[Test]: ...
        @property
        def extension_tests_(self) -> list[Test]: ...
        @property
        def extension_parameters_(self) -> np.ndarray: ...
        @property
        def state_(self) -> np.ndarray: ...
        def _extension_tests(self, core: Sequence[Test]) -> list[Test]: ...
        def _install(self, core: Sequence[Test], parameters: np.ndarray, state: np.ndarray, steps: int = 0) -> None: ...

    def dynamics_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """The learner's system-dynamics matrix D (rows: the later half of the recorded
        states, so early transients of learning do not count as structure; columns: Q) and
        the per-entry standard error used to set discovery's threshold.

        Rule: entry D_tj is treated as an estimate of Pr(q_j | h_t) worth as much as the
        empirical frequency of q_j over the n_j times its action sequence was executed, so its
        binomial standard error is sqrt(D_tj (1 - D_tj) / n_j) (n_j >= 1).
        """
        matrix = self.prediction_history
        matrix = matrix[matrix.shape[0] // 2 :]  # the later half: the learner's settled predictions
        if matrix.shape[0] < 2:
            raise PSRError("gradient PSR: discovery needs at least two steps of experience")
        executions = np.maximum(self.executions_, 1.0)
        error = np.sqrt(np.clip(matrix * (1.0 - matrix), 0.0, None) / executions[None, :])
        return matrix, error

    def select_noise_factor(self, method: str = "qr") -> dict[str, Any]:
        """Discovery's threshold chosen from the learner's own data: for each candidate
        noise factor, core tests and the transfer W are found on the earlier three quarters of
        D's rows and the reduced model is scored by the log-likelihood of the steps of the last
        quarter (filtered from the recorded state before them, without learning). The best
        factor wins; ties (within 1e-4 nats per step) go to the larger, fewer tests.
        Returns {"noise_factor", "candidates": [{"noise_factor", "tests", "log_likelihood"}]}."""
        states, pairs = self.prediction_history, self.recent_pairs
        start = states.shape[0] // 2
        split = start + 3 * (states.shape[0] - start) // 4
        if states.shape[0] - split < 20 or split - start < 2:
            return {"noise_factor": 2.0, "candidates": [], "reason": "too few recorded steps; the default 2"}
        fit = states[start:split]
        executions = np.maximum(self.executions_, 1.0)
        error = np.sqrt(np.clip(fit * (1.0 - fit), 0.0, None) / executions[None, :])
        gram = fit.T @ fit
        old_rows = {x: i for i, x in enumerate(self.extension_tests_)}
        n_o = self.n_observations
        candidates, best = [], None
        for factor in NOISE_FACTORS:
            result = discover_core_tests(fit, self.core_tests_, method=method, standard_error=error, noise_factor=factor)
            keep = np.asarray(result.indices, dtype=np.intp)
            if keep.size == 0:
                continue
            transfer = np.linalg.lstsq(gram[np.ix_(keep, keep)], gram[keep], rcond=None)[0]
            core = [self.core_tests_[i] for i in keep]
            rows = np.array([transfer @ self.extension_parameters_[old_rows[x]] for x in self._extension_tests(core)])
            block = rows.reshape(self.n_actions, n_o, len(core) + 1, len(core))
            state, total = states[split - 1, keep].copy(), 0.0
            for pair in pairs[split:].tolist():
                a, o = divmod(pair, n_o)
                values = np.clip(block[a, :, 0, :] @ state, PROBABILITY_MIN, PROBABILITY_MAX)
                total += float(np.log(values[o] / values.sum()))
                denominator = max(float(block[a, o, 0] @ state), PROBABILITY_MIN)
                state = np.clip(block[a, o, 1:] @ state / denominator, PROBABILITY_MIN, PROBABILITY_MAX)
            score = total / (states.shape[0] - split)
            candidates.append({"noise_factor": factor, "tests": int(keep.size), "log_likelihood": score})
            if best is None or score >= best[0] - 1e-4:
                best = (max(score, best[0]) if best else score, factor)
        if best is None:
            return {"noise_factor": 2.0, "candidates": candidates, "reason": "no candidate kept a test; the default 2"}
        return {"noise_factor": best[1], "candidates": candidates,
                "method": "held-out log-likelihood of the last quarter of the recorded steps"}

    def discover(
        self,
        method: str = "qr",
        threshold: float | None = None,
        dynamics: DynamicsMatrix | None = None,
        noise_factor: float | str = 2.0,
    ) -> DiscoveryResult:
        """Find the core tests among Q (II-B) and restrict the model to them.

        By default D is the learner's own predictions over time (as in the paper); pass
        ``dynamics`` (:func:`psr.discovery.dynamics_matrix_from_counts` over tests that are
        all current core tests) to choose them from counts of the trajectory instead.
        The old state is expressed in the new core tests by least squares over the
        learner's D (p(Q | h) ~ p(Q' | h)^T W), and every kept extension parameter becomes
        W m_x, so predictions barely change at discovery (the paper saw no significant change).
        ``noise_factor`` scales the threshold from the counts' standard errors (2 by default;
        ``"select"``: chosen by :meth:`select_noise_factor` from the learner's own data).
        """
        self.discovery_selection_ = None
        if noise_factor == "select":
            self.discovery_selection_ = self.select_noise_factor(method)
            noise_factor = self.discovery_selection_["noise_factor"]
        if not isinstance(noise_factor, (int, float)) or not noise_factor > 0:
            raise PSRError(f"gradient PSR: noise_factor must be positive or 'select', got {noise_factor!r}")
        matrix, error = self.dynamics_matrix()
        if dynamics is None:
            result = discover_core_tests(matrix, self.core_tests_, method=method, standard_error=error, threshold=threshold,
                                         noise_factor=float(noise_factor))
            keep = np.asarray(result.indices, dtype=np.intp)
        else:
            index = {q: i for i, q in enumerate(self.core_tests_)}
            unknown = [q for q in dynamics.tests if q not in index]
            if unknown:
                raise PSRError(f"gradient PSR: the dynamics matrix has tests that are not core tests: {unknown[:3]}")
            result = discover_core_tests(dynamics.estimate, dynamics.tests, method=method, standard_error=dynamics.standard_error,
                                         threshold=threshold, noise_factor=float(noise_factor))
            keep = np.array(sorted(index[q] for q in result.core_tests), dtype=np.intp)
        if keep.size == 0:
            raise PSRError("gradient PSR: discovery kept no core test (is the history constant?)")
        old_core = self.core_tests_
        gram = matrix.T @ matrix  # W by the normal equations: the kept columns are well conditioned
        transfer = np.linalg.lstsq(gram[np.ix_(keep, keep)], gram[keep], rcond=None)[0]  # (k', k) W
        old_rows = {x: i for i, x in enumerate(self.extension_tests_)}
        new_core = [old_core[i] for i in keep]
        new_parameters = np.array([transfer @ self.extension_parameters_[old_rows[x]] for x in self._extension_tests(new_core)])
        state = self.state_[keep].copy()
        old_state = self._s
        ring = old_state.ring[:, keep].copy()
        history = self.prediction_history[:, keep]
        history_pairs = self.recent_pairs
        executions = self.executions_[keep].copy()
        self._install(new_core, new_parameters, self.initial_state_[keep], steps=old_state.steps)
        new_state = self._s
        new_state.state = state
        if ring.shape[0] == new_state.lags:  # tests in progress carry over
            for slot, slot_state in enumerate(ring):
                new_state.set_ring(slot, slot_state)
            new_state.window, new_state.weights, new_state.pos = old_state.window, old_state.weights, old_state.pos
        else:  # longest extension test changed length: restart the lag window here
            new_state.set_ring(0, state)
        rows = min(history.shape[0], self.history_limit)
        new_state.history[:rows] = history[-rows:]
        new_state.history_pairs[:rows] = history_pairs[-rows:]
        new_state.history_rows = rows
        new_state.history_pos = rows % self.history_limit
        self._table.dropped_executions = executions
        self.discovery_ = result
        return result
