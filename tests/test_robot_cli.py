"""``shadowpsr robot check`` and ``robot show``: the limit report, a real viser server, one-line errors."""

from __future__ import annotations

import json
import socket
import threading
import time
import urllib.request

import pytest

from app.cli import main


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_check_reports_every_gesture_inside_the_limits(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "check", "--robot", "wam4", "--robot", "ur5", "--json"]) == 0
    reports = json.loads(capsys.readouterr().out)
    assert [r["robot"] for r in reports] == ["wam4", "ur5"]
    for report in reports:
        limits = report["limits"]
        assert [row["gesture"] for row in report["gestures"]] == ["Nod", "Talk", "None", "any switch"]
        for row in report["gestures"]:
            assert row["ok"]
            assert row["position_margin_rad"] >= limits["position_margin_rad"]
            assert row["peak_velocity_rad_s"] <= limits["velocity_rad_s"]
            assert row["peak_acceleration_rad_s2"] <= limits["acceleration_rad_s2"]
        moving = {row["gesture"]: row for row in report["gestures"]}
        assert moving["Nod"]["peak_velocity_rad_s"] > 0 and moving["None"]["peak_velocity_rad_s"] == 0
        assert report["cycle_rate_hz"] <= report["max_safe_cycle_rate_hz"]


def test_check_prints_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "check", "--robot", "wam4"]) == 0
    out = capsys.readouterr().out
    assert "wam4: cycle rate 0.2 Hz" in out and "any switch" in out and "NO" not in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["robot", "check", "--robot", "kuka"], "unknown robot 'kuka'"),
        (["robot", "show", "--robot", "kuka"], "unknown robot 'kuka'"),
        (["robot", "check", "--robot", "missing.urdf"], "no such URDF file"),
        (["robot", "check", "--robot", "wam4", "--cycle-rate", "2"], "too fast"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_malformed_urdf_is_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='b'><link name='a'></robot")
    assert main(["robot", "show", "--robot", str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and err.count("\n") == 1


def test_show_serves_the_viser_client(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(main(["robot", "show", "--port", str(port), "--seconds", "1.0"])))
    thread.start()
    body = b""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not body:
        try:
            body = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).read()
        except OSError:
            time.sleep(0.2)
    thread.join(timeout=30)
    assert b"<html" in body.lower()
    assert result == [0]
    assert f"http://127.0.0.1:{port}" in capsys.readouterr().out
