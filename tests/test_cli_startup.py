"""Commands that serve or write refuse bad start-up options at once, in one line, creating
nothing: output folders checked before the work, ports and hosts checked before a server
starts (viser would otherwise wait for ever or move to another port), the camera and the
robot checked before the console serves; the URL printed is the one served."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], timeout_s: float = 60.0) -> tuple[int, str, str, float]:
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=timeout_s, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return result.returncode, result.stdout, result.stderr, time.monotonic() - started


def test_reproduce_checks_its_output_folder_before_the_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Item 4: an output folder that cannot be written is refused before any pair is learned."""
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    for out in (blocker / "report", blocker, Path("/proc/shadowpsr-report")):
        status = main(["reproduce", "--pairs", "1", "--steps", "40", "--lengths", "2", "--out", str(out)])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and "--out" in err and "[1/" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_robot_show_refuses_a_bad_port_at_once_and_prints_the_real_url() -> None:
    """Items 5 and 10: port 99999 and a port in use are one line at once; --port 0 prints the port served."""
    status, _, err, seconds = _run(["robot", "show", "--port", "99999", "--seconds", "1"])
    assert status == 2 and err.count("\n") == 1 and "99999" in err and seconds < 60
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status, _, err, _ = _run(["robot", "show", "--port", str(port), "--seconds", "1"])
    assert status == 2 and err.count("\n") == 1 and "already in use" in err
    status, out, err, _ = _run(["robot", "show", "--port", "0", "--seconds", "1"], timeout_s=120)
    assert status == 0, err
    served = re.search(r"http://127\.0\.0\.1:(\d+)", out)
    assert served is not None and int(served.group(1)) > 0


@pytest.mark.parametrize("options, expected", [
    (["--host", "10.255.255.1"], "cannot listen there"),
    (["--host", "no-such-host.invalid"], "cannot be resolved"),
    (["--port", "99999"], "not a port number"),
    (["--camera", "missing-clip.mp4"], "no such file"),
    (["--robot", "r2d2"], "unknown robot"),
    (["--seed", "-1"], "--seed"),
])
def test_the_console_refuses_bad_start_up_options_and_creates_nothing(tmp_path: Path, options: list[str], expected: str) -> None:
    """Items 5 and 10: one line, exit 2, within seconds, and no data folder made."""
    data = tmp_path / "data"
    port = ["--port", "0"] if "--port" not in options else []
    status, _, err, seconds = _run(["console", "--data-dir", str(data), *port, *options])
    assert status == 2 and err.count("\n") == 1 and expected in err and seconds < 60, err
    assert not data.exists()


def test_the_console_refuses_a_port_in_use(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status, _, err, _ = _run(["console", "--data-dir", str(tmp_path / "data"), "--port", str(port)])
    assert status == 2 and err.count("\n") == 1 and "already in use" in err
    assert not (tmp_path / "data").exists()
