"""Errors a user can cause, gathered so the command line can print them as one line."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


class CommandError(Exception):
    """A bad command-line argument or file that no package-specific error describes."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from perception.exceptions import PerceptionError
    from psr.exceptions import PSRError
    from robot.exceptions import RobotError
    from sessions.exceptions import SessionError

    return (CommandError, PSRError, PerceptionError, RobotError, SessionError)


USER_ERRORS: tuple[type[BaseException], ...] = _user_errors()


RUST_LOG_DEFAULT = "off"
"""The Rerun SDK's own log lines (a failed file write, for instance) are kept off stderr: the
command reports what went wrong in its one line. ``RUST_LOG`` set by the user wins."""
_set_rust_log = False


def quiet_native_logs() -> None:
    """Call before the Rerun SDK is imported (app.cli.main does)."""
    global _set_rust_log
    import os

    if "RUST_LOG" not in os.environ:
        os.environ["RUST_LOG"] = RUST_LOG_DEFAULT
        _set_rust_log = True


def viewer_environment() -> dict[str, str]:
    """The environment for a program the user watches (the Rerun viewer): its own log lines on."""
    import os

    env = dict(os.environ)
    if _set_rust_log:
        env.pop("RUST_LOG", None)
    return env


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that every ``finally`` runs (files closed,
    temporary files removed, a session kept and marked)."""


def raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


class NativeOutput:
    """What native code wrote to stderr (file descriptor 2) inside :func:`native_stderr_captured`."""

    def __init__(self) -> None:
        self.text = ""

    def first_error(self) -> str | None:
        """The first "Error:" line (urdfdom's style), without the prefix."""
        for line in self.text.splitlines():
            if line.strip().startswith("Error:"):
                return line.strip()[len("Error:"):].strip()
        return None


@contextlib.contextmanager
def native_stderr_captured(replay_on_success: bool = True) -> Iterator[NativeOutput]:
    """Hold back what C/C++ libraries (urdfdom inside Pinocchio) print to stderr while the block
    runs: dropped if the block raises (the caller's one error line says what is wrong, and may
    quote :meth:`NativeOutput.first_error`), written out afterwards otherwise."""
    import os
    import sys
    import tempfile

    output = NativeOutput()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        failed = True
        try:
            yield output
            failed = False
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            output.text = sink.read().decode(errors="replace")
            if not failed and replay_on_success and output.text:
                sys.stderr.write(output.text)
                sys.stderr.flush()
