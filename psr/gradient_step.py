"""The general step of the online gradient PSR (paper III-C): any importance weights.

This is the reference arithmetic of :class:`psr.gradient.GradientPSR` (its module docstring
gives the rule: the gradient step of every extension test the window completes, the
importance-weighted rate capped at 1 / ||p||^2, then the linear PSR state update restricted
to [1e-4, 1]). :mod:`psr.gradient_fast` does the same step with unit weights in few numpy
calls and is checked against this one. Both work on the learner's typed state
(:class:`psr.gradient_state.GradientState`) and its :class:`psr.gradient_tables.CompletionTable`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from psr.gradient_state import GradientState
from psr.gradient_tables import CompletionTable
from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN

_vecdot = getattr(np, "vecdot", None) or (lambda x, y: np.einsum("ij,ij->i", x, y))
_BLAS_SIZE = 64  # above this many core tests, matrix-vector products avoid BLAS threads


def matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """matrix @ vector; large ones through einsum (single-threaded: no BLAS thread start-up)."""
    if matrix.shape[-1] > _BLAS_SIZE:
        product: npt.NDArray[np.float64] = np.einsum("ij,j->i", matrix, vector)
        return product
    product = matrix.dot(vector)
    return product


def general_step(s: GradientState, table: CompletionTable, a: int, o: int, weight: float) -> None:
    """Learn from (a, o) with importance weight ``weight``, then advance the state (in ``s``)."""
    lags = s.lags
    window = s.window + ((a, o),)
    weights = s.weights + (weight,)
    if len(window) > lags:
        window = window[1:]
        weights = weights[1:]
    s.window, s.weights = window, weights
    pos = s.pos
    entry = table.entry(window, pos)
    entry.uses += 1
    ring, params = s.ring, s.parameters
    alpha = s.rate(s.steps)
    features = ring.take(entry.slots, 0)  # (n_rows, k): the state each completed test started from
    current = params.take(entry.rows, 0)  # (n_rows, k)
    error = entry.chi - _vecdot(current, features)
    if weights.count(1.0) == len(weights):
        error *= alpha
    else:
        # importance-weighted step, capped so one step never overshoots the target:
        # rate * ||p||^2 <= 1 (a rate below the per-step error prevents over-correction, III-C)
        rates, product, norms = [], 1.0, _vecdot(ring, ring).tolist()
        for lag in range(len(weights)):  # lag 0 is the newest step
            product *= weights[-1 - lag]
            rates.append(min(alpha * product, 1.0 / norms[(pos - 1 - lag) % lags]))
        error *= np.array(rates)[entry.lags]
    np.multiply(features, error[:, None], out=features)
    current += features
    params[entry.rows] = current
    # state update with the new parameters: p(Q | hao) = p^T M_ao / p^T m_ao
    values = matvec(s.block(a, o), s.state)
    denominator = values[0] if values[0] > PROBABILITY_MIN else PROBABILITY_MIN
    state = values[1:]
    state /= denominator
    np.minimum(state, PROBABILITY_MAX, out=state)
    np.maximum(state, PROBABILITY_MIN, out=state)
    s.state = state
    s.set_ring(pos, state)
    s.pos = (pos + 1) % lags
    s.record(state, a * s.n_observations + o)
    s.steps += 1
