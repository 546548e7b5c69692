"""One encoding of action-observation symbols as integers, for every learner's tables.

A pair (a, o) is the symbol ``a * |O| + o`` (``pair_code``); a sequence of symbols over an
alphabet of ``base`` symbols is one base-``base`` integer, first symbol most significant
(``sequence_code``); ``window_codes`` gives that integer for every window of a stream at
once. Tests, histories and stream windows are compared through these codes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def pair_code(action: int, observation: int, n_observations: int) -> int:
    """The symbol of one action-observation pair: ``a * |O| + o``."""
    return int(action) * int(n_observations) + int(observation)


def sequence_code(symbols: Sequence[int], base: int) -> int:
    """A symbol sequence as one base-``base`` integer (first symbol most significant)."""
    code = 0
    for symbol in symbols:
        code = code * base + int(symbol)
    return code


def window_codes(symbols: np.ndarray, length: int, base: int) -> np.ndarray:
    """``sequence_code`` of every window ``symbols[t : t + length]``.  # (N - length + 1,) int64"""
    n = symbols.size - length + 1
    codes = np.zeros(max(n, 0), dtype=np.int64)
    for i in range(length):
        codes = codes * base + symbols[i : i + n]
    return codes
