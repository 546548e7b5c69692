"""Errors raised by the robot package; every one derives from :class:`RobotError`."""


class RobotError(Exception):
    """Base class of every error the robot package raises on bad input."""


class RobotDescriptionError(RobotError):
    """An unknown robot name, or a URDF file that is missing or cannot be parsed."""


class RobotConfigError(RobotError):
    """A bad argument: a joint vector of the wrong shape, an unknown behaviour, a bad rate."""


class LimitError(RobotError):
    """A command would leave the joint position, velocity or acceleration limits."""
