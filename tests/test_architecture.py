"""The import rules of docs/architecture.md, checked on the source itself."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("app", "psr", "robot", "perception", "sessions")
ALLOWED_OURS: dict[str, set[str]] = {
    "psr": set(),
    "perception": set(),
    "robot": set(),
    "sessions": {"psr", "perception", "robot"},
    "app": {"psr", "perception", "robot", "sessions"},
}


def imported_roots(path: Path) -> set[str]:
    """Top-level module names a source file imports (absolute imports only)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def package_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", OURS)
def test_packages_import_only_what_the_architecture_allows(package: str) -> None:
    for path in package_files(package):
        ours = imported_roots(path) & set(OURS) - {package}
        forbidden = ours - ALLOWED_OURS[package]
        assert not forbidden, f"{path.relative_to(ROOT)} imports {sorted(forbidden)}"


@pytest.mark.parametrize("package", ["psr", "perception", "robot", "sessions"])
def test_only_app_imports_viser(package: str) -> None:
    for path in package_files(package):
        assert "viser" not in imported_roots(path), f"{path.relative_to(ROOT)} imports viser"


def test_psr_uses_numpy_and_scipy_only() -> None:
    allowed = set(sys.stdlib_module_names) | {"numpy", "scipy", "psr"}
    for path in package_files("psr"):
        extra = imported_roots(path) - allowed
        assert not extra, f"{path.relative_to(ROOT)} imports {sorted(extra)}"
    for path in package_files("psr"):
        roots = imported_roots(path)
        assert not roots & {"os", "pathlib", "io", "shutil", "sqlite3"}, f"{path.relative_to(ROOT)} does I/O"
