"""Shared test fixtures: every test runs with HOME and the data directory in a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

import os


def _shared_folder() -> Path:
    """The workplace's shared facts: $SHADOWPSR_SHARED, else ../shared beside the checkout,
    else /work/shared (where a clone elsewhere finds them)."""
    candidates = [os.environ.get("SHADOWPSR_SHARED"), Path(__file__).resolve().parents[1].parent / "shared",
                  "/work/shared"]
    for candidate in candidates:
        if candidate and (Path(candidate) / "data" / "pomdp").is_dir():
            return Path(candidate)
    return Path(__file__).resolve().parents[1].parent / "shared"


SHARED = _shared_folder()
POMDP_DIR = SHARED / "data" / "pomdp"


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep the rerun CLI's settings and any session data out of the real home folder."""
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / ".config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(home / ".local" / "share"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(home / ".cache"))
    monkeypatch.setenv("SHADOWPSR_DATA", str(home / "shadowpsr-data"))
    monkeypatch.setenv("MPLBACKEND", "Agg")


@pytest.fixture
def pomdp_dir() -> Path:
    """The standard POMDP benchmark files in shared/data/pomdp (skips when absent)."""
    if not POMDP_DIR.is_dir():
        pytest.skip(f"{POMDP_DIR} is not present")
    return POMDP_DIR
