"""What the console needs from a session: the ``ConsoleBackend`` interface.

The controller forwards every accepted change to a backend, and the loop thread calls
``tick()`` once per camera frame while a phase runs. ``app.console.session_backend``
implements it over ``sessions.session.Session`` (the embedded default or real hardware).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sessions.records import FrameRecord, StepRecord


class ConsoleState(enum.Enum):
    """Where the session is in the protocol (paper IV-B), as the console shows it."""

    SETUP = "setup"  # no participant yet
    CALIBRATION = "calibration"  # recording the participant's gestures
    READY = "ready"  # the next phase can start
    RUNNING = "running"
    PAUSED = "paused"
    SURVEY = "survey"  # the phase ended; waiting for the answers
    FINISHED = "finished"  # every phase done, or aborted


@dataclass(frozen=True)
class SessionSetup:
    """A participant as the experimenter entered it."""

    participant_id: str
    consent: str
    phase_order: tuple[str, ...]


@dataclass(frozen=True)
class PsrSnapshot:
    """The PSR as the PSR panel shows it (paper IV-A controller, IV-C Table II)."""

    stage: str  # "exploration", "discovery" or "exploitation"
    exploration_probability: float
    core_test_predictions: dict[str, float] = field(default_factory=dict)  # test -> Pr(test | h)
    table2: tuple[tuple[str, str, float], ...] = ()  # (prefix, most likely test, pseudo-probability)


@dataclass(frozen=True)
class RobotScene:
    """The robot's Pinocchio models for the 3D view (pinocchio.visualize.ViserVisualizer)."""

    model: Any  # pinocchio.Model
    collision_model: Any  # pinocchio.GeometryModel or None
    visual_model: Any  # pinocchio.GeometryModel


class ConsoleBackend(Protocol):
    """A session the console can drive (called with the controller's lock held, except
    ``emergency_stop_now``, which must act at once from any thread)."""

    frame_rate_hz: float

    def state(self) -> ConsoleState: ...
    def choose_sources(self, camera: str, robot: str) -> None: ...
    def next_phase_order(self) -> tuple[str, ...]: ...
    def new_participant(self, setup: SessionSetup) -> None: ...
    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str: ...
    def record_gesture(self, gesture: str) -> str: ...
    def finish_calibration(self) -> str: ...
    def start_phase(self) -> None: ...
    def tick(self) -> tuple[FrameRecord | None, StepRecord | None] | None: ...
    def probe_camera(self) -> bool: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def stop_phase(self) -> None: ...
    def suggested_survey(self) -> tuple[int, int, str] | None: ...
    def submit_survey(self, q1: int, q2: int, q3: str) -> None: ...
    def abort(self) -> None: ...
    def emergency_stop_now(self) -> None: ...
    def current_phase(self) -> str | None: ...
    def phase_order(self) -> tuple[str, ...]: ...
    def phase_elapsed_s(self) -> float: ...
    def phase_length_s(self) -> float: ...
    def participant_id(self) -> str | None: ...
    def psr_snapshot(self) -> PsrSnapshot | None: ...
    def robot_scene(self) -> RobotScene | None: ...
    def overlay(self, frame: FrameRecord) -> np.ndarray: ...
    def shadow(self, q: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float], float] | None: ...
    def close(self) -> None: ...
