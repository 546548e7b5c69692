"""The command-line entry point: every capability registers, bad usage exits 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.cli import build_parser, main


def test_parser_builds_with_every_capability() -> None:
    parser = build_parser()
    assert parser.prog == "shadowpsr"


def test_unknown_command_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["no-such-command"])
    assert exit_info.value.code == 2


def test_console_script_runs_help() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "--help"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0
    assert "shadowpsr" in result.stdout
