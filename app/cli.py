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
import sys
from collections.abc import Sequence

from app.errors import USER_ERRORS

# Modules that each define ``register(subparsers) -> None``; a module adds its
# subcommands and sets ``func`` (a callable taking the parsed namespace and returning
# an exit status) on each of them.
COMMAND_MODULES: tuple[str, ...] = (
    "app.commands_psr",
    "app.commands_perception",
    "app.commands_robot",
    "app.commands_loop",
    "app.commands_sessions",
    "app.commands_console",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every capability's subcommands."""
    parser = argparse.ArgumentParser(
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
    """Run one ``shadowpsr`` command; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = args.func(args)
    except USER_ERRORS as error:
        print(f"shadowpsr {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shadowpsr {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
