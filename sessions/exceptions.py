"""Errors raised by the sessions package; every one derives from :class:`SessionError`."""


class SessionError(Exception):
    """Base class of every error the sessions package raises on bad input."""
