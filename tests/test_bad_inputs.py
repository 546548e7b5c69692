"""Every command against its bad inputs (tests/bad_inputs/cases.py): exit 2, one line on stderr,
no traceback, nothing written or changed, no hang. In-process (app.cli.main on a worker thread,
file descriptors captured) for speed; ``benchmarks/bad_inputs.py`` runs every case, the slow
ones too, as a separate process and prints the count handled.

Every area (study, psr, perception) is held to the rule.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator

import pytest
from bad_inputs.cases import CASES, Case
from bad_inputs.harness import (
    Workspace, build_workspace, busy_port, changes, copy_workspace, digest, expand, run_in_process,
)

from sessions.liveness import SessionLock

FAST = [case for case in CASES if not case.slow]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return build_workspace(tmp_path_factory.mktemp("bad-inputs") / "prepared")


@pytest.fixture(scope="module")
def shared(prepared: Workspace) -> Iterator[tuple[Workspace, SessionLock]]:
    """One copy for all cases (each case checks that it changed nothing; one that did gets a
    fresh copy for the next case). Its ``live-data`` session is held live all along."""
    with busy_port() as port:
        copy = copy_workspace(prepared, prepared.root.parent / "ws", port)
        lock = SessionLock(copy.root / "live-data", copy.session_id).acquire()
        try:
            yield copy, lock
        finally:
            lock.release()


@pytest.fixture
def workspace(shared: tuple[Workspace, SessionLock], prepared: Workspace) -> Iterator[Workspace]:
    copy, lock = shared
    yield copy
    if changes(digest(prepared.root), digest(copy.root)):
        lock.release()
        shutil.rmtree(copy.root)
        copy_workspace(prepared, copy.root, copy.busy_port)
        lock.acquire()


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name) for c in FAST])
def test_bad_input_is_refused_in_one_line(case: Case, workspace: Workspace, capfd: pytest.CaptureFixture[str]) -> None:
    outcome = run_in_process(expand(case.argv, workspace), workspace, case.stdin, capfd)
    assert outcome.problems() == [], f"{case.name}: {outcome.problems()} stderr: {outcome.stderr[-600:]!r}"


def test_the_list_is_long_and_covers_every_command() -> None:
    from app.cli import COMMAND_MODULES, build_parser

    assert len(CASES) >= 150 and len({c.name for c in CASES}) == len(CASES)
    parser = build_parser()
    commands = set()
    for action in parser._subparsers._group_actions:  # type: ignore[union-attr]
        for name, sub in action.choices.items():
            nested = [a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction"]
            commands |= {f"{name} {child}" for a in nested for child in a.choices} if nested else {name}
    covered = {" ".join(a for a in c.argv[:2] if not a.startswith("-")) for c in CASES} | {c.argv[0] for c in CASES if c.argv}
    assert commands <= covered, f"commands without a case: {sorted(commands - covered)}"
    assert COMMAND_MODULES
