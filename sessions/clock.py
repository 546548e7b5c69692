"""The session's one clock, and the one real-time pacing rule.

:class:`SessionClock` is simulated time: camera frames run / camera rate. The interaction
loop advances it one frame per tick; every record, protocol transition, survey and alert
of a session is stamped with it, and the console shows it. A headless run at full speed
and a real-time run therefore give identical records; real time only decides *when* the
next tick is run, which is :class:`Pacer`'s job (used by the loop, the session and the
console's loop thread alike).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from sessions.exceptions import SessionError

SPEEDS: tuple[str, ...] = ("max", "realtime")
"""How fast a headless run goes: as fast as the CPU allows, or paced to the camera rate."""


class SessionClock:
    """Frames run in the session and in the current phase, read as seconds."""

    def __init__(self, frame_rate_hz: float) -> None:
        if not frame_rate_hz > 0:
            raise SessionError(f"frame_rate_hz must be positive, got {frame_rate_hz}")
        self.frame_rate_hz = float(frame_rate_hz)
        self.frames = 0  # camera frames since the session started
        self.phase_frames = 0  # camera frames run in the current phase (paused time never ticks)

    @property
    def now_s(self) -> float:
        """[s] session time: the end of the last frame run."""
        return self.frames / self.frame_rate_hz

    @property
    def phase_elapsed_s(self) -> float:
        """[s] time run in the current phase."""
        return self.phase_frames / self.frame_rate_hz

    @property
    def frame_period_s(self) -> float:
        return 1.0 / self.frame_rate_hz

    def advance_frame(self) -> None:
        self.frames += 1
        self.phase_frames += 1

    def start_phase(self) -> None:
        self.phase_frames = 0

    def resume_at(self, time_s: float) -> None:
        """Go on from session time ``time_s`` [s] (a resumed session: its times keep increasing)."""
        self.frames = max(self.frames, int(round(float(time_s) * self.frame_rate_hz)))


def check_speed(speed: str) -> str:
    if speed not in SPEEDS:
        raise SessionError(f"speed must be 'max' or 'realtime', got {speed!r}")
    return speed


class Pacer:
    """Runs something every ``period_s`` of wall time: call :meth:`wait` after each run.

    The schedule is absolute (no drift from the time each run takes). A run that falls more
    than ``max_lag_periods`` behind (a busy machine) restarts the schedule from now instead
    of rushing to catch up. ``sleep`` is what waits (``threading.Event.wait`` lets a stop
    request cut the wait short).
    """

    def __init__(self, period_s: float, sleep: Callable[[float], object] = time.sleep,
                 max_lag_periods: float = 5.0) -> None:
        if not period_s > 0:
            raise SessionError(f"pacing period must be positive, got {period_s}")
        self.period_s = float(period_s)
        self.max_lag_s = float(max_lag_periods) * self.period_s
        self._sleep = sleep
        self._due = time.monotonic()

    def wait(self) -> None:
        self._due += self.period_s
        delay = self._due - time.monotonic()
        if delay < -self.max_lag_s:
            self._due = time.monotonic()
        elif delay > 0:
            self._sleep(delay)
