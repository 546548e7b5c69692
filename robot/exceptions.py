"""Errors raised by the robot package; every one derives from :class:`RobotError`."""


class RobotError(Exception):
    """Base class of every error the robot package raises on bad input."""
