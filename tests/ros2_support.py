"""Shared by the ROS 2 tests: skip (or fail in CI) without the extra, one domain and fresh names per run."""

from __future__ import annotations

import itertools
import os
import random
import time
from collections.abc import Callable

import pytest

ROS_MODULES = ("rclpy", "sensor_msgs.msg", "std_msgs.msg", "trajectory_msgs.msg")


def require_ros() -> None:
    """Skip the calling module when the [ros] extra is missing; fail instead when SHADOWPSR_REQUIRE_ROS=1."""
    try:
        for name in ROS_MODULES:
            __import__(name)
    except ImportError as error:
        reason = f"the ROS 2 extra is not installed ({error}); pip install -e '.[ros]' runs these tests"
        if os.environ.get("SHADOWPSR_REQUIRE_ROS") == "1":
            pytest.fail(reason, pytrace=False)
        pytest.skip(reason, allow_module_level=True)


# One DDS domain for this test process, away from the default 0 and from other runs on the
# machine (topics carry the process id as well).
DOMAIN_ID = random.Random(os.getpid() ^ time.time_ns()).randrange(11, 200)
_names = itertools.count()


def unique_namespace(stem: str = "t") -> str:
    """A namespace no other test (or test process) uses: /<stem><pid>_<n>."""
    return f"/{stem}{os.getpid()}_{next(_names)}"


def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0, what: str = "condition") -> None:
    """Poll ``condition`` every 10 ms; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)
