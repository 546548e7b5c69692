"""Table II of paper IV-C, read from the robot's final learner: the most likely extension of
every one-step prefix, the most likely sequence overall, and the phase verdict.

For each action-observation pair ao (the *prefix*) and each core test q_i the paper's
pseudo-probability reads the learned projection vectors at "h = empty" (every state entry
one, so the vectors' entries are summed):

    Pr(q_i | ao) = Pr(a o q_i) / Pr(a o) = sum_j m_{a o q_i}(j) / sum_j m_{ao}(j)

These sums may be any real number, so the rules below make the table well defined:

- an entry is **invalid** (marked, never chosen) when its denominator is not positive
  (|sum_j m_ao(j)| <= 1e-12 or negative: the ratio is NaN or its order reversed) or the
  entry itself is negative or not finite;
- a prefix is **unseen** (marked, no best test) when it never occurred in the phase;
- the row's best test is the valid entry with the highest pseudo-probability (ties: the
  earlier, shorter test);
- **most likely overall** (the paper's bold entry, "the probability of that history actually
  occurring" matters, IV-C/D): the row maximising freq(ao) * min(1, Pr(q | ao)), freq the
  prefix's share of the phase's steps. The score is bounded in [0, 1] and a prefix seen in a
  fraction f of the steps scores at most f, so rare prefixes cannot win with a large
  pseudo-probability;
- the phase verdict is **ideal** when the most likely overall sequence (prefix followed by its
  test) is a run of [0 0] in the imitate phase, or of [1 1] in the non-imitate phase (the
  paper's subjects 1, 2, 4 and 5); otherwise "not ideal"; "undetermined" when no row is valid.

:func:`table2_inputs` keeps what the table needs from a learner and its phase (a small,
JSON-able record: the sums above and the prefix counts), so a session can store the final
learner's table inputs and a report can rebuild the table later.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from psr.exceptions import PSRError
from psr.sequences import Test, format_test, parse_test

IDEAL_PAIR = {"imitate": (0, 0), "non-imitate": (1, 1)}
"""The pair whose runs make a phase's most likely sequence ideal (IV-C)."""
DENOMINATOR_MIN = 1e-12


