"""The access-token rule: loopback needs no token, any other address does.

A console bound to 127.0.0.1 is reachable only from this machine. Bound to any other
address it is reachable from the network, so a browser must first give the access
token (generated and printed at start, or given with ``--token``) before it receives
anything of the session.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets

from app.errors import CommandError

MAX_TOKEN_ATTEMPTS = 5  # wrong tokens per connection before its token field is locked
MIN_TOKEN_LENGTH = 8


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: treat it as reachable from the network


def resolve_token(host: str, token: str | None) -> str | None:
    """The token browsers must give: ``token`` if given, a new one off loopback, else None."""
    if token is not None:
        token = token.strip()
        if len(token) < MIN_TOKEN_LENGTH:
            raise CommandError(f"--token: use at least {MIN_TOKEN_LENGTH} characters")
        return token
    if is_loopback(host):
        return None
    return secrets.token_urlsafe(12)


def token_matches(expected: str, given: str) -> bool:
    """Constant-time comparison, so the answer time tells nothing about the token."""
    return hmac.compare_digest(expected.encode(), given.strip().encode())
