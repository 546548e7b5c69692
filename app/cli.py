"""The ``shadowpsr`` command line: one entry point, one subcommand per capability.

Each capability registers its own subcommands from a module of ``app`` (see
``COMMAND_MODULES``). Every error that a user can cause is raised as a subclass of
one of the packages' base exceptions (or :class:`app.errors.CommandError`) and is
printed here as one line with exit status 2; nothing else is caught, so a bug still
shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from typing import NoReturn

# One BLAS thread unless the user asks for more: the study's matrices are small (at most a few
# hundred rows), where BLAS threads cost more than they give (the linear dimension of one
# simulated pair: 0.4 s of CPU with one thread, 10 s with a thread per core on a busy machine).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from app.errors import USER_ERRORS, Terminated, quiet_native_logs, raise_terminated  # noqa: E402

# Modules that each define ``register(subparsers) -> None``; a module adds its
# subcommands and sets ``func`` (a callable taking the parsed namespace and returning
# an exit status) on each of them.
COMMAND_MODULES: tuple[str, ...] = (
    "app.commands_psr",
    "app.commands_perception",
    "app.commands_robot",
    "app.commands_loop",
    "app.commands_sessions",
    "app.commands_study_data",
    "app.commands_console",
)


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors as one line (which argument, what is wrong, where the help
    is), exit status 2, like every other bad input; ``--help`` is unchanged. Subcommands'
    parsers are of the same class."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every capability's subcommands."""
    parser = OneLineParser(
        prog="shadowpsr",
        description="Human-robot shadow puppetry with an online predictive state representation.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for module_name in COMMAND_MODULES:
        module = importlib.import_module(module_name)
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``shadowpsr`` command; returns the process exit status.

    SIGTERM ends a command like Ctrl-C does (its files are finished or removed; exit 143).
    Python warnings raised by a command that then fails on bad input are dropped: the one
    error line says what is wrong; a command that succeeds shows them as usual."""
    quiet_native_logs()
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        if getattr(args, "serves", False):  # a server runs until stopped: its warnings show as they come
            status = _run(args, [])
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("default")
                status = _run(args, caught)
            for warning in caught:
                warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if argv is None:  # the program itself (not a caller in the same process)
        _exit_now_if_stuck(status)
    return status




def _run(args: argparse.Namespace, caught: list[warnings.WarningMessage]) -> int:
    """The command, its user errors as one line (warnings it raised meanwhile dropped)."""
    try:
        status = args.func(args)
    except USER_ERRORS as error:
        message = " ".join(str(error).split()) or type(error).__name__
        print(f"shadowpsr {args.command}: error: {message}", file=sys.stderr)
        caught.clear()
        return 2
    except Terminated:
        print(f"shadowpsr {args.command}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"shadowpsr {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


def _exit_now_if_stuck(status: int) -> None:
    """A recording whose file writer died on a full disk keeps the Rerun SDK waiting at interpreter
    exit; the command's files are all closed by now, so the process leaves at once."""
    recording = sys.modules.get("sessions.recording")
    if recording is not None and recording.needs_hard_exit():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