@dataclass(frozen=True)
class ExtensionRow:
    """One row of Table II: after ``prefix`` (one pair), ``best_test`` has the highest valid
    pseudo-probability; ``best_test`` is () and the probability NaN where the row has none."""

    prefix: Test
    best_test: Test
    pseudo_probability: float
    status: str = "ok"  # "ok" | "unseen" (never occurred) | "invalid" (no valid entry)
    count: int | None = None  # times the prefix occurred in the phase (None: not known)
    invalid_tests: tuple[Test, ...] = ()  # entries marked: NaN, negative or a non-positive denominator

    @property
    def valid(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class Table2Inputs:
    """What Table II needs from a learner: per prefix ao, sum_j m_ao(j) (``denominators``,
    (n_a, n_o)) and sum_j m_{ao q_i}(j) (``numerators``, (n_a, n_o, k)) over the core tests,
    and how often each prefix occurred (``counts``, (n_a, n_o); None when not known)."""

    core_tests: tuple[Test, ...]
    numerators: np.ndarray  # (n_a, n_o, k)
    denominators: np.ndarray  # (n_a, n_o)
    counts: np.ndarray | None = None  # (n_a, n_o)

    def to_dict(self) -> dict[str, object]:
        """A JSON-able record (tests in the paper's notation; NaN as None)."""
        def clean(values: np.ndarray) -> list[Any]:
            return [clean(v) for v in values] if values.ndim > 1 else [None if not np.isfinite(x) else float(x) for x in values]

        return {
            "core_tests": [format_test(q) for q in self.core_tests],
            "numerators": clean(np.asarray(self.numerators, dtype=float)),
            "denominators": clean(np.asarray(self.denominators, dtype=float)),
            "counts": None if self.counts is None else np.asarray(self.counts, dtype=int).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Table2Inputs:
        """Inverse of :meth:`to_dict`; a clear PSRError names what is malformed."""
        try:
            core = tuple(parse_test(str(q)) for q in data["core_tests"])
            numerators = np.array(data["numerators"], dtype=float)
            denominators = np.array(data["denominators"], dtype=float)
            counts = None if data.get("counts") is None else np.array(data["counts"], dtype=int)
        except (KeyError, TypeError, ValueError) as error:
            raise PSRError(f"Table II inputs: malformed record ({error})") from None
        if numerators.shape != denominators.shape + (len(core),) or (counts is not None and counts.shape != denominators.shape):
            raise PSRError(f"Table II inputs: shapes {numerators.shape}, {denominators.shape} do not fit {len(core)} core tests")
        return cls(core, numerators, denominators, counts)


def prefix_counts(pairs: Sequence[tuple[int, int]], n_actions: int = 2, n_observations: int = 2) -> np.ndarray:
    """How often each pair ao occurred.  # (n_actions, n_observations)"""
    counts = np.zeros((n_actions, n_observations), dtype=int)
    for a, o in pairs:
        counts[int(a), int(o)] += 1
    return counts


def table2_inputs(learner: object, pairs: Sequence[tuple[int, int]] | None = None) -> Table2Inputs:
    """Table II inputs of ``learner`` (one exposing its linear PSR, ``linear_psr_``: m_ao and
    M_ao over its core tests, such as GradientPSR) and, where given, the phase's (a, o) pairs."""
    psr = getattr(learner, "linear_psr_", None)
    if psr is None:
        raise PSRError("Table II needs a learner with a linear PSR (m_ao, M_ao), such as GradientPSR")
    counts = None if pairs is None else prefix_counts(pairs, psr.n_actions, psr.n_observations)
    return Table2Inputs(tuple(psr.core_tests), psr.M_ao.sum(axis=2), psr.m_ao.sum(axis=2), counts)


def pseudo_probabilities(learner: object) -> np.ndarray:
    """sum_j m_aoq_i(j) / sum_j m_ao(j) for every a, o, i (NaN where the denominator is ~0).  # (n_a, n_o, k)"""
    inputs = learner if isinstance(learner, Table2Inputs) else table2_inputs(learner)
    safe = np.where(np.abs(inputs.denominators) > DENOMINATOR_MIN, inputs.denominators, np.nan)
    return inputs.numerators / safe[:, :, None]


def extension_table(learner: object, pairs: Sequence[tuple[int, int]] | None = None) -> list[ExtensionRow]:
    """For each prefix ao (actions, then observations, in index order) the valid core test with
    the highest pseudo-probability (IV-C, Table II; rules in the module docstring).
    ``learner`` is a learner or :class:`Table2Inputs`; ``pairs`` the phase's (a, o) steps."""
    inputs = learner if isinstance(learner, Table2Inputs) else table2_inputs(learner, pairs)
    if pairs is not None and isinstance(learner, Table2Inputs):
        inputs = Table2Inputs(inputs.core_tests, inputs.numerators, inputs.denominators,
                              prefix_counts(pairs, *inputs.denominators.shape))
    scores = pseudo_probabilities(inputs)
    n_a, n_o = inputs.denominators.shape
    rows: list[ExtensionRow] = []
    for a in range(n_a):
        for o in range(n_o):
            values = scores[a, o]
            count = None if inputs.counts is None else int(inputs.counts[a, o])
            invalid = ~np.isfinite(values) | (values < 0) | (inputs.denominators[a, o] <= DENOMINATOR_MIN)
            marked = tuple(inputs.core_tests[i] for i in np.flatnonzero(invalid))
            if count == 0:
                rows.append(ExtensionRow(((a, o),), (), float("nan"), "unseen", count, marked))
            elif np.all(invalid):
                rows.append(ExtensionRow(((a, o),), (), float("nan"), "invalid", count, marked))
            else:
                best = int(np.argmax(np.where(invalid, -np.inf, values)))
                rows.append(ExtensionRow(((a, o),), inputs.core_tests[best], float(values[best]), "ok", count, marked))
    return rows


def overall_score(row: ExtensionRow, total: int) -> float:
    """freq(prefix) * min(1, Pr(test | prefix)) in [0, 1]; 0 for a row without a valid test.
    Without counts every prefix weighs the same."""
    if not row.valid:
        return 0.0
    weight = 1.0 if row.count is None or total <= 0 else row.count / total
    return float(weight * min(1.0, max(0.0, row.pseudo_probability)))


OVERALL_RULES = ("frequency", "pseudo-probability")


def most_likely_overall(rows: Sequence[ExtensionRow], rule: str = "frequency") -> ExtensionRow | None:
    """The paper's bold entry (ties: the earlier row). ``rule="frequency"``: the bounded rule of
    the module docstring; ``"pseudo-probability"``: the largest valid pseudo-probability of any
    row, the literal comparison across prefixes (unbounded: a rare prefix can win)."""
    if rule not in OVERALL_RULES:
        raise PSRError(f"Table II: rule must be one of {', '.join(OVERALL_RULES)}, got {rule!r}")
    total = sum(row.count or 0 for row in rows)
    best, best_score = None, 0.0
    for row in rows:
        score = overall_score(row, total) if rule == "frequency" else (row.pseudo_probability if row.valid else 0.0)
        if row.valid and (best is None or score > best_score):
            best, best_score = row, score
    return best


def phase_verdict(phase: str, rows: Sequence[ExtensionRow], rule: str = "frequency") -> str:
    """The phase verdict: "ideal", "not ideal", or "undetermined" (no valid row, or a phase other
    than imitate / non-imitate); ``rule`` as in :func:`most_likely_overall`."""
    wanted = IDEAL_PAIR.get(phase)
    best = most_likely_overall(rows, rule)
    if wanted is None or best is None:
        return "undetermined"
    sequence = best.prefix + best.best_test
    return "ideal" if all(pair == wanted for pair in sequence) else "not ideal"
