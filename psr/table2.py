"""Table II of paper IV-C: the most likely extension of every one-step prefix.

For each action-observation pair ao and each core test q_i the pseudo-probability

    Pr(q_i | ao) = Pr(a o q_i) / Pr(a o) = sum_j m_{a o q_i}(j) / sum_j m_{ao}(j)

reads the learned projection vectors at "h = empty" as the paper does (every state entry
set to one, so the vectors' entries are simply summed). The vectors may hold large positive
and negative values, so this is a measure of the robot's inclination, not a calibrated
probability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psr.exceptions import PSRError
from psr.tests import Test


@dataclass(frozen=True)
class ExtensionRow:
    """One row of Table II: after ``prefix`` (one pair), ``best_test`` has the highest pseudo-probability."""

    prefix: Test
    best_test: Test
    pseudo_probability: float


def pseudo_probabilities(learner: object) -> np.ndarray:
    """sum_j m_aoq_i(j) / sum_j m_ao(j) for every a, o, i.  # (n_actions, n_observations, k)"""
    psr = getattr(learner, "linear_psr_", None)
    if psr is None:
        raise PSRError("Table II needs a learner with a linear PSR (m_ao, M_ao), such as GradientPSR")
    denominators = psr.m_ao.sum(axis=2)  # (n_a, n_o)
    numerators = psr.M_ao.sum(axis=2)  # (n_a, n_o, k): column sums are sum_j m_aoq_i(j)
    safe = np.where(np.abs(denominators) > 1e-12, denominators, np.nan)
    return numerators / safe[:, :, None]


def extension_table(learner: object) -> list[ExtensionRow]:
    """For each prefix ao (actions, then observations, in index order) the core test with the
    highest pseudo-probability (IV-C, Table II); ties go to the earlier (shorter) test."""
    scores = pseudo_probabilities(learner)
    psr = learner.linear_psr_  # type: ignore[attr-defined]
    rows: list[ExtensionRow] = []
    for a in range(psr.n_actions):
        for o in range(psr.n_observations):
            values = scores[a, o]
            if np.all(np.isnan(values)):
                best = 0
            else:
                best = int(np.nanargmax(values))
            rows.append(ExtensionRow(((a, o),), psr.core_tests[best], float(values[best])))
    return rows
