"""Partially observable Markov decision processes and a reader for Cassandra's ``.POMDP`` text.

A :class:`POMDP` is the generating system of the standard PSR benchmarks (tiger, paint,
network, shuttle, 4x3, cheese, ...). Its exact linear PSR (:mod:`psr.exact`) gives
ground-truth predictions against which learners are measured.

The reader covers everything the files in ``../shared/data/pomdp`` use: ``discount:``,
``values:``, ``states:`` / ``actions:`` / ``observations:`` as a count or a list of names,
``start:`` as a vector, ``uniform`` or one state, ``start include:`` / ``start exclude:``,
``T:`` / ``O:`` / ``R:`` entries as single entries, rows or whole matrices (also
``identity`` and ``uniform``), ``*`` wildcards, names or indices, ``#`` comments and entries
split over lines. Later entries overwrite earlier ones. ``R:`` entries are read (so a
malformed one is refused) but not kept: prediction does not need rewards. A file without
``start:`` starts uniformly. Every row of T and O and the start vector must sum to 1
within :data:`SUM_TOLERANCE` (then they are renormalised exactly); anything else raises
:class:`POMDPFormatError` naming the file and line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from psr.exceptions import PSRError

SUM_TOLERANCE = 1e-4
"""Largest accepted |sum - 1| of a probability row (the files round to 6 decimals)."""

MAX_SYMBOLS = 100_000
"""Most states, actions or observations a file may declare (larger counts are refused before
any name or matrix is made)."""

MAX_MODEL_BYTES = 256 * 2**20
"""Largest memory the dense T and O of a file may need (checked before they are allocated)."""


class POMDPFormatError(PSRError):
    """A ``.POMDP`` text that cannot be read; the message names the file and line."""


@dataclass(frozen=True, eq=False)
class POMDP:
    """A finite POMDP: named states, actions and observations with start, T and O.

    ``T[a, s, s']`` = Pr(s' | s, a); ``O[a, s', o]`` = Pr(o | s', a) (s' is the state after
    the action); ``start[s]`` = Pr(s_0 = s).
    """

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    start: np.ndarray  # (S,)
    T: np.ndarray  # (A, S, S)
    O: np.ndarray  # (A, S, O)
    name: str = "<pomdp>"
    discount: float | None = None
    has_names: dict[str, bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n_s, n_a, n_o = len(self.states), len(self.actions), len(self.observations)
        shapes = {"start": (n_s,), "T": (n_a, n_s, n_s), "O": (n_a, n_s, n_o)}
        for key, shape in shapes.items():
            value = np.asarray(getattr(self, key), dtype=float)
            if value.shape != shape:
                raise PSRError(f"{self.name}: {key} has shape {value.shape}, expected {shape}")
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise PSRError(f"{self.name}: {key} has negative or non-finite entries")
            sums = value.sum(axis=-1)
            if np.any(np.abs(sums - 1.0) > SUM_TOLERANCE):
                raise PSRError(f"{self.name}: {key} rows must sum to 1 (got {sums.min():.6g}..{sums.max():.6g})")
            value = value / sums[..., None] if value.ndim > 1 else value / sums
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_observations(self) -> int:
        return len(self.observations)

    def symbol_names(self, kind: str) -> tuple[str, ...]:
        """Action or observation names as the file gives them (indices where it has none)."""
        return self.actions if kind == "actions" else self.observations

    def observable_operator(self, action: int, observation: int) -> np.ndarray:
        """M_ao[s, s'] = Pr(s', o | s, a) = T[a, s, s'] O[a, s', o].  # (S, S)"""
        operator: npt.NDArray[np.float64] = self.T[action] * self.O[action, :, observation][None, :]
        return operator


_TOKEN = re.compile(r":|[^\s:]+")
_SECTIONS = ("discount", "values", "states", "actions", "observations", "start", "T", "O", "R", "E")


def _tokenise(text: str) -> list[tuple[str, int]]:
    """Tokens with their 1-based line numbers; ``:`` is a token of its own; comments dropped."""
    tokens: list[tuple[str, int]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0]
        tokens.extend((match.group(0), number) for match in _TOKEN.finditer(line))
    return tokens


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


