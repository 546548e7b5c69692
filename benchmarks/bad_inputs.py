"""Every bad input of tests/bad_inputs/cases.py as a user meets it: ``python -m app.cli ...`` in
its own process, 60 s at most each, judged by tests/bad_inputs/harness.py (exit 2, one line on
stderr, no traceback, nothing written or changed, no hang). Prints each case that is not
handled, with why, and the count handled per area and in all.

    python benchmarks/bad_inputs.py [--area study|psr|perception] [--match TEXT] [--jobs 2]

The workspace (a data folder with one session and good inputs of every kind) is built once in
a temporary folder; the default data folder and HOME point into it, so nothing outside is
touched.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's shadowpsr and the case list

from bad_inputs.cases import CASES, Case  # noqa: E402
from bad_inputs.harness import Outcome, Workspace, build_workspace, busy_port, copy_workspace, expand, live_session  # noqa: E402
from bad_inputs.harness import run_in_subprocess  # noqa: E402


def run_case(case: Case, prepared: Workspace, folder: Path, port: int) -> Outcome:
    workspace = copy_workspace(prepared, folder, port)
    try:
        with live_session(workspace):
            return run_in_subprocess(expand(case.argv, workspace), workspace, case.stdin)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--area", choices=("study", "psr", "perception"))
    parser.add_argument("--match", default="", help="only cases whose name contains this")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    args = parser.parse_args()
    cases = [c for c in CASES if (args.area is None or c.area == args.area) and args.match in c.name]
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="shadowpsr-bad-inputs-") as folder:
        prepared = build_workspace(Path(folder) / "prepared")
        with busy_port() as port, ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [pool.submit(run_case, case, prepared, Path(folder) / f"case-{i}", port) for i, case in enumerate(cases)]
            outcomes = [future.result() for future in futures]
    handled, total = Counter[str](), Counter[str]()
    for case, outcome in zip(cases, outcomes):
        total[case.area] += 1
        problems = outcome.problems()
        if problems:
            first = outcome.stderr_lines[-1][:140] if outcome.stderr_lines else ""
            print(f"NOT HANDLED [{case.area}] {case.name}: {'; '.join(problems)} | {first}", flush=True)
        else:
            handled[case.area] += 1
    slowest = max(outcomes, key=lambda o: o.seconds).seconds if outcomes else 0.0
    for area in sorted(total):
        print(f"{area:11} {handled[area]:4d} of {total[area]:4d} handled")
    print(f"all         {sum(handled.values()):4d} of {sum(total.values()):4d} handled "
          f"({time.monotonic() - started:.0f} s; slowest case {slowest:.1f} s)")


if __name__ == "__main__":
    main()
