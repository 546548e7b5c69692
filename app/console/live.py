"""The live state of the running session, gathered from the session's events for the panels.

The view subscribes to the session's event stream (sessions.events): the loop thread
writes (cheap: a few attribute assignments per frame); the publisher reads snapshots at
its own rate, so the number of browsers never slows the loop. Its lock is a leaf: taken
for a few assignments, with no other lock taken inside it.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from sessions.events import Event
from sessions.protocol import Transition
from sessions.records import FrameRecord, StepRecord

STRIP_STEPS = 40  # steps in the behaviour strip: 5 s at the paper's ~8 Hz step rate


@dataclass(frozen=True)
class ErrorTally:
    """One-step prediction error so far (paper III-C: error 1 when Pr(o_t) <= 0.5)."""

    steps: int
    psr_errors: int
    naive_steps: int
    naive_errors: int

    @property
    def psr_rate(self) -> float | None:
        return None if self.steps == 0 else self.psr_errors / self.steps

    @property
    def naive_rate(self) -> float | None:
        return None if self.naive_steps == 0 else self.naive_errors / self.naive_steps


class LiveView:
    """Latest frame, the last steps and the error tally of the current phase (thread-safe)."""

    def __init__(self, strip_steps: int = STRIP_STEPS) -> None:
        self._lock = threading.Lock()
        self.frame: FrameRecord | None = None
        self.frame_version = 0
        self.steps: deque[StepRecord] = deque(maxlen=strip_steps)
        self.step_version = 0
        self._tally = ErrorTally(0, 0, 0, 0)
        self.matches = 0  # steps where the robot did what the person did (X_t == Y_t)

    def reset_phase(self, clear_frame: bool = False) -> None:
        """A new phase starts (or the next is waited for): the strip and the tally start again;
        ``clear_frame`` drops the last frame too, so no screen shows the last phase's camera as now."""
        with self._lock:
            self.steps.clear()
            self._tally = ErrorTally(0, 0, 0, 0)
            self.matches = 0
            self.step_version += 1
            if clear_frame:
                self.frame = None
                self.frame_version += 1

    def on_event(self, event: Event) -> None:
        """The console's subscription to the session's events: frames, steps, phase starts and ends."""
        if isinstance(event, FrameRecord):
            self.record(event, None)
        elif isinstance(event, StepRecord):
            self.record(None, event)
        elif isinstance(event, Transition) and event.event == "start_phase":
            self.reset_phase()
        elif isinstance(event, Transition) and event.event == "submit_survey":
            self.reset_phase(clear_frame=True)  # between phases: nothing of the last phase lingers

    def record(self, frame: FrameRecord | None, step: StepRecord | None) -> None:
        """Keep the latest frame (a phase's, or a calibration preview) and add a step."""
        with self._lock:
            if frame is not None:
                self.frame = frame
                self.frame_version += 1
            if step is not None:
                self.steps.append(step)
                self.step_version += 1
                t = self._tally
                naive_error = 0 if step.naive_observation is None else int(step.naive_observation != step.observation)
                self._tally = ErrorTally(
                    steps=t.steps + 1,
                    psr_errors=t.psr_errors + step.prediction_error,
                    naive_steps=t.naive_steps + int(step.naive_observation is not None),
                    naive_errors=t.naive_errors + naive_error,
                )
                self.matches += int(step.robot_behaviour == step.person_behaviour)

    def snapshot(self) -> tuple[FrameRecord | None, int, tuple[StepRecord, ...], int, ErrorTally, int]:
        """(frame, frame_version, steps, step_version, tally, matches), consistent with each other."""
        with self._lock:
            return self.frame, self.frame_version, tuple(self.steps), self.step_version, self._tally, self.matches
