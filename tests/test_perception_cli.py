"""shadowpsr render / calibrate / perceive through app.cli.main: outputs, and every bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from app.cli import main
from perception.calibration import VERSION
from perception.sources import open_source

CALIBRATION_SEGMENTS = "start_frame,end_frame,gesture\n" + "".join(
    f"{45 * i},{45 * (i + 1)},{g}\n" for i, g in enumerate(["Nod", "Talk", "None"] * 2)
)
TEST_SEGMENTS = "start_frame,end_frame,gesture\n0,45,None\n45,100,Nod\n100,160,Talk\n"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibration clip, its calibration, and a test clip, made once through the command line."""
    folder = tmp_path_factory.mktemp("cli")
    (folder / "segments.csv").write_text(CALIBRATION_SEGMENTS)
    (folder / "timeline.csv").write_text(TEST_SEGMENTS)
    assert main(["render", "--seed", "21", "--timeline", str(folder / "segments.csv"),
                 "-o", str(folder / "calib.avi"), "--truth", str(folder / "calib_truth.csv")]) == 0
    assert main(["calibrate", str(folder / "calib.avi"), "--labels", str(folder / "segments.csv"),
                 "-o", str(folder / "calib.json")]) == 0
    assert main(["render", "--seed", "21", "--timeline", str(folder / "timeline.csv"),
                 "-o", str(folder / "test.avi"), "--truth", str(folder / "test_truth.csv")]) == 0
    return folder


def test_render_writes_video_and_truth(workdir: Path) -> None:
    rows = list(csv.DictReader((workdir / "test_truth.csv").open()))
    assert len(rows) == 160
    assert [r["gesture"] for r in rows] == ["None"] * 45 + ["Nod"] * 55 + ["Talk"] * 60
    assert sum(1 for _ in open_source(str(workdir / "test.avi"))) == 160


def test_calibrate_writes_a_loadable_file(workdir: Path) -> None:
    data = json.loads((workdir / "calib.json").read_text())
    assert data["version"] == VERSION and set(data["examples"]) == {"Nod", "Talk", "None"}
    assert data["quality"]["marker_found_share"] > 0.9 and data["hand"]["direction"] is not None


