"""The loop thread's real-time scheduling (sessions.realtime) and the console's use of it."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController
from app.console.server import ConsoleServer
from sessions.realtime import LoopPriority, current_priority, request_realtime_priority

linux_only = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no real-time scheduling call here")


def in_a_thread(function):
    """Run ``function`` in a fresh thread (scheduling is per thread) and return its result."""
    result: list[object] = []
    thread = threading.Thread(target=lambda: result.append(function()))
    thread.start()
    thread.join()
    return result[0]


def system_policy() -> str:
    policy = os.sched_getscheduler(0)
    return {os.SCHED_RR: "SCHED_RR", os.SCHED_FIFO: "SCHED_FIFO"}.get(policy, "normal")


@linux_only
def test_the_request_reports_what_the_system_gave() -> None:
    def request() -> tuple[LoopPriority, str, int]:
        granted = request_realtime_priority(7)
        return granted, system_policy(), os.sched_getparam(0).sched_priority

    granted, policy, priority = in_a_thread(request)
    assert granted.policy == policy
    if granted.realtime:  # permitted here (CAP_SYS_NICE or ulimit -r)
        assert (policy, priority, granted.priority) == ("SCHED_RR", 7, 7)
        assert granted.describe() == "loop thread: real-time (SCHED_RR, priority 7)"
    else:
        assert "not permitted" in granted.reason
    assert current_priority() == LoopPriority("normal")  # only the requesting thread changed


@linux_only
def test_a_refused_priority_leaves_the_thread_normal_and_says_why() -> None:
    def request() -> tuple[LoopPriority, str]:
        return request_realtime_priority(1000), system_policy()  # outside 1-99

    granted, policy = in_a_thread(request)
    assert (granted.policy, policy) == ("normal", "normal")
    assert granted.reason and granted.reason in granted.describe()


def test_the_console_option_is_validated() -> None:
    with pytest.raises(ValueError, match="loop_priority"):
        ConsoleConfig(loop_priority="fast")


@linux_only
@pytest.mark.parametrize("wanted", ["realtime", "normal"])
def test_the_console_loop_thread_runs_as_configured(tmp_path: Path, wanted: str) -> None:
    console = ConsoleServer(ConsoleConfig(port=0, loop_priority=wanted), ConsoleController(tmp_path / "data"))
    console.start()
    try:
        reported = console.loop_priority
        assert reported is not None
        thread_policy = os.sched_getscheduler(console._loop_thread.native_id)
        assert (thread_policy == os.SCHED_RR) == reported.realtime
        if wanted == "normal":
            assert not reported.realtime
    finally:
        console.stop()
