"""`shadowpsr reproduce` on a small size: the report, the figures, and a broken learner failing it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from sessions.reproduce import ReproduceConfig, ReproduceResult, moving_average, run_reproduce, summary_rows
from sessions.reproduce_report import write_report

SMALL = {"seed": 3, "n_pairs": 2}  # tuning seeds (pairs 3000, 3001; 2000 steps), not the reported seed 0


@pytest.fixture(scope="module")
def memory_pairs() -> tuple[ReproduceResult, list[str]]:
    lines: list[str] = []
    return run_reproduce(ReproduceConfig(**SMALL), progress=lines.append), lines


def test_pairs_with_memory_psr_near_the_floor_and_the_report(memory_pairs, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    result, lines = memory_pairs
    assert len(lines) == 2
    rows = summary_rows(result, 2)
    for row, run in zip(rows, result.runs[2]):
        assert row["psr"] < row["naive"] and row["psr"] < row["order1"]
        assert row["psr"] - row["floor"] < 0.03 and row["below_naive"] and row["near_floor"]
        assert row["order1"] - row["floor"] > 0.015  # these pairs need more than the last exchange
        assert 1 <= row["kept"] <= 20 and row["initial"] == 20 and row["linear_dimension"] > row["kept"]
        assert set(run.errors) == {"psr", "paper_psr", "naive", "order1", "order2", "floor"}
        assert run.psr_errors.shape == (2000,) and set(np.unique(run.bayes_errors)) <= {0, 1}
    report = write_report(result, tmp_path / "out")
    text = report.read_text()
    assert "SIMULATED DATA" in text and "pairs with memory" in text and "| 1 |" in text
    assert "PSR within 0.03 of the Bayes floor in 2 of 2" in text
    png = (tmp_path / "out" / "errors_length2.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_a_broken_learner_comes_out_clearly_worse(memory_pairs) -> None:  # type: ignore[no-untyped-def]
    """The same PSR fed the pair's actions in shuffled order, through the same report."""
    good = summary_rows(memory_pairs[0], 2)
    broken = summary_rows(run_reproduce(ReproduceConfig(**SMALL, learner="shuffled")), 2)
    for ok, bad in zip(good, broken):
        assert bad["floor"] == ok["floor"] and bad["order1"] == ok["order1"]  # same pairs, same baselines
        assert bad["psr"] > ok["psr"] + 0.05
        assert not bad["near_floor"] and not bad["below_order1"]


def test_paper_exact_and_fig2_options() -> None:
    paper = run_reproduce(ReproduceConfig(**SMALL, paper_exact=True))
    assert paper.config.steps == 1000 and paper.config.psr_learner == "gradient"
    row = summary_rows(paper, 2)[0]
    assert row["initial"] == 20 and row["kept"] < 20 and not np.isnan(row["discovery_p"])
    assert "paper_psr" not in paper.runs[2][0].errors  # the PSR column is the paper's own
    fig2 = run_reproduce(ReproduceConfig(seed=3, n_pairs=1, model="fig2"))
    assert fig2.config.steps == 1000
    fig2_row = summary_rows(fig2, 2)[0]
    assert fig2_row["linear_dimension"] == 2
    assert abs(fig2_row["order1"] - fig2_row["floor"]) < 0.01  # Fig. 2 needs no memory: the last pair is enough


def test_moving_average() -> None:
    np.testing.assert_allclose(moving_average([1, 0, 1, 1], 2), [1.0, 0.5, 0.5, 1.0])


def test_reproduce_command_line(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    status = main(["reproduce", "--out", str(tmp_path / "r"), "--pairs", "1", "--steps", "300"])
    captured = capsys.readouterr()
    assert status == 0
    assert "[1/1] length <= 2, pair 1" in captured.err
    assert Path(captured.out.strip()).name == "report.md"
    assert main(["reproduce", "--out", str(tmp_path / "m"), "--pairs", "1", "--steps", "200", "--model", "fig2",
                 "--misread", "0.05"]) == 0
    assert "misread by the recogniser with probability 0.05" in (tmp_path / "m" / "report.md").read_text()
    assert main(["reproduce", "--out", str(tmp_path / "p"), "--pairs", "1", "--steps", "200", "--paper-exact",
                 "--lengths", "2,3"]) == 0
    text = (tmp_path / "p" / "report.md").read_text()
    assert "paper-exact" in text and "length <= 3" in text and (tmp_path / "p" / "errors_length3.png").exists()
    capsys.readouterr()
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--steps", "5"]) == 2
    assert "n_steps must be at least 20" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "y"), "--paper-exact", "--learner", "shuffled"]) == 2
    assert "--paper-exact" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "z"), "--misread", "0.05"]) == 2
    assert "misread applies to Fig. 2 pairs" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "z").exists()


def test_reproduce_on_recorded_csv_streams(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from sessions.participants import MemoryHumanPair

    stream = MemoryHumanPair(seed=77).generate(300)
    recorded = tmp_path / "pair.csv"
    recorded.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in zip(stream.xs, stream.ys)))
    out = tmp_path / "rec"
    assert main(["reproduce", "--csv", str(recorded), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "RECORDED DATA" in text and "No Bayes floor" in text and "pair.csv" in text
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\nNod,Nod\n")
    assert main(["reproduce", "--csv", str(bad), "--out", str(tmp_path / "bad")]) == 2
    assert "bad.csv: 1 steps; need at least 20" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