def test_perceive_labels_the_clip(workdir: Path, tmp_path: Path) -> None:
    labels_path, overlay = tmp_path / "labels.csv", tmp_path / "overlay.avi"
    assert main(["perceive", str(workdir / "test.avi"), "--calibration", str(workdir / "calib.json"),
                 "-o", str(labels_path), "--overlay", str(overlay)]) == 0
    rows = list(csv.DictReader(labels_path.open()))
    truth = [r["gesture"] for r in csv.DictReader((workdir / "test_truth.csv").open())]
    assert list(rows[0]) == ["frame", "label", "p_nod", "p_talk", "p_none", "state", "guess", "reason"]
    assert len(rows) == len(truth)
    steady = [i for i in range(len(truth)) if i >= 6 and len(set(truth[i - 6 : i + 1])) == 1]
    correct = sum(rows[i]["label"] == truth[i] for i in steady)
    assert correct / len(steady) >= 0.85
    for row in rows:
        total = float(row["p_nod"]) + float(row["p_talk"]) + float(row["p_none"])
        assert abs(total - 1.0) < 1e-3
    assert sum(1 for _ in open_source(str(overlay))) == len(rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.csv", "overlay.avi"]  # no temp files


def test_synthetic_source_in_calibrate_and_perceive(tmp_path: Path) -> None:
    (tmp_path / "segments.csv").write_text("start_frame,end_frame,gesture\n0,30,Nod\n30,60,Talk\n60,90,None\n")
    assert main(["calibrate", "synthetic:4", "--labels", str(tmp_path / "segments.csv"),
                 "-o", str(tmp_path / "c.json")]) == 0
    assert main(["perceive", "synthetic:4", "--calibration", str(tmp_path / "c.json"),
                 "-o", str(tmp_path / "l.csv"), "--max-frames", "20"]) == 0
    assert len((tmp_path / "l.csv").read_text().splitlines()) == 21


def _bad_cases(workdir: Path, out: Path) -> list[tuple[list[str], str]]:
    (out / "bad_segments.csv").write_text("start_frame,end_frame,gesture\n0,10,Wave\n")
    (out / "short_segments.csv").write_text("start_frame,end_frame,gesture\n0,20,Nod\n20,40,Talk\n")
    (out / "version.json").write_text((workdir / "calib.json").read_text().replace(f'"version": {VERSION}', '"version": 9'))
    (out / "garbage.avi").write_bytes(b"\x00" * 64)
    (out / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (out / "huge_segments.csv").write_text("start_frame,end_frame,gesture\n0,1000000000000,Nod\n")
    (out / "negative.csv").write_text("start_frame,end_frame,gesture\n-5,10,Nod\n")
    data = (workdir / "test.avi").read_bytes()
    (out / "truncated.avi").write_bytes(data[: len(data) // 2])
    clip, calib, segments = str(workdir / "test.avi"), str(workdir / "calib.json"), str(workdir / "timeline.csv")
    o = str(out / "result")
    return [
        (["render", "--seed", "1", "--timeline", str(out / "missing.csv"), "-o", o + ".avi", "--truth", o + ".csv"], "missing.csv"),
        (["render", "--seed", "1", "--timeline", str(out / "bad_segments.csv"), "-o", o + ".avi", "--truth", o + ".csv"], "Wave"),
        (["render", "--seed", "1", "--timeline", segments, "-o", o + ".gif", "--truth", o + ".csv"], ".gif"),
        (["render", "--seed", "1", "--timeline", segments, "-o", str(out / "nofolder" / "v.avi"), "--truth", o + ".csv"], "nofolder"),
        (["render", "--seed", "1", "--timeline", segments, "-o", o + ".avi", "--truth", o + ".csv", "--width", "10"], "size"),
        (["render", "--seed", "1", "--timeline", segments, "-o", o + ".avi", "--truth", o + ".avi"], "truth must end in .csv"),
        (["calibrate", clip, "--labels", str(out / "missing.csv"), "-o", o + ".json"], "missing.csv"),
        (["calibrate", clip, "--labels", str(out / "short_segments.csv"), "-o", o + ".json"], "None"),
        (["calibrate", str(out / "missing.avi"), "--labels", segments, "-o", o + ".json"], "missing.avi"),
        (["calibrate", clip, "--labels", segments, "-o", o + ".txt"], ".json"),
        (["calibrate", clip, "--labels", segments, "-o", o + ".json", "--marker-pixel", "1,2"], "FRAME,X,Y"),
        (["calibrate", clip, "--labels", segments, "-o", o + ".json", "--marker-pixel", "0,5000,5"], "outside"),
        (["perceive", clip, "--calibration", str(out / "version.json"), "-o", o + ".csv"], "version"),
        (["perceive", clip, "--calibration", str(out / "missing.json"), "-o", o + ".csv"], "missing.json"),
        (["perceive", str(out / "garbage.avi"), "--calibration", calib, "-o", o + ".csv"], "garbage.avi"),
        (["perceive", "9", "--calibration", calib, "-o", o + ".csv"], "camera 9"),
        (["perceive", clip, "--calibration", calib, "-o", o + ".csv", "--overlay", o + ".gif"], ".gif"),
        (["perceive", clip, "--calibration", calib, "-o", o + ".csv", "--max-frames", "0"], "max-frames"),
        (["perceive", clip, "--calibration", calib, "-o", o + ".csv", "--timeout", "-1"], "--timeout"),
        (["perceive", clip, "--calibration", calib, "-o", o + ".csv", "--timeout", "nan"], "--timeout"),
        (["perceive", clip, "--calibration", str(out / "deep.json"), "-o", o + ".csv"], "nested"),
        (["perceive", str(out / "truncated.avi"), "--calibration", calib, "-o", o + ".csv"], "truncated"),
        (["perceive", "synthetic:-4", "--calibration", calib, "-o", o + ".csv"], "seed"),
        (["calibrate", clip, "--labels", str(out / "huge_segments.csv"), "-o", o + ".json"], "1000000000000"),
        (["calibrate", clip, "--labels", str(out / "negative.csv"), "-o", o + ".json"], "-5"),
        (["calibrate", clip, "--labels", segments, "-o", o + ".json", "--regularisation", "-1"], "regularisation"),
        (["calibrate", clip, "--labels", segments, "-o", o + ".json", "--marker-pixel", "1000000000000,5,5"], "outside"),
        (["calibrate", "synthetic:-1", "--labels", segments, "-o", o + ".json"], "seed"),
        (["calibrate", str(out / "truncated.avi"), "--labels", segments, "-o", o + ".json"], "truncated"),
        (["render", "--seed", "-1", "--timeline", segments, "-o", o + ".avi", "--truth", o + ".csv"], "--seed"),
        (["render", "--seed", "1", "--person-seed", "-7", "--timeline", segments, "-o", o + ".avi", "--truth", o + ".csv"], "--person-seed"),
        (["render", "--seed", "1", "--timeline", str(out / "huge_segments.csv"), "-o", o + ".avi", "--truth", o + ".csv"], "1000000000000"),
    ]


def test_every_bad_input_is_one_line_exit_2_and_writes_nothing(workdir: Path, tmp_path: Path, capsys) -> None:
    cases = _bad_cases(workdir, tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    for argv, expected in cases:
        status = main(argv)
        captured = capsys.readouterr()
        message = captured.err.strip()
        assert status == 2, (argv, message)
        assert len(message.splitlines()) == 1 and expected in message, (argv, message)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, argv  # nothing (half-)written


def test_bad_inputs_leave_no_native_library_noise_on_stderr(workdir: Path, tmp_path: Path) -> None:
    """Through a real process: FFmpeg and OpenCV write to file descriptor 2 directly; only our line may show."""
    import subprocess
    import sys

    cases = [(argv, expected) for argv, expected in _bad_cases(workdir, tmp_path)
             if expected in ("garbage.avi", "truncated", "nested", "1000000000000")]
    assert len(cases) >= 5
    root = Path(__file__).resolve().parents[1]
    for argv, expected in cases:
        done = subprocess.run([sys.executable, "-m", "app.cli", *argv], cwd=root, capture_output=True, text=True, timeout=120)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and expected in lines[0], (argv, done.stderr)


def test_calibrate_reports_quality_and_warns_on_a_mislabelled_segment(workdir: Path, tmp_path: Path, capsys) -> None:
    good = main(["calibrate", str(workdir / "calib.avi"), "--labels", str(workdir / "segments.csv"),
                 "-o", str(tmp_path / "good.json")])
    report = capsys.readouterr().out
    assert good == 0 and "cross-validated accuracy" in report and "marker found in" in report
    # the second Talk segment really shows Talk, but is labelled Nod
    wrong = CALIBRATION_SEGMENTS.replace("180,225,Nod", "180,225,Talk").replace("45,90,Talk", "45,90,Nod")
    (tmp_path / "wrong.csv").write_text(wrong)
    status = main(["calibrate", str(workdir / "calib.avi"), "--labels", str(tmp_path / "wrong.csv"),
                   "-o", str(tmp_path / "wrong.json")])
    out = capsys.readouterr().out
    assert status == 0 and "warning:" in out and "record the" in out, out
    assert main(["calibrate", str(workdir / "calib.avi"), "--labels", str(tmp_path / "wrong.csv"),
                 "-o", str(tmp_path / "strict.json"), "--strict"]) == 2
    assert not (tmp_path / "strict.json").exists()


def test_a_marker_colour_matching_nothing_is_replaced_with_a_warning(workdir: Path) -> None:
    """As the console's default colour can be: the clip's own band colour is used, and the report says so."""
    import json

    from perception.calibration import fit_calibration
    from perception.hand import MarkerColour
    from perception.sources import open_source
    from perception.timeline import Timeline

    band_hue = json.loads((workdir / "calib.json").read_text())["marker"]["hue"]
    frames = [packet.image for packet in open_source(str(workdir / "calib.avi"))]
    labels = Timeline.read_csv(workdir / "segments.csv").labels()
    wrong = MarkerColour(hue=(band_hue + 90) % 180)
    calibration = fit_calibration(frames, labels, marker=wrong)
    assert abs(((calibration.segmentation.marker.hue - band_hue + 90) % 180) - 90) < 5
    warning = calibration.quality.warnings[0]
    assert "marker colour given" in warning and "was used instead" in warning
    assert calibration.quality.marker_found_share > 0.9
