"""The closed interaction loop of the paper, one camera frame at a time (III-B, IV-A).

Every frame: the person (a simulated participant's gesture, or a real person in front of a
real camera) is sensed -> a frame label; the robot rig advances one frame. Every
frame_rate / step_rate frames a step ends:

    Y_t = majority of the step's frame labels           (sessions.coding.person_behaviour)
    (A_t, O_t) = coding of (X_t, Y_{t-1}, Y_t)          (III-B)
    controller.observe(O_t); decision = controller.act() -> A_{t+1}
    X_{t+1} = robot_behaviour_for(A_{t+1}, Y_t)         (0: copy Y_t; 1: something else)
    rig.set_behaviour(X_{t+1}); the participant watches the measured robot behaviour.

The loop advances the session's one clock (sessions.clock.SessionClock: frames / frame
rate), so a headless run at full speed makes exactly the same records as a real-time run;
``speed="realtime"`` only sleeps (sessions.clock.Pacer). The loop hands its records to its
caller (``tick`` returns them); a :class:`sessions.session.Session` publishes them on its
event stream.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from perception.calibration import Calibration
from psr.controller import Algorithm1Controller, Decision
from psr.sequences import format_test
from robot.model import RobotModel
from sessions.clock import Pacer, SessionClock, check_speed
from sessions.coding import code_step, person_behaviour, robot_behaviour_for
from sessions.exceptions import SessionError
from sessions.protocol import SurveyAnswers
from sessions.records import FrameRecord, StepRecord
from sessions.rig import RobotRig
from sessions.sensing import PersonSensor, PixelSensor


class LoopStopped(SessionError):
    """The loop was emergency-stopped; build a new one to continue."""


class SimulatedPerson(Protocol):
    """A simulated person the loop can drive: what she shows now, and her reaction each step
    (sessions.participants.IntentParticipant). A real person has none: the camera shows her."""

    @property
    def behaviour(self) -> str: ...

    def step(self, measured_robot_behaviour: str | None) -> str: ...

    def set_phase(self, name: str) -> None: ...

    def survey(self) -> SurveyAnswers:
        """Her own answers to the IV-B survey for the phase just run (marked simulated)."""
        ...


ControllerFactory = Callable[[], Algorithm1Controller]
"""Makes a fresh Algorithm 1 controller: one per phase ("each phase starts with the same
initial conditions", IV-B)."""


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


class InteractionLoop:
    """The closed loop; see the module docstring.

    ``person`` is the simulated participant (None for a real person: the sensor then reads
    a real camera); ``controller_factory`` makes the phase's controller, a fresh one at
    every ``set_phase``. The parts are read-only from outside: what a user interface may
    do with them is an operation of :class:`sessions.session.Session`.
    """

    def __init__(
        self,
        config: LoopConfig,
        person: SimulatedPerson | None,
        controller_factory: ControllerFactory,
        sensor: PersonSensor,
        rig: RobotRig,
    ) -> None:
        self._config = config
        self._person = person
        self._controller_factory = controller_factory
        self._controller = controller_factory()
        self._sensor = sensor
        self._rig = rig
        self._clock = SessionClock(config.frame_rate_hz)
        self._rng = np.random.default_rng([int(config.seed), 5])
        self._stopped = False
        self._phase = config.phase
        self._start_phase()

    # -- read-only parts ------------------------------------------------------------------
    @property
    def config(self) -> LoopConfig:
        return self._config

    @property
    def clock(self) -> SessionClock:
        """The session's one clock, advanced here one camera frame per tick."""
        return self._clock

    @property
    def person(self) -> SimulatedPerson | None:
        return self._person

    @property
    def simulated_participant(self) -> bool:
        return self._person is not None

    @property
    def controller(self) -> Algorithm1Controller:
        """The current phase's controller (its learner is the PSR)."""
        return self._controller

    @property
    def sensor(self) -> PersonSensor:
        return self._sensor

    @property
    def rig(self) -> RobotRig:
        return self._rig

    @property
    def robot_model(self) -> RobotModel | None:
        return self._rig.robot_model

    @property
    def pixel_sensor(self) -> PixelSensor | None:
        """The camera and pipeline, when the loop sees pixels (None at the behaviour level)."""
        return self._sensor if isinstance(self._sensor, PixelSensor) else None

    @property
    def calibration(self) -> Calibration | None:
        pixels = self.pixel_sensor
        return None if pixels is None else pixels.calibration

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def step_index(self) -> int:
        """Steps done in the current phase."""
        return self._step_index

    @property
    def frame_index(self) -> int:
        """Camera frames since the start."""
        return self._clock.frames

    @property
    def time_s(self) -> float:
        """[s] the session clock: frames so far / frame rate."""
        return self._clock.now_s

    @property
    def stopped(self) -> bool:
        return self._stopped

    # -- operations -------------------------------------------------------------------------
    def set_phase(self, name: str) -> None:
        """Start a new phase: steps count from 0, the coding history restarts, a fresh
        controller, and the participant is told (its intent)."""
        if not name:
            raise SessionError("phase name must not be empty")
        self._phase = name
        self._controller = self._controller_factory()
        if self._person is not None:
            self._person.set_phase(name)
        self._clock.start_phase()
        self._start_phase()

    def emergency_stop(self) -> None:
        """Stop the arm at once (safe from any thread); the loop refuses further ticks."""
        self._rig.emergency_stop()
        self._stopped = True

    def tick(self) -> tuple[FrameRecord, StepRecord | None]:
        """Advance one camera frame; the StepRecord when this frame ended a step."""
        if self._stopped:
            raise LoopStopped("the loop was emergency-stopped")
        cfg = self._config
        truth = self._person.behaviour if self._person is not None else None
        sensed = self._sensor.sense(truth)
        time_s = self._clock.now_s
        q_commanded, q_measured = self._rig.advance(1.0 / cfg.frame_rate_hz, time_s)
        self._labels.append(sensed.label)
        frame = FrameRecord(
            frame_index=self._clock.frames,
            time_s=time_s,
            step=self._step_index,
            image=sensed.image if cfg.keep_images else None,
            perception=sensed.perception,
            truth_label=sensed.truth,
            robot_q_commanded=q_commanded,
            robot_q_measured=q_measured,
        )
        self._clock.advance_frame()
        step = None
        # step k ends at the first frame where floor(frames * step_rate / frame_rate) > k
        if int(self._clock.phase_frames * cfg.step_rate_hz / cfg.frame_rate_hz + 1e-9) > self._step_index:
            step = self._end_step()
        return frame, step

    def run_steps(self, n: int, speed: str = "max") -> list[StepRecord]:
        """Run until ``n`` more steps are done; "realtime" paces frames to the camera rate
        (use "max" with a live camera: its ``read`` already waits for each frame). Returns
        early, with the steps so far, when ``emergency_stop`` is called (e.g. from another thread)."""
        check_speed(speed)
        if self._stopped:
            raise LoopStopped("the loop was emergency-stopped")
        steps: list[StepRecord] = []
        pacer = Pacer(self._clock.frame_period_s) if speed == "realtime" else None
        while len(steps) < n and not self._stopped:
            _, step = self.tick()
            if step is not None:
                steps.append(step)
            if pacer is not None:
                pacer.wait()
        return steps

    # -- one step -------------------------------------------------------------------------
    def _start_phase(self) -> None:
        self._step_index = 0
        self._labels: list[str | None] = []
        self._y_prev: str | None = None
        self._o_prev: int | None = None
        self._x_t = "None"
        self._decide()

    def _decide(self) -> None:
        """Ask the controller for A_{t+1}, turn it into X_{t+1} and command the rig."""
        decision = self._controller.act()
        self._decision: Decision = decision
        self._predicted = decision.predicted_observation or tuple(
            float(p) for p in self._controller.learner.predict(int(decision.action)))  # a controller that gave none
        self._x_t = robot_behaviour_for(int(decision.action), self._y_prev, self._rng, current=self._x_t)
        self._rig.set_behaviour(self._x_t)

    def _end_step(self) -> StepRecord:
        labels = tuple(self._labels)
        self._labels = []
        y_t = person_behaviour(labels, previous=self._y_prev)
        x_t, decision = self._x_t, self._decision
        a_t, o_t = code_step(x_t, self._y_prev, y_t)
        if a_t != int(decision.action):
            raise AssertionError(f"coding gave A_t={a_t} but the controller chose {decision.action}")
        self._controller.observe(o_t)
        measured = self._rig.measured_behaviour()
        record = StepRecord(
            step=self._step_index,
            time_s=self._clock.now_s,
            phase=self._phase,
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
            core_test_predictions=dict(self._controller.core_test_predictions()),
            frame_labels=labels,
            simulated_participant=self.simulated_participant,
            test=format_test(tuple(decision.test)),
        )
        if self._person is not None:
            self._person.step(measured)
        self._y_prev, self._o_prev = y_t, o_t
        self._step_index += 1
        self._decide()
        return record
