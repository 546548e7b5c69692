"""``shadowpsr psr``: outputs that are inputs, missing or unwritable folders, memory bombs,
negative seeds, huge fields; each is one line on stderr, exit 2, nothing written or changed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from app.cli import main


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        status = main(argv)
    except SystemExit as exit_info:
        status = int(exit_info.code)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture
def world(pomdp_dir: Path, tmp_path: Path, capsys) -> Path:
    (tmp_path / "t.POMDP").write_text((pomdp_dir / "tiger.95.POMDP").read_text())
    status, _, err = run(["psr", "sample", str(tmp_path / "t.POMDP"), "--steps", "300", "--seed", "1",
                          "-o", str(tmp_path / "s.csv")], capsys)
    assert status == 0, err
    (tmp_path / "link.POMDP").symlink_to(tmp_path / "t.POMDP")
    (tmp_path / "link.csv").symlink_to(tmp_path / "s.csv")
    (tmp_path / "big.POMDP").write_text("states: 100000\nactions: 2\nobservations: 2\nT: * identity\n")
    (tmp_path / "huge.POMDP").write_text("states: 99999999999999999999\nactions: 2\nobservations: 2\n")
    (tmp_path / "field.csv").write_text("action,observation\nlisten," + "x" * 140_000 + "\n")
    return tmp_path


CASES = [
    (["psr", "sample", "{t}/t.POMDP", "--steps", "10", "--seed", "1", "-o", "{t}/t.POMDP"], "is also an input"),
    (["psr", "sample", "{t}/link.POMDP", "--steps", "10", "--seed", "1", "-o", "{t}/t.POMDP"], "is also an input"),
    (["psr", "sample", "{t}/t.POMDP", "--steps", "10", "--seed", "1", "-o", "{t}/../{name}/t.POMDP"], "is also an input"),
    (["psr", "evaluate", "{t}/s.csv", "--predictions", "{t}/s.csv"], "is also an input"),
    (["psr", "evaluate", "{t}/s.csv", "--predictions", "{t}/link.csv"], "is also an input"),
    (["psr", "evaluate", "{t}/s.csv", "--test", "{t}/s.csv", "--predictions", "{t}/link.csv"], "is also an input"),
    (["psr", "evaluate", "{t}/s.csv", "--model", "{t}/t.POMDP", "--predictions", "{t}/t.POMDP"], "is also an input"),
    (["psr", "evaluate", "{t}/s.csv", "--predictions", "{t}/missing/p.csv"], "does not exist"),
    (["psr", "evaluate", "{t}/s.csv", "--predictions", "/proc/p.csv"], "not writable"),
    (["psr", "sample", "{t}/t.POMDP", "--steps", "10", "--seed", "1", "-o", "/proc/s.csv"], "not writable"),
    (["psr", "rank", "{t}/big.POMDP"], "149.0 GiB"),
    (["psr", "sample", "{t}/big.POMDP", "--steps", "10", "--seed", "1", "-o", "{t}/o.csv"], "GiB for T and O"),
    (["psr", "rank", "{t}/huge.POMDP"], "is more than the 100,000"),
    (["psr", "sample", "{t}/t.POMDP", "--steps", "100000000000", "--seed", "1", "-o", "{t}/o.csv"], "--steps"),
    (["psr", "sample", "{t}/t.POMDP", "--steps", "10", "--seed", "-1", "-o", "{t}/o.csv"], "--seed"),
    (["psr", "evaluate", "{t}/field.csv"], "140,000 characters"),
    (["psr", "evaluate", "{t}/s.csv", "--rank", "0"], "--rank"),
    (["psr", "evaluate", "{t}/s.csv", "--rank", "3"], "--rank applies"),
    (["psr", "evaluate", "{t}/s.csv", "--discover-at", "nan"], "--discover-at"),
    (["psr", "evaluate", "{t}/s.csv", "--max-length", "3", "--learner", "gradient", "--model", "{t}/t.POMDP"], None),
]


@pytest.mark.parametrize(("argv", "fragment"), CASES)
def test_refused_with_one_line_and_nothing_changed(world: Path, capsys, argv: list[str], fragment: str | None) -> None:
    argv = [a.replace("{t}", str(world)).replace("{name}", world.name) for a in argv]
    before = snapshot(world)
    status, out, err = run(argv, capsys)
    if fragment is None:  # a sane request still works
        assert status == 0, err
        return
    assert status == 2 and fragment in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert snapshot(world) == before


def test_unwritable_folder_is_refused_before_the_work(world: Path, capsys) -> None:
    if os.geteuid() == 0:
        pytest.skip("permission bits do not bind root (the /proc cases above cover the probe)")
    locked = world / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    status, _, err = run(["psr", "evaluate", str(world / "s.csv"), "--predictions", str(locked / "p.csv")], capsys)
    assert status == 2 and "not writable" in err


def test_gradient_memory_bomb_names_the_figure(world: Path, pomdp_dir: Path, capsys) -> None:
    cheese = pomdp_dir / "cheese.95.POMDP"
    status, _, err = run(["psr", "sample", str(cheese), "--steps", "200", "--seed", "1", "-o", str(world / "c.csv")], capsys)
    assert status == 0, err
    status, _, err = run(["psr", "evaluate", str(world / "c.csv"), "--max-length", "3", "--model", str(cheese)], capsys)
    assert status == 2 and "22,764" in err and "GiB" in err, err


def test_sequences_are_compact(world: Path) -> None:
    from app.psr_io import read_sequence

    actions, observations, alphabet = read_sequence(world / "s.csv")
    assert actions.dtype.itemsize == 1 and observations.dtype.itemsize == 1 and len(actions) == 300
    assert alphabet.actions == ("listen", "open-left", "open-right")


def test_evaluate_reports_the_selection(world: Path, capsys) -> None:
    status, _, err = run(["psr", "sample", str(world / "t.POMDP"), "--steps", "3000", "--seed", "2", "-o",
                          str(world / "long.csv")], capsys)
    assert status == 0, err
    status, out, err = run(["psr", "evaluate", str(world / "long.csv"), "--learner", "spectral", "--json"], capsys)
    assert status == 0, err
    report = json.loads(out)
    assert report["selection"]["chosen"]["rank"] == report["rank"]


def test_spaces_and_blank_rows_read_as_before(tmp_path: Path) -> None:
    """Cells are stripped and blank rows skipped, whichever reader takes the file."""
    from app.psr_io import read_sequence

    plain = tmp_path / "plain.csv"
    plain.write_text("action,observation\nlisten,tiger-left\n\nopen-left,tiger-right\n")
    spaced = tmp_path / "spaced.csv"
    spaced.write_text("action, observation\n listen , tiger-left\n,\nopen-left,tiger-right \n")
    first, second = read_sequence(plain), read_sequence(spaced)
    assert first[2] == second[2] and first[2].actions == ("listen", "open-left")
    assert first[0].tolist() == second[0].tolist() == [0, 1] and first[1].tolist() == second[1].tolist() == [0, 1]
