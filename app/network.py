"""Where a server of ours may listen: checked before anything is started or created.

viser looks for the next free port when the one asked for is taken, and waits for ever when
an address cannot be bound at all; both commands that serve (``console``, ``robot show``)
therefore check the address first (one line, exit 2, nothing created) and refuse a port
that viser replaced (a race with another program).
"""

from __future__ import annotations

import errno
import socket

from app.errors import CommandError


def check_port(port: int) -> int:
    """0 (any free port) or 1-65535."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise CommandError(f"--port {port}: not a port number (1-65535, or 0 for any free port)")
    return port


def check_listen_address(host: str, port: int) -> None:
    """Bind (and release) every address ``host`` resolves to on ``port``: CommandError if the
    host is not an address of this machine, the port is taken, or it needs privileges."""
    check_port(port)
    try:
        addresses = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as error:
        reason = error.strerror if isinstance(error, socket.gaierror) else "not a valid host name"
        raise CommandError(f"--host {host}: cannot be resolved ({reason})") from None
    for family, kind, proto, _, address in addresses:
        with socket.socket(family, kind, proto) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will
            try:
                probe.bind(address)
            except OSError as error:
                if error.errno == errno.EADDRINUSE:
                    raise CommandError(f"--port {port}: already in use on {host} (another program listens there; "
                                       "choose another port, or 0 for any free one)") from None
                if error.errno in (errno.EACCES, errno.EPERM):
                    raise CommandError(f"--port {port}: needs privileges on {host}; use a port above 1023") from None
                raise CommandError(f"--host {host}: cannot listen there ({error.strerror})") from None


def check_bound_port(requested: int, bound: int) -> None:
    """The server got the port asked for (``requested`` 0: any port is right)."""
    if requested and bound != requested:
        raise CommandError(f"--port {requested}: was taken meanwhile (the server found only {bound}); "
                           "nothing was served")
