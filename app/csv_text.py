"""CSV rows of per-step predictions as bytes, built by array operations (no per-row Python).

``shadowpsr psr evaluate --predictions`` writes a row a step (10^6 rows and more). Each
field is laid out in a fixed-width byte column with a mask of the bytes it uses; the rows are
the used bytes in order. A probability is rounded to 6 decimals by numpy's rule for
``np.round(p, 6)`` (the integer rint(p * 10^6)) and printed in its shortest form: ``0``,
``1``, ``0.5``, ``0.333208`` (the text pyarrow's CSV writer gives for the rounded value).
Symbols are printed as they are; callers send symbols that need quoting elsewhere.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

CHUNK = 1 << 18  # rows formatted at once (memory: about 60 bytes a row)


def prediction_rows(actions: np.ndarray, action_names: Sequence[str], observations: np.ndarray,
                    observation_names: Sequence[str], probabilities: np.ndarray) -> Iterator[bytes]:
    """``step,action,observation,p_1,...,p_O`` rows (newline-ended), a chunk of rows at a time.
    ``probabilities`` must lie in [0, 1].  # (N,), (N,), (N, O)"""
    tables = [_symbol_table(action_names), _symbol_table(observation_names)]
    n, n_columns = probabilities.shape
    step_width = len(str(max(n - 1, 0)))
    widths = [step_width, tables[0][0].shape[1], tables[1][0].shape[1]] + [8] * n_columns
    for begin in range(0, n, CHUNK):
        end = min(n, begin + CHUNK)
        text = np.empty((end - begin, sum(widths) + len(widths)), dtype=np.uint8)
        used = np.empty(text.shape, dtype=bool)
        starts = np.cumsum([0] + [width + 1 for width in widths])
        fields = [text[:, starts[i] : starts[i] + widths[i]] for i in range(len(widths))]
        masks = [used[:, starts[i] : starts[i] + widths[i]] for i in range(len(widths))]
        text[:, starts[1:] - 1] = ord(",")
        text[:, -1] = ord("\n")
        used[:, starts[1:] - 1] = True
        _integer_text(np.arange(begin, end), fields[0], masks[0])
        for codes, (table, lengths), field, mask in zip((actions, observations), tables, fields[1:3], masks[1:3]):
            codes = np.asarray(codes[begin:end], dtype=np.intp)
            field[...] = table.take(codes, axis=0)
            mask[...] = np.arange(table.shape[1]) < lengths.take(codes)[:, None]
        for j in range(n_columns):
            _probability_text(probabilities[begin:end, j], fields[3 + j], masks[3 + j])
        yield text[used].tobytes()


def _symbol_table(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Each name as a row of bytes (zero-padded) and its length.  # (n, width), (n,)"""
    encoded = [str(name).encode("utf-8") for name in names]
    width = max(len(name) for name in encoded)
    table = np.frombuffer(b"".join(name.ljust(width, b"\0") for name in encoded), dtype=np.uint8)
    return table.reshape(-1, width), np.array([len(name) for name in encoded])


_THREE = np.array([list(f"{i % 1000:03d}".encode()) for i in range(1001)], dtype=np.uint8)  # (1001, 3) i mod 1000
_TRAILING = np.array([3 - len(f"{i % 1000:03d}".rstrip("0")) for i in range(1001)])  # zeros ending those digits
_DECIMALS_USED = np.arange(8) < (np.arange(7)[:, None] + 2)  # bytes "0.ddd" uses with d decimals (row d)
_DECIMALS_USED[0, 1] = False  # no decimals: no point


def _integer_text(values: np.ndarray, text: np.ndarray, used: np.ndarray) -> None:
    """Non-negative integers, right-aligned in ``text`` (the leading bytes unused).  # (N, width)"""
    width = text.shape[1]
    groups = -(-width // 3)
    padded = np.empty((len(values), 3 * groups), dtype=np.uint8)  # 3 digits per group, most significant first
    rest = values.astype(np.int64)
    for group in range(groups - 1, -1, -1):
        quotient = rest // 1000
        padded[:, 3 * group : 3 * group + 3] = _THREE.take(rest - quotient * 1000, axis=0)
        rest = quotient
    text[...] = padded[:, 3 * groups - width :]
    lengths = np.searchsorted(10 ** np.arange(1, width, dtype=np.int64), values, side="right") + 1
    used[...] = np.arange(width) >= width - lengths[:, None]


def _probability_text(values: np.ndarray, text: np.ndarray, used: np.ndarray) -> None:
    """Values in [0, 1] rounded to 6 decimals, shortest form, left-aligned.  # (N, 8)"""
    micro = np.rint(values * 1e6).astype(np.int64)  # the integer np.round(values, 6) divides by 10^6
    high = micro // 1000  # (1000 for 1)
    low = micro - high * 1000
    text[:, 0] = np.where(micro >= 1_000_000, ord("1"), ord("0"))
    text[:, 1] = ord(".")
    text[:, 2:5] = _THREE.take(high, axis=0)  # (take: rows of a table, fast)
    text[:, 5:8] = _THREE.take(low, axis=0)
    decimals = np.where(low == 0, 3 - _TRAILING[high], 6 - _TRAILING[low])
    used[...] = _DECIMALS_USED.take(decimals, axis=0)