class _Reader:
    """A cursor over the tokens that reports errors with the file name and line."""

    def __init__(self, text: str, name: str) -> None:
        self.tokens = _tokenise(text)
        self.name = name
        self.position = 0

    def error(self, message: str, line: int | None = None) -> POMDPFormatError:
        if line is None:
            line = self.tokens[min(self.position, len(self.tokens) - 1)][1] if self.tokens else 1
        return POMDPFormatError(f"{self.name}:{line}: {message}")

    def peek(self, ahead: int = 0) -> str | None:
        index = self.position + ahead
        return self.tokens[index][0] if index < len(self.tokens) else None

    def line(self) -> int:
        return self.tokens[min(self.position, len(self.tokens) - 1)][1]

    def take(self) -> str:
        if self.position >= len(self.tokens):
            raise self.error("unexpected end of file")
        token = self.tokens[self.position][0]
        self.position += 1
        return token

    def expect_colon(self) -> None:
        token = self.take()
        if token != ":":
            raise self.error(f"expected ':' but found {token!r}", self.tokens[self.position - 1][1])

    def at_section(self) -> bool:
        """Whether the cursor is at a new ``keyword:`` (or ``start include:``) entry."""
        token = self.peek()
        if token in _SECTIONS and self.peek(1) == ":":
            return True
        return token == "start" and self.peek(1) in ("include", "exclude")

    def numbers(self, count: int, what: str) -> np.ndarray:
        values: list[float] = []
        for _ in range(count):
            line = self.line() if self.position < len(self.tokens) else None
            if self.position >= len(self.tokens) or self.at_section():
                raise self.error(f"{what}: expected {count} numbers, found {len(values)}", line)
            token = self.take()
            if not _is_number(token):
                raise self.error(f"{what}: expected a number but found {token!r}", line)
            values.append(float(token))
        return np.array(values)


def _symbols(reader: _Reader, kind: str) -> tuple[tuple[str, ...], bool]:
    """``states: 8`` or ``states: a b c``; returns the names and whether the file named them."""
    names: list[str] = []
    while reader.position < len(reader.tokens) and not reader.at_section():
        names.append(reader.take())
    if not names:
        raise reader.error(f"{kind}: expected a count or a list of names")
    if len(names) == 1 and names[0].isdigit():
        if len(names[0]) > 7 or int(names[0]) > MAX_SYMBOLS:
            raise reader.error(f"{kind}: {names[0][:30]} is more than the {MAX_SYMBOLS:,} this reader accepts")
        count = int(names[0])
        if count < 1:
            raise reader.error(f"{kind}: count must be at least 1")
        return tuple(str(i) for i in range(count)), False
    if len(names) > MAX_SYMBOLS:
        raise reader.error(f"{kind}: {len(names):,} names is more than the {MAX_SYMBOLS:,} this reader accepts")
    if len(set(names)) != len(names):
        raise reader.error(f"{kind}: repeated name")
    return tuple(names), True


def _resolve(reader: _Reader, token: str, names: tuple[str, ...], kind: str) -> list[int]:
    """The indices a name, an index or ``*`` stands for."""
    if token == "*":
        return list(range(len(names)))
    if token in names:
        return [names.index(token)]
    if token.isdigit() and int(token) < len(names):
        return [int(token)]
    raise reader.error(f"unknown {kind} {token!r}", reader.tokens[reader.position - 1][1])


@dataclass
class _Parsed:
    states: tuple[str, ...] | None = None
    actions: tuple[str, ...] | None = None
    observations: tuple[str, ...] | None = None
    named: dict[str, bool] = field(default_factory=dict)
    discount: float | None = None
    start: np.ndarray | None = None
    start_line: int = 1
    T: np.ndarray | None = None
    O: np.ndarray | None = None
    T_lines: np.ndarray | None = None  # (A, S) line of the entry that last set each row
    O_lines: np.ndarray | None = None


