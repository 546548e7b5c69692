"""`shadowpsr reproduce` on a small size: the report, the figures and the paper's comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.cli import main
from sessions.reproduce import ReproduceConfig, run_reproduce, summary_rows
from sessions.reproduce_report import write_report


def test_reproduce_small_learns_towards_the_floor_and_writes_the_report(tmp_path: Path) -> None:
    config = ReproduceConfig(seed=1, n_pairs=2, n_steps=600, max_lengths=(2,))
    lines: list[str] = []
    result = run_reproduce(config, progress=lines.append)
    assert len(lines) == 2
    rows = summary_rows(result, 2)
    for row, run in zip(rows, result.runs[2]):
        assert row["psr"] < row["naive"]  # paper: PSR below naive in every pair
        assert row["psr"] - row["floor"] < 0.05
        assert 1 <= row["kept"] <= 20 and row["initial"] == 20
        assert run.psr_errors.shape == (600,) and set(np.unique(run.bayes_errors)) <= {0, 1}
    report = write_report(result, tmp_path / "out")
    text = report.read_text()
    assert "| 1 |" in text and "SIMULATED" in text
    png = (tmp_path / "out" / "fig3_length2.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_reproduce_command_line(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    status = main(["reproduce", "--out", str(tmp_path / "r"), "--pairs", "1", "--steps", "200", "--lengths", "2"])
    captured = capsys.readouterr()
    assert status == 0
    assert "[1/1] length <= 2, pair 1" in captured.err
    assert Path(captured.out.strip()).name == "report.md"
    assert main(["reproduce", "--out", str(tmp_path / "m"), "--pairs", "1", "--steps", "200", "--lengths", "2", "--misread", "0.05"]) == 0
    assert "misread by the recogniser with probability 0.05" in (tmp_path / "m" / "report.md").read_text()
    capsys.readouterr()
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--steps", "5"]) == 2
    assert "n_steps must be at least 20" in capsys.readouterr().err


def test_reproduce_on_recorded_csv_streams(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from sessions.participants import HumanHumanPair

    stream = HumanHumanPair(seed=77).generate(300)
    recorded = tmp_path / "pair.csv"
    recorded.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in zip(stream.xs, stream.ys)))
    out = tmp_path / "rec"
    assert main(["reproduce", "--csv", str(recorded), "--lengths", "2", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "RECORDED DATA" in text and "No Bayes floor" in text and "pair.csv" in text
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\nNod,Nod\n")
    assert main(["reproduce", "--csv", str(bad), "--out", str(tmp_path / "bad")]) == 2
    assert "bad.csv: 1 steps; need at least 20" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
