"""Errors raised by the perception package; every one derives from :class:`PerceptionError`."""


class PerceptionError(Exception):
    """Base class of every error the perception package raises on bad input."""