def _parse_start(reader: _Reader, parsed: _Parsed) -> None:
    assert parsed.states is not None
    n_s = len(parsed.states)
    parsed.start_line = reader.line()
    mode = reader.take()  # "start"
    if reader.peek() in ("include", "exclude"):
        mode = reader.take()
    reader.expect_colon()
    if mode in ("include", "exclude"):
        chosen: set[int] = set()
        while reader.position < len(reader.tokens) and not reader.at_section():
            chosen.update(_resolve(reader, reader.take(), parsed.states, "state"))
        if not chosen:
            raise reader.error(f"start {mode}: expected at least one state")
        mask = np.zeros(n_s, dtype=bool)
        mask[list(chosen)] = True
        mask = mask if mode == "include" else ~mask
        if not mask.any():
            raise reader.error("start exclude: excludes every state")
        parsed.start = mask / mask.sum()
        return
    token = reader.peek()
    if token == "uniform":
        reader.take()
        parsed.start = np.full(n_s, 1.0 / n_s)
    elif token is not None and not _is_number(token):
        index = _resolve(reader, reader.take(), parsed.states, "state")
        parsed.start = np.zeros(n_s)
        parsed.start[index] = 1.0 / len(index)
    else:
        parsed.start = reader.numbers(n_s, "start")


def _matrix_or_keyword(reader: _Reader, rows: int, cols: int, what: str) -> np.ndarray:
    token = reader.peek()
    if token == "uniform":
        reader.take()
        return np.full((rows, cols), 1.0 / cols)
    if token == "identity":
        reader.take()
        if rows != cols:
            raise reader.error(f"{what}: identity needs a square matrix")
        return np.eye(rows)
    return reader.numbers(rows * cols, what).reshape(rows, cols)


def _parse_entry(reader: _Reader, parsed: _Parsed, kind: str) -> None:
    """One ``T:``, ``O:`` or ``R:`` entry in any of its forms."""
    assert parsed.states is not None and parsed.actions is not None and parsed.observations is not None
    n_s, n_o = len(parsed.states), len(parsed.observations)
    line = reader.line()
    reader.take()
    reader.expect_colon()
    # Index fields: T a : s : s' ; O a : s' : o ; R a : s : s' : o.
    field_kinds = {"T": ("action", "state", "state"), "O": ("action", "state", "observation"),
                   "R": ("action", "state", "state", "observation")}[kind]
    field_names = {"action": parsed.actions, "state": parsed.states, "observation": parsed.observations}
    indices: list[list[int]] = []
    for position, field_kind in enumerate(field_kinds):
        if position > 0:
            if reader.peek() != ":":
                break
            reader.take()
        token = reader.take()
        indices.append(_resolve(reader, token, field_names[field_kind], field_kind))
    what = f"{kind} entry"
    last_size = n_o if kind in ("O", "R") else n_s
    if kind == "R":
        if len(indices) == 4:
            reader.numbers(1, what)
        elif len(indices) == 3:
            reader.numbers(n_o, what)
        else:
            if len(indices) != 2:
                raise reader.error("R: needs an action and a start state", line)
            reader.numbers(n_s * n_o, what)
        return
    target = parsed.T if kind == "T" else parsed.O
    lines = parsed.T_lines if kind == "T" else parsed.O_lines
    assert target is not None and lines is not None
    actions = indices[0]
    if len(indices) == 3:
        value = reader.numbers(1, what)[0]
        for a in actions:
            target[np.ix_([a], indices[1], indices[2])] = value
            lines[np.ix_([a], indices[1])] = line
    elif len(indices) == 2:
        row_line = reader.line()
        if reader.peek() == "uniform":
            reader.take()
            row = np.full(last_size, 1.0 / last_size)
        else:
            row = reader.numbers(last_size, what)
        for a in actions:
            target[np.ix_([a], indices[1])] = row
            lines[np.ix_([a], indices[1])] = row_line
    else:
        matrix_line = reader.line()
        first = reader.position
        matrix = _matrix_or_keyword(reader, n_s, last_size, what)
        row_lines = np.full(n_s, matrix_line)
        if reader.position - first == n_s * last_size:  # numbers: one line per row where laid out so
            starts = [reader.tokens[first + r * last_size][1] for r in range(n_s)]
            row_lines = np.array(starts)
        for a in actions:
            target[a] = matrix
            lines[a] = row_lines


