"""The access-token rule: a console bound to exactly loopback needs no token, any other does.

Token-free means bound to exactly ``127.0.0.1``, ``::1`` or ``localhost`` (when that name
resolves to those two only). Every other address gets a token (generated and printed at
start, or given with ``--token``), including the rest of 127.0.0.0/8: those are reachable
only from this machine too, but they are what container runtimes, port forwarders and
other users' tools bind and reach, so the rule stays one that can be read off the command
line. A browser must give the token before it receives anything of the session.

Wrong tokens are counted per client address, not per connection (a reconnect does not start
the count again): after ``MAX_TOKEN_ATTEMPTS`` wrong tokens an address is refused for
``LOCKOUT_S``; every wrong token and every lockout is logged with the address.
"""

from __future__ import annotations

import hmac
import logging
import secrets
import socket
import threading
import time
from collections.abc import Callable

from app.errors import CommandError

log = logging.getLogger(__name__)

MAX_TOKEN_ATTEMPTS = 5  # wrong tokens per client address before it is locked out
LOCKOUT_S = 300.0  # [s] how long a locked-out address is refused
MIN_TOKEN_LENGTH = 8
LOOPBACK_ADDRESSES = frozenset({"127.0.0.1", "::1"})


def is_loopback_only(host: str) -> bool:
    """True for exactly 127.0.0.1, ::1, and 'localhost' when it resolves to nothing else."""
    if host in LOOPBACK_ADDRESSES:
        return True
    if host != "localhost":
        return False
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except OSError:
        return False
    return bool(addresses) and addresses <= LOOPBACK_ADDRESSES


def resolve_token(host: str, token: str | None) -> str | None:
    """The token browsers must give: ``token`` if given, a new one off loopback, else None."""
    if token is not None:
        token = token.strip()
        if len(token) < MIN_TOKEN_LENGTH:
            raise CommandError(f"--token: use at least {MIN_TOKEN_LENGTH} characters")
        return token
    if is_loopback_only(host):
        return None
    return secrets.token_urlsafe(12)


def token_matches(expected: str, given: str) -> bool:
    """Constant-time comparison, so the answer time tells nothing about the token."""
    return hmac.compare_digest(expected.encode(), given.strip().encode())


class TokenGate:
    """Checks tokens and counts wrong ones per client address (thread-safe; its lock is a leaf)."""

    def __init__(self, token: str, max_attempts: int = MAX_TOKEN_ATTEMPTS, lockout_s: float = LOCKOUT_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.token = token
        self.max_attempts = int(max_attempts)
        self.lockout_s = float(lockout_s)
        self._clock = clock
        self._failures: dict[str, list[float]] = {}  # address -> times of its recent wrong tokens
        self._lock = threading.Lock()

    def _recent(self, address: str, now: float) -> list[float]:
        recent = [t for t in self._failures.get(address, []) if now - t < self.lockout_s]
        self._failures[address] = recent
        return recent

    def locked(self, address: str) -> bool:
        with self._lock:
            return len(self._recent(address, self._clock())) >= self.max_attempts

    def attempts_left(self, address: str) -> int:
        with self._lock:
            return max(0, self.max_attempts - len(self._recent(address, self._clock())))

    def check(self, address: str, given: str) -> bool:
        """True if ``given`` is the token and ``address`` is not locked out; counts and logs a wrong one."""
        with self._lock:
            now = self._clock()
            recent = self._recent(address, now)
            if len(recent) >= self.max_attempts:
                log.warning("access token from %s refused: locked out after %d wrong tokens", address, len(recent))
                return False
            if token_matches(self.token, given):
                return True
            recent.append(now)
            if len(recent) >= self.max_attempts:
                log.warning("wrong access token from %s (%d of %d): locked out for %.0f s", address, len(recent),
                            self.max_attempts, self.lockout_s)
            else:
                log.warning("wrong access token from %s (%d of %d)", address, len(recent), self.max_attempts)
            return False
