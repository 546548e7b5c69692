"""The closed interaction loop of the paper, one camera frame at a time (III-B, IV-A).

Every frame: the person (a simulated participant's gesture, or a real person in front of a
real camera) is sensed -> a frame label; the robot rig advances one frame. Every
frame_rate / step_rate frames a step ends:

    Y_t = majority of the step's frame labels           (sessions.coding.person_behaviour)
    (A_t, O_t) = coding of (X_t, Y_{t-1}, Y_t)          (III-B)
    controller.observe(O_t); decision = controller.act() -> A_{t+1}
    X_{t+1} = robot_behaviour_for(A_{t+1}, Y_t)         (0: copy Y_t; 1: something else)
    rig.set_behaviour(X_{t+1}); the participant watches the measured robot behaviour.

The loop keeps a simulated clock (frame_index / frame_rate), so a headless run at full
speed makes exactly the same records as a real-time run; ``speed="realtime"`` only sleeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from psr.tests import format_test
from sessions.coding import code_step, person_behaviour, robot_behaviour_for
from sessions.exceptions import SessionError
from sessions.records import FrameRecord, StepRecord
from sessions.rig import RobotRig
from sessions.sensing import PersonSensor


class LoopStopped(SessionError):
    """The loop was emergency-stopped; build a new one to continue."""


class Participant(Protocol):
    """A simulated person the loop can drive: what she shows now, and her reaction each step."""

    simulated: bool
    behaviour: str

    def step(self, measured_robot_behaviour: str | None) -> str: ...


@dataclass(frozen=True)
class LoopConfig:
    """Rates and switches of the loop; validated on construction."""

    step_rate_hz: float = 8.0  # the paper's human-human rate: ~1000 pairs in ~2 min
    frame_rate_hz: float = 30.0  # camera rate
    seed: int = 0  # the robot's choice among "other" behaviours (action 1)
    phase: str = "pilot"  # the first phase's name
    keep_images: bool = True  # False: FrameRecord.image is None (no video kept)

    def __post_init__(self) -> None:
        if not 0 < self.step_rate_hz <= self.frame_rate_hz:
            raise SessionError(f"step_rate_hz must be in (0, frame_rate_hz={self.frame_rate_hz}], got {self.step_rate_hz}")
        if not 0 < self.frame_rate_hz <= 1000:
            raise SessionError(f"frame_rate_hz must be in (0, 1000], got {self.frame_rate_hz}")
        if not self.phase:
            raise SessionError("phase name must not be empty")


Listener = Callable[[FrameRecord | StepRecord], None]


class InteractionLoop:
    """The closed loop; see the module docstring.

    ``controller`` is a psr Algorithm1Controller, or a zero-argument callable returning a
    fresh one; with a callable every ``set_phase`` starts from the same initial conditions
    (IV-B: "each phase starts with the same initial conditions"). ``participant`` is None for
    a real person (the sensor then reads a real camera).
    """

    def __init__(
        self,
        config: LoopConfig,
        participant: Participant | None,
        controller: Any,
        sensor: PersonSensor,
        rig: RobotRig,
    ) -> None:
        self.config = config
        self.participant = participant
        if callable(controller) and (isinstance(controller, type) or not hasattr(controller, "act")):
            self._controller_factory: Callable[[], Any] | None = controller
            self.controller = controller()
        else:
            self._controller_factory = None
            self.controller = controller
        self.sensor = sensor
        self.rig = rig
        self.components: dict[str, Any] = {}  # parts a builder wants reachable (camera, calibration, ...)
        self._rng = np.random.default_rng([int(config.seed), 5])
        self._listeners: list[Listener] = []
        self.frame_index = 0
        self.stopped = False
        self.phase = config.phase
        self._start_phase()

    # -- public API ---------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """[s] the session clock: frames so far / frame rate."""
        return self.frame_index / self.config.frame_rate_hz

    @property
    def simulated_participant(self) -> bool:
        return bool(getattr(self.participant, "simulated", False))

    def add_listener(self, fn: Listener) -> None:
        """``fn`` receives every FrameRecord and every StepRecord, in order."""
        self._listeners.append(fn)

    def set_phase(self, name: str) -> None:
        """Start a new phase: steps count from 0, the coding history restarts, a fresh
        controller when built from a factory, and the participant is told (its intent)."""
        if not name:
            raise SessionError("phase name must not be empty")
        self.phase = name
        if self._controller_factory is not None:
            self.controller = self._controller_factory()
        if self.participant is not None and hasattr(self.participant, "set_phase"):
            self.participant.set_phase(name)
        self._start_phase()

    def emergency_stop(self) -> None:
        """Stop the arm at once; the loop refuses further ticks."""
        self.rig.emergency_stop()
        self.stopped = True

    def tick(self) -> tuple[FrameRecord, StepRecord | None]:
        """Advance one camera frame; the StepRecord when this frame ended a step."""
        if self.stopped:
            raise LoopStopped("the loop was emergency-stopped")
        cfg = self.config
        truth = self.participant.behaviour if self.participant is not None else None
        sensed = self.sensor.sense(truth)
        time_s = self.time_s
        q_commanded, q_measured = self.rig.advance(1.0 / cfg.frame_rate_hz, time_s)
        self._labels.append(sensed.label)
        frame = FrameRecord(
            frame_index=self.frame_index,
            time_s=time_s,
            step=self.step_index,
            image=sensed.image if cfg.keep_images else None,
            perception=sensed.perception,
            truth_label=sensed.truth,
            robot_q_commanded=q_commanded,
            robot_q_measured=q_measured,
        )
        self.frame_index += 1
        self._phase_frames += 1
        for fn in self._listeners:
            fn(frame)
        step = None
        # step k ends at the first frame where floor(frames * step_rate / frame_rate) > k
        if int(self._phase_frames * cfg.step_rate_hz / cfg.frame_rate_hz + 1e-9) > self.step_index:
            step = self._end_step()
            for fn in self._listeners:
                fn(step)
        return frame, step

    def run_steps(self, n: int, speed: str = "max") -> list[StepRecord]:
        """Run until ``n`` more steps are done; "realtime" paces frames to the camera rate
        (use "max" with a live camera: its ``read`` already waits for each frame). Returns
        early, with the steps so far, when ``emergency_stop`` is called (e.g. from another thread)."""
        if speed not in ("max", "realtime"):
            raise SessionError(f"speed must be 'max' or 'realtime', got {speed!r}")
        if self.stopped:
            raise LoopStopped("the loop was emergency-stopped")
        steps: list[StepRecord] = []
        start_wall, start_frame = time.monotonic(), self.frame_index
        while len(steps) < n and not self.stopped:
            _, step = self.tick()
            if step is not None:
                steps.append(step)
            if speed == "realtime":
                due = start_wall + (self.frame_index - start_frame) / self.config.frame_rate_hz
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        return steps

    # -- one step -------------------------------------------------------------------------
    def _start_phase(self) -> None:
        self.step_index = 0
        self._phase_frames = 0
        self._labels: list[str | None] = []
        self._y_prev: str | None = None
        self._o_prev: int | None = None
        self._x_t = "None"
        self._decide()

    def _decide(self) -> None:
        """Ask the controller for A_{t+1}, turn it into X_{t+1} and command the rig."""
        decision = self.controller.act()
        self._decision = decision
        self._predicted = tuple(float(p) for p in self.controller.learner.predict(int(decision.action)))
        self._x_t = robot_behaviour_for(int(decision.action), self._y_prev, self._rng, current=self._x_t)
        self.rig.set_behaviour(self._x_t)

    def _end_step(self) -> StepRecord:
        labels = tuple(self._labels)
        self._labels = []
        y_t = person_behaviour(labels, previous=self._y_prev)
        x_t, decision = self._x_t, self._decision
        a_t, o_t = code_step(x_t, self._y_prev, y_t)
        if a_t != int(decision.action):
            raise AssertionError(f"coding gave A_t={a_t} but the controller chose {decision.action}")
        self.controller.observe(o_t)
        measured = self.rig.measured_behaviour()
        record = StepRecord(
            step=self.step_index,
            time_s=self.time_s,
            phase=self.phase,
            robot_behaviour=x_t,
            person_behaviour=y_t,
            measured_robot_behaviour=measured,
            action=a_t,
            observation=o_t,
            origin=str(decision.origin),
            stage=str(decision.stage),
            exploration_probability=float(decision.exploration_probability),
            predicted_observation=self._predicted,
            naive_observation=self._o_prev,
            core_test_predictions=dict(self.controller.core_test_predictions()),
            frame_labels=labels,
            simulated_participant=self.simulated_participant,
            test=format_test(tuple(getattr(decision, "test", ()) or ())),
        )
        if self.participant is not None:
            self.participant.step(measured)
        self._y_prev, self._o_prev = y_t, o_t
        self.step_index += 1
        self._decide()
        return record
