"""Errors a user can cause, gathered so the command line can print them as one line."""

from __future__ import annotations


class CommandError(Exception):
    """A bad command-line argument or file that no package-specific error describes."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from perception.exceptions import PerceptionError
    from psr.exceptions import PSRError
    from robot.exceptions import RobotError
    from sessions.exceptions import SessionError

    return (CommandError, PSRError, PerceptionError, RobotError, SessionError)


USER_ERRORS: tuple[type[BaseException], ...] = _user_errors()
