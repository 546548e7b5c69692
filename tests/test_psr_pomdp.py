"""The Cassandra .POMDP reader and the exact linear dimension of the benchmark files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from psr.exact import linear_dimension
from psr.exceptions import PSRError
from psr.pomdp import POMDP, POMDPFormatError, parse_pomdp

SLOW_FILES = {"hallway.POMDP", "hallway2.POMDP"}  # seconds each; shown by `shadowpsr psr rank` instead


def readme_dimensions(pomdp_dir: Path) -> dict[str, int]:
    """file -> linear dimension from the README table (the ejs1..ejs6 row is a range, skipped)."""
    table: dict[str, int] = {}
    for line in (pomdp_dir / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].endswith(".POMDP") and cells[4].isdigit():
            table[cells[0]] = int(cells[4])
    return table


def well_formed(pomdp_dir: Path) -> list[Path]:
    return sorted(p for p in pomdp_dir.glob("*.POMDP") if p.name != "ejs7.POMDP")


def test_every_well_formed_file_parses_into_stochastic_matrices(pomdp_dir: Path) -> None:
    files = well_formed(pomdp_dir)
    assert len(files) == 21
    for path in files:
        model = parse_pomdp(path.read_text(), path.name)
        assert np.allclose(model.T.sum(axis=2), 1.0) and np.allclose(model.O.sum(axis=2), 1.0)
        assert np.isclose(model.start.sum(), 1.0)
        assert model.T.shape == (model.n_actions, model.n_states, model.n_states)


def test_sizes_match_the_readme(pomdp_dir: Path) -> None:
    for line in (pomdp_dir / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].endswith(".POMDP") and cells[1].isdigit():
            model = parse_pomdp((pomdp_dir / cells[0]).read_text(), cells[0])
            assert (model.n_states, model.n_actions, model.n_observations) == tuple(map(int, cells[1:4]))


def test_rank_equals_the_readme_linear_dimension(pomdp_dir: Path) -> None:
    table = readme_dimensions(pomdp_dir)
    checked = 0
    for name, expected in table.items():
        if name in SLOW_FILES:
            continue
        model = parse_pomdp((pomdp_dir / name).read_text(), name)
        assert linear_dimension(model).rank == expected, name
        checked += 1
    assert checked == 13
    for number in range(1, 7):  # the README gives 2-3 for ejs1..ejs6; at most |S|
        model = parse_pomdp((pomdp_dir / f"ejs{number}.POMDP").read_text(), "ejs")
        assert 2 <= linear_dimension(model).rank <= min(3, model.n_states)


def test_ejs7_is_refused_naming_the_line(pomdp_dir: Path) -> None:
    text = (pomdp_dir / "ejs7.POMDP").read_text()
    with pytest.raises(POMDPFormatError) as info:
        parse_pomdp(text, "ejs7.POMDP")
    message = str(info.value)
    line = int(re.match(r"ejs7\.POMDP:(\d+):", message).group(1))
    row = [float(x) for x in text.splitlines()[line - 1].split()]
    assert abs(sum(row) - 1.0) > 0.05  # the line named is the row that does not sum to 1
    assert "\n" not in message and isinstance(info.value, PSRError)


HAND = """# a hand-made file using every form
discount: 0.9
values: reward
states: a b c
actions: 2
observations: x y
start include: a b
T: 1
identity
T: * : a : b 1.0
T: * : a : a 0.0
T: 0 : b
0.5 0.5 0.0
T: 1 : b
uniform
T: * : c
0 0 1
O: 0
0.2 0.8
0.6 0.4
1 0
O: 1 : * : x 0.25
O: 1 : * : y 0.75
R: * : * : * : * 1
"""


def test_every_entry_form_is_read() -> None:
    model = parse_pomdp(HAND, "hand")
    assert model.states == ("a", "b", "c") and model.actions == ("0", "1")
    assert np.allclose(model.start, [0.5, 0.5, 0.0])
    assert np.allclose(model.T[0], [[0, 1, 0], [0.5, 0.5, 0], [0, 0, 1]])
    assert np.allclose(model.T[1], [[0, 1, 0], [1 / 3] * 3, [0, 0, 1]])
    assert np.allclose(model.O[0], [[0.2, 0.8], [0.6, 0.4], [1, 0]])
    assert np.allclose(model.O[1], [[0.25, 0.75]] * 3)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (HAND.replace("states: a b c", "states: a b c").replace("T: 0 : b\n0.5 0.5 0.0", "T: 0 : b\n0.5 0.6 0.0"), "hand:13:"),
        (HAND.replace("T: * : a : b 1.0", "T: * : q : b 1.0"), "unknown state 'q'"),
        (HAND.replace("0 0 1", "0 0 banana"), "expected a number"),
        (HAND + "O: 1 : a\n0.5\n", "expected 2 numbers"),
        (HAND.replace("start include: a b", "start:\n0.5 0.6 0.0"), "start distribution"),
        ("states: 2\nT: 0\nidentity\n", "must come first"),
    ],
)
def test_malformed_text_names_the_line(text: str, fragment: str) -> None:
    with pytest.raises(POMDPFormatError) as info:
        parse_pomdp(text, "hand")
    assert fragment in str(info.value) and str(info.value).startswith("hand:")


def test_model_is_frozen_and_validated() -> None:
    model = parse_pomdp(HAND, "hand")
    with pytest.raises(ValueError):
        model.T[0, 0, 0] = 0.5
    with pytest.raises(PSRError):
        POMDP(("s",), ("a",), ("o",), np.array([1.0]), np.array([[[0.5]]]), np.array([[[1.0]]]))
