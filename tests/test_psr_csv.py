"""The sequence reader's byte path and the predictions writer of ``psr evaluate`` (app.psr_io,
app.csv_text) give what the general pyarrow reader and writer give."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from app import psr_io
from app.errors import CommandError
from psr.sequences import Alphabet


def _rows(rng: np.random.Generator, n: int, actions: str, observations: str) -> list[str]:
    return [f"{actions[a]},{observations[o]}" for a, o in zip(rng.integers(0, len(actions), n), rng.integers(0, len(observations), n))]


@pytest.mark.parametrize("newline, last", [("\n", "\n"), ("\r\n", "\r\n"), ("\n", "")])
def test_one_character_files_read_as_the_block_reader_reads_them(tmp_path: Path, newline: str, last: str) -> None:
    rng = np.random.default_rng(4)
    path = tmp_path / "s.csv"
    path.write_bytes(("action,observation" + newline + newline.join(_rows(rng, 5_000, "ba9", "xy")) + last).encode())
    fast = psr_io._read_characters(path, None)
    assert fast is not None
    general = psr_io._read_fast(path, None)
    assert fast[2] == general[2] == Alphabet(("9", "a", "b"), ("x", "y"))
    assert np.array_equal(fast[0], general[0]) and np.array_equal(fast[1], general[1]) and len(fast[0]) == 5_000
    assert fast[0].dtype == general[0].dtype and fast[1].dtype == general[1].dtype
    given = Alphabet(("b", "a", "9", "c"), ("y", "x"))  # a model's order, with a symbol the file does not use
    fast, general = psr_io._read_characters(path, given), psr_io._read_fast(path, given)
    assert fast is not None and np.array_equal(fast[0], general[0]) and np.array_equal(fast[1], general[1])


@pytest.mark.parametrize("text", ["action,observation\n0,1\n\n1,0\n", "action,observation\n0, 1\n1,0\n",
                                  "action,observation\n0,1\n10,0\n", "action, observation\n0,1\n",
                                  'action,observation\n",",1\n', "action,observation\n"])
def test_other_layouts_are_left_to_the_general_readers(tmp_path: Path, text: str) -> None:
    path = tmp_path / "s.csv"
    path.write_text(text)
    assert psr_io._read_characters(path, None) is None


def test_an_unknown_symbol_is_still_named_by_its_line(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("action,observation\n0,1\n1,0\n2,1\n")
    with pytest.raises(CommandError, match=r"s.csv:4: unknown action '2'"):
        psr_io.read_sequence(path, Alphabet(("0", "1"), ("0", "1")))


def test_predictions_text_is_the_pyarrow_writers(tmp_path: Path) -> None:
    """The same bytes as pyarrow's CSV writer on the rounded values, edge values included."""
    rng = np.random.default_rng(5)
    n = 20_000
    probabilities = rng.random((n, 3))
    edges = [0.0, 1.0, 1e-4, 6.7e-5, 1e-6, 5e-7, 4.999e-7, 0.5, 0.1, 0.9999995, 0.99999949, 0.123456789, 2.5e-6, 0.4999995]
    probabilities[: len(edges), 0] = edges
    probabilities[len(edges) : 2 * len(edges), 2] = edges
    actions, observations = rng.integers(0, 2, n).astype(np.int8), rng.integers(0, 3, n).astype(np.int8)
    names = (("listen", "open-left"), ("x", "yy", "tiger-right"))
    header = ["step", "action", "observation", "p_x", "p_yy", "p_tiger-right"]
    psr_io.write_predictions(tmp_path / "fast.csv", header, actions, names[0], observations, names[1], probabilities)
    columns = [np.arange(n), psr_io.symbol_column(actions, names[0]), psr_io.symbol_column(observations, names[1])]
    psr_io.write_columns(tmp_path / "arrow.csv", header, columns + [np.round(probabilities[:, j], 6) for j in range(3)])
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "arrow.csv").read_bytes()
    rows = list(csv.reader((tmp_path / "fast.csv").open()))
    assert rows[1][:4] == ["0", names[0][actions[0]], names[1][observations[0]], "0"] and rows[2][3] == "1"


def test_symbols_that_need_quoting_are_quoted(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    psr_io.write_predictions(path, ["step", "action", "observation", "p_a", "p_b"], np.array([0, 1]), ("x,y", "z"),
                             np.array([1, 0]), ("a", "b"), np.array([[0.25, 0.75], [0.5, 0.5]]))
    rows = list(csv.reader(path.open()))
    assert rows[1] == ["0", "x,y", "b", "0.25", "0.75"] and rows[2] == ["1", "z", "a", "0.5", "0.5"]
