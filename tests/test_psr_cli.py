"""``shadowpsr psr rank | sample | evaluate`` and every bad-input path (exit 2, nothing written)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from app.cli import main


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        status = main(argv)
    except SystemExit as exit_info:  # argparse usage errors
        status = int(exit_info.code)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_rank_text_and_json(pomdp_dir: Path, capsys) -> None:
    status, out, _ = run(["psr", "rank", str(pomdp_dir / "network.POMDP")], capsys)
    assert status == 0 and "linear dimension 7" in out and "[unrestrict up]" in out
    status, out, _ = run(["psr", "rank", str(pomdp_dir / "4x3.95.POMDP"), "--json"], capsys)
    report = json.loads(out)
    assert report["linear_dimension"] == 10 == len(report["core_tests"]) and report["belief_rank"] == 11
    status, out, _ = run(["psr", "rank", str(pomdp_dir / "4x3.95.POMDP"), "--json", "--max-length", "1"], capsys)
    assert json.loads(out)["linear_dimension"] < 10


def sample(pomdp_dir: Path, name: str, steps: int, seed: int, path: Path, capsys) -> None:
    status, _, err = run(["psr", "sample", str(pomdp_dir / name), "--steps", str(steps), "--seed", str(seed),
                          "-o", str(path)], capsys)
    assert status == 0, err


def test_sample_writes_named_symbols(pomdp_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "tiger.csv"
    sample(pomdp_dir, "tiger.95.POMDP", 500, 1, out, capsys)
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["action", "observation"] and len(rows) == 501
    assert {r[0] for r in rows[1:]} <= {"listen", "open-left", "open-right"}
    indexed = tmp_path / "cheese.csv"
    sample(pomdp_dir, "cheese.95.POMDP", 50, 1, indexed, capsys)  # cheese's observations are a count
    rows = list(csv.reader(indexed.open()))[1:]
    assert all(r[0] in ("N0", "S0", "E0", "W0") and r[1] in list("0123456") for r in rows)
    assert list(tmp_path.glob(".*tmp")) == []


@pytest.mark.parametrize("learner", ["gradient", "spectral", "naive", "exact"])
def test_evaluate_every_learner_with_model_and_test(pomdp_dir: Path, tmp_path: Path, capsys, learner: str) -> None:
    train, test, predictions = tmp_path / "train.csv", tmp_path / "test.csv", tmp_path / "p.csv"
    sample(pomdp_dir, "tiger.95.POMDP", 3000, 1, train, capsys)
    sample(pomdp_dir, "tiger.95.POMDP", 500, 2, test, capsys)
    status, out, err = run(["psr", "evaluate", str(train), "--learner", learner, "--model",
                            str(pomdp_dir / "tiger.95.POMDP"), "--test", str(test), "--predictions",
                            str(predictions), "--json"], capsys)
    assert status == 0, err
    report = json.loads(out)
    assert report["learner"] == learner and report["train"]["steps"] == 3000 and report["test"]["steps"] == 500
    assert 0 <= report["test"]["error_rate"] <= 1 and report["test"]["mse"] >= 0
    if learner == "exact":
        assert report["test"]["mse"] < 1e-20 and report["core_tests"] == ["[listen tiger-left]", "[listen tiger-right]"]
    rows = list(csv.reader(predictions.open()))
    assert rows[0] == ["step", "action", "observation", "p_tiger-left", "p_tiger-right"] and len(rows) == 501
    assert all(abs(float(r[3]) + float(r[4]) - 1) < 1e-5 for r in rows[1:])


def test_evaluate_text_with_discovery_without_model(pomdp_dir: Path, tmp_path: Path, capsys) -> None:
    train = tmp_path / "paint.csv"
    sample(pomdp_dir, "paint.95.POMDP", 2000, 3, train, capsys)
    status, out, err = run(["psr", "evaluate", str(train), "--discover-at", "0.5", "--max-length", "1"], capsys)
    assert status == 0, err
    assert "one-step error" in out and "naive error" in out and "MSE" not in out and "core tests" in out


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["psr", "rank", "{tmp}/missing.POMDP"], "no such file"),
        (["psr", "rank", "{data}/ejs7.POMDP"], "ejs7.POMDP:22:"),
        (["psr", "rank", "{data}/tiger.95.POMDP", "--max-length", "0"], "--max-length"),
        (["psr", "sample", "{data}/ejs7.POMDP", "--steps", "10", "--seed", "1", "-o", "{tmp}/out.csv"], "ejs7.POMDP:22:"),
        (["psr", "sample", "{data}/tiger.95.POMDP", "--steps", "0", "--seed", "1", "-o", "{tmp}/out.csv"], "--steps"),
        (["psr", "sample", "{data}/tiger.95.POMDP", "--steps", "5", "--seed", "1", "--policy", "greedy", "-o", "{tmp}/out.csv"], "--policy"),
        (["psr", "sample", "{data}/tiger.95.POMDP", "--steps", "5", "--seed", "1", "-o", "{tmp}/nofolder/out.csv"], "does not exist"),
        (["psr", "evaluate", "{tmp}/header.csv", "--predictions", "{tmp}/out.csv"], "header.csv:1:"),
        (["psr", "evaluate", "{tmp}/good.csv", "--model", "{data}/tiger.95.POMDP", "--predictions", "{tmp}/out.csv"], "good.csv:3: unknown observation"),
        (["psr", "evaluate", "{tmp}/good.csv", "--test", "{tmp}/other.csv", "--predictions", "{tmp}/out.csv"], "other.csv:2: unknown action"),
        (["psr", "evaluate", "{tmp}/good.csv", "--learner", "magic", "--predictions", "{tmp}/out.csv"], "--learner"),
        (["psr", "evaluate", "{tmp}/good.csv", "--learner", "exact", "--predictions", "{tmp}/out.csv"], "--model"),
        (["psr", "evaluate", "{tmp}/good.csv", "--discover-at", "1.5", "--predictions", "{tmp}/out.csv"], "--discover-at"),
        (["psr", "evaluate", "{tmp}/good.csv", "--max-length", "9", "--predictions", "{tmp}/out.csv"], "--max-length"),
        (["psr", "evaluate", "{tmp}/fields.csv", "--predictions", "{tmp}/out.csv"], "fields.csv:2:"),
        (["psr", "evaluate", "{tmp}/missing.csv", "--predictions", "{tmp}/out.csv"], "no such file"),
        (["psr", "sample", "{data}/tiger.95.POMDP", "--steps", "many", "--seed", "1", "-o", "{tmp}/out.csv"], "invalid int"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(pomdp_dir: Path, tmp_path: Path, capsys,
                                                          argv: list[str], fragment: str) -> None:
    write(tmp_path / "header.csv", "act,obs\n0,1\n")
    write(tmp_path / "good.csv", "action,observation\nlisten,tiger-left\nlisten,tiger-middle\n")
    write(tmp_path / "other.csv", "action,observation\njump,tiger-left\n")
    write(tmp_path / "fields.csv", "action,observation\nlisten,tiger-left,extra\n")
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{data}", str(pomdp_dir)) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    status, out, err = run(argv, capsys)
    assert status == 2
    assert fragment in err
    if "invalid int" not in fragment:
        assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, no temp files


@pytest.mark.parametrize(("length", "tests"), [(1, 9), (2, 90)])
def test_gradient_on_a_large_alphabet_takes_any_length(tmp_path: Path, capsys, length: int, tests: int) -> None:
    """Nine action-observation pairs: length 1 is the dense learner over 9 tests, length 2 the
    co-executed (sparse) learner over all 9 + 81 tests; both run."""
    import numpy as np

    rng = np.random.default_rng(0)
    sequence = tmp_path / "seq.csv"
    sequence.write_text("action,observation\n" + "".join(f"a{a},o{o}\n" for a, o in rng.integers(0, 3, (500, 2))))
    assert main(["psr", "evaluate", str(sequence), "--max-length", str(length), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["train"]["steps"] == 500 and len(report["core_tests"]) == tests
