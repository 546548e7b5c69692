"""Errors raised by the perception package; every one derives from :class:`PerceptionError`."""


class PerceptionError(Exception):
    """Base class of every error the perception package raises on bad input."""


class SourceError(PerceptionError):
    """A frame source that cannot be opened or stopped delivering; the message names it."""


class CalibrationError(PerceptionError):
    """A calibration that cannot be fitted, or a calibration file that is not valid."""


class TimelineError(PerceptionError):
    """A gesture timeline (or segments file) with a bad row; the message names file and line."""