def parse_pomdp(text: str, name: str = "<text>") -> POMDP:
    """Read a POMDP from Cassandra ``.POMDP`` text; ``name`` (usually the file) labels errors."""
    reader = _Reader(text, name)
    parsed = _Parsed()
    while reader.position < len(reader.tokens):
        if not reader.at_section():
            raise reader.error(f"unexpected {reader.peek()!r}")
        keyword = reader.peek()
        assert keyword is not None  # at_section() saw it
        if keyword in ("T", "O", "R", "E", "start") and (
            parsed.states is None or parsed.actions is None or parsed.observations is None
        ):
            raise reader.error(f"{keyword}: states, actions and observations must come first")
        if keyword in ("T", "O") and parsed.T is None:
            n_s, n_a, n_o = len(parsed.states), len(parsed.actions), len(parsed.observations)  # type: ignore[arg-type]
            needed = 8 * (n_a * n_s * n_s + n_a * n_s * n_o + 2 * n_a * n_s)
            if needed > MAX_MODEL_BYTES:
                raise reader.error(f"{n_s:,} states, {n_a:,} actions and {n_o:,} observations need "
                                   f"{needed / 2**30:,.1f} GiB for T and O; the limit is {MAX_MODEL_BYTES / 2**20:.0f} MiB")
            parsed.T, parsed.O = np.zeros((n_a, n_s, n_s)), np.zeros((n_a, n_s, n_o))
            parsed.T_lines, parsed.O_lines = np.zeros((n_a, n_s), int), np.zeros((n_a, n_s), int)
        if keyword == "start":
            _parse_start(reader, parsed)
        elif keyword in ("T", "O", "R"):
            _parse_entry(reader, parsed, keyword)
        elif keyword == "E":
            raise reader.error("E: entries are not supported")
        else:
            reader.take()
            reader.expect_colon()
            if keyword == "discount":
                parsed.discount = float(reader.numbers(1, "discount")[0])
            elif keyword == "values":
                token = reader.take()
                if token not in ("reward", "rewards", "cost", "costs"):
                    raise reader.error(f"values: expected reward or cost, found {token!r}")
            else:
                symbols, named = _symbols(reader, keyword)
                setattr(parsed, keyword, symbols)
                parsed.named[keyword] = named
    return _finish(reader, parsed)


def _finish(reader: _Reader, parsed: _Parsed) -> POMDP:
    """Validate every probability row (naming the line that set it) and build the POMDP."""
    if parsed.states is None or parsed.actions is None or parsed.observations is None:
        raise POMDPFormatError(f"{reader.name}:1: states, actions and observations are required")
    if parsed.T is None or parsed.O is None or parsed.T_lines is None or parsed.O_lines is None:
        raise POMDPFormatError(f"{reader.name}:{reader.line() if reader.tokens else 1}: no T: or O: entries")
    for kind, matrix, lines in (("T", parsed.T, parsed.T_lines), ("O", parsed.O, parsed.O_lines)):
        negative = np.argwhere(matrix < 0)
        if len(negative):
            a, s = negative[0][:2]
            raise POMDPFormatError(f"{reader.name}:{int(lines[a, s])}: {kind} has a negative probability")
        sums = matrix.sum(axis=-1)
        bad = np.argwhere(np.abs(sums - 1.0) > SUM_TOLERANCE)
        if len(bad):
            a, s = bad[0]
            where = "s" if kind == "T" else "s'"
            line = int(lines[a, s]) or reader.line()
            raise POMDPFormatError(
                f"{reader.name}:{line}: {kind} row for action {parsed.actions[a]!r}, {where} "
                f"{parsed.states[s]!r} sums to {sums[a, s]:.6g}, not 1"
            )
    start = parsed.start if parsed.start is not None else np.full(len(parsed.states), 1.0 / len(parsed.states))
    if abs(start.sum() - 1.0) > SUM_TOLERANCE or np.any(start < 0):
        raise POMDPFormatError(f"{reader.name}:{parsed.start_line}: start distribution sums to {start.sum():.6g}, not 1")
    return POMDP(
        states=parsed.states, actions=parsed.actions, observations=parsed.observations,
        start=start, T=parsed.T, O=parsed.O, name=reader.name, discount=parsed.discount,
        has_names=dict(parsed.named),
    )
