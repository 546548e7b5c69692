"""Real-time scheduling for the thread that runs the interaction loop.

The loop turns each camera frame into a robot command within a frame period (33 ms at
30 fps); its own work takes 3-5 ms. On an ordinary time-sharing scheduler, anything else
busy on the same cores (the experimenter's browser rendering the console, a recording
being compacted) can hold the loop thread off the CPU for tens of milliseconds, and the arm
then answers late. Robot control stacks therefore run their control loop under a real-time
policy (``SCHED_RR`` / ``SCHED_FIFO``, as ros2_control and libfranka ask of their hosts);
this module does the same for the loop thread only, at a modest priority, and falls back to
the normal policy, saying why, where the process is not allowed to (Linux needs
``CAP_SYS_NICE`` or a real-time limit, ``ulimit -r``; other systems have no such call).

A real-time thread that never sleeps could starve the machine; the loop sleeps on the camera
and on its pacer every frame, and Linux keeps 5 % of each second for normal threads
(``/proc/sys/kernel/sched_rt_runtime_us``) in any case.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

DEFAULT_PRIORITY = 10  # SCHED_RR priority (1-99): above every normal thread, below the kernel's own (50)
PRIORITY_CHOICES = ("realtime", "normal")  # how a loop thread may be asked to run: ask for SCHED_RR, or never ask


@dataclass(frozen=True)
class LoopPriority:
    """How the loop thread is scheduled: ``policy`` "SCHED_RR" or "normal"; ``priority`` the
    real-time priority (0 for normal); ``reason`` why a requested real-time policy was not
    given ("" when it was, or when none was asked)."""

    policy: str
    priority: int = 0
    reason: str = ""

    @property
    def realtime(self) -> bool:
        return self.policy != "normal"

    def describe(self) -> str:
        """One line for the console's start-up output and the benchmarks."""
        if self.realtime:
            return f"loop thread: real-time ({self.policy}, priority {self.priority})"
        suffix = f" ({self.reason})" if self.reason else ""
        return f"loop thread: normal priority{suffix}"


def request_realtime_priority(priority: int = DEFAULT_PRIORITY) -> LoopPriority:
    """Put the calling thread under ``SCHED_RR`` at ``priority``; the normal policy, with the
    reason, where that is not permitted or not available. Never raises for a refusal."""
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None or not hasattr(os, "SCHED_RR"):
        return LoopPriority("normal", 0, "this system has no real-time scheduling call")
    try:
        setter(0, os.SCHED_RR, os.sched_param(priority))  # pid 0: the calling thread (Linux)
    except PermissionError:
        return LoopPriority("normal", 0, "real-time scheduling is not permitted: needs CAP_SYS_NICE "
                                         "or a real-time limit, ulimit -r")
    except OSError as error:
        return LoopPriority("normal", 0, f"real-time priority {priority} refused: {error.strerror or error}")
    return current_priority()


def current_priority() -> LoopPriority:
    """How the calling thread is scheduled now, as the system reports it."""
    getter = getattr(os, "sched_getscheduler", None)
    if getter is None:
        return LoopPriority("normal")
    policy = getter(0)
    names = {getattr(os, name): name for name in ("SCHED_RR", "SCHED_FIFO") if hasattr(os, name)}
    if policy not in names:
        return LoopPriority("normal")
    return LoopPriority(names[policy], int(os.sched_getparam(0).sched_priority))
