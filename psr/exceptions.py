"""Errors raised by the PSR package; every one derives from :class:`PSRError`."""


class PSRError(Exception):
    """Base class of every error the PSR package raises on bad input."""
