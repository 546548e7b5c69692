"""Tests and histories over finite action and observation sets (paper II-A).

A test (or a history) is a sequence of action-observation pairs, stored as a tuple of
``(action_index, observation_index)`` pairs; the empty tuple is the null test epsilon.
Symbol names live in :class:`Alphabet`; the learner works on indices only.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from psr.exceptions import PSRError

Test = tuple[tuple[int, int], ...]
"""A test q = a1 o1 ... ak ok (or a history), as ``((a1, o1), ..., (ak, ok))``."""

EMPTY_TEST: Test = ()


@dataclass(frozen=True)
class Alphabet:
    """Named action and observation symbols; index i of each tuple is symbol i."""

    actions: tuple[str, ...]
    observations: tuple[str, ...]

    def __post_init__(self) -> None:
        for kind, names in (("actions", self.actions), ("observations", self.observations)):
            if len(names) == 0:
                raise PSRError(f"alphabet: {kind} must not be empty")
            if len(set(names)) != len(names):
                raise PSRError(f"alphabet: {kind} has a repeated name: {list(names)}")

    @classmethod
    def binary(cls) -> Alphabet:
        """The paper's imitation coding: actions and observations are 0 and 1 (III-B)."""
        return cls(actions=("0", "1"), observations=("0", "1"))

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_observations(self) -> int:
        return len(self.observations)

    def action_index(self, name: str) -> int:
        """Index of an action name; a clear error names the unknown symbol."""
        try:
            return self.actions.index(name)
        except ValueError:
            raise PSRError(f"unknown action {name!r}; known: {', '.join(self.actions)}") from None

    def observation_index(self, name: str) -> int:
        """Index of an observation name; a clear error names the unknown symbol."""
        try:
            return self.observations.index(name)
        except ValueError:
            raise PSRError(
                f"unknown observation {name!r}; known: {', '.join(self.observations)}"
            ) from None


def enumerate_tests(n_actions: int, n_observations: int, max_length: int) -> list[Test]:
    """All tests of length 1 to ``max_length``, shortest first, lexicographic within a length.

    With two actions and two observations there are 4 + 16 = 20 tests up to length 2 and
    4 + 16 + 64 + 256 = 340 up to length 4 (paper III-C).
    """
    if n_actions < 1 or n_observations < 1:
        raise PSRError(f"need at least one action and one observation, got {n_actions}, {n_observations}")
    if max_length < 1:
        raise PSRError(f"max_length must be at least 1, got {max_length}")
    pairs = [(a, o) for a in range(n_actions) for o in range(n_observations)]
    tests: list[Test] = []
    for length in range(1, max_length + 1):
        tests.extend(tuple(seq) for seq in itertools.product(pairs, repeat=length))
    return tests


def format_test(test: Test, alphabet: Alphabet | None = None) -> str:
    """The paper's notation: ``[0 0][1 0]`` (action then observation of each pair); ``ε`` if empty."""
    if not test:
        return "ε"
    if alphabet is None:
        return "".join(f"[{a} {o}]" for a, o in test)
    return "".join(f"[{alphabet.actions[a]} {alphabet.observations[o]}]" for a, o in test)


def parse_test(text: str, alphabet: Alphabet | None = None) -> Test:
    """Inverse of :func:`format_test` (``"[0 0][1 0]"`` -> ``((0, 0), (1, 0))``)."""
    text = text.strip()
    if text in ("", "ε", "epsilon"):
        return EMPTY_TEST
    if not (text.startswith("[") and text.endswith("]")):
        raise PSRError(f"cannot read test {text!r}: expected pairs like [0 0][1 0]")
    pairs: list[tuple[int, int]] = []
    for chunk in text[1:-1].split("]["):
        parts = chunk.split()
        if len(parts) != 2:
            raise PSRError(f"cannot read test {text!r}: pair {chunk!r} is not 'action observation'")
        if alphabet is None:
            try:
                pairs.append((int(parts[0]), int(parts[1])))
            except ValueError:
                raise PSRError(f"cannot read test {text!r}: {chunk!r} is not two indices") from None
        else:
            pairs.append((alphabet.action_index(parts[0]), alphabet.observation_index(parts[1])))
    return tuple(pairs)


def actions_of(test: Test) -> tuple[int, ...]:
    """The action sequence of a test."""
    return tuple(a for a, _ in test)


def is_subsequence(short: Sequence[tuple[int, int]], long: Sequence[tuple[int, int]]) -> bool:
    """Whether ``short`` is a contiguous run of ``long`` (used by Algorithm 1's exploration utility)."""
    n, m = len(short), len(long)
    return any(tuple(long[i : i + n]) == tuple(short) for i in range(m - n + 1)) if n <= m else False
