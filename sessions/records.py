"""What the interaction loop emits: one record per frame and one per step.

Storage (SQLite), recording (Rerun) and the console all consume these; they are the
contract between the loop and everything that watches it. Fields may be added, never
renamed or removed without updating every consumer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from perception.pipeline import PerceptionResult

BEHAVIOURS: tuple[str, ...] = ("Nod", "Talk", "None")
"""The shadow-puppet behaviours Sigma of paper III-A, in a fixed order."""


@dataclass(frozen=True)
class FrameRecord:
    """One camera frame as the loop saw it (camera rate, e.g. 30 fps)."""

    frame_index: int  # since the start of the session
    time_s: float  # [s] session clock
    step: int  # the step this frame belongs to
    image: np.ndarray | None  # (H, W, 3) uint8 BGR; None where consent forbids keeping video
    perception: PerceptionResult | None  # None for behaviour-level sensing
    truth_label: str | None  # ground truth where the source knows it (synthetic camera)
    robot_q_commanded: np.ndarray  # (n_joints,) [rad]
    robot_q_measured: np.ndarray  # (n_joints,) [rad]


@dataclass(frozen=True)
class StepRecord:
    """One step of the closed loop (step rate, e.g. 8 Hz), coded as in paper III-B."""

    step: int  # within the phase, from 0
    time_s: float  # [s] session clock at the end of the step
    phase: str  # protocol phase name, e.g. "imitate", "non-imitate", "pilot"
    robot_behaviour: str  # X_t, what the robot was commanded to do this step
    person_behaviour: str  # Y_t, majority of the step's frame labels
    measured_robot_behaviour: str | None  # what the arm was seen doing (after latency)
    action: int  # A_t = 0 if X_t == Y_{t-1} else 1
    observation: int  # O_t = 0 if Y_t == X_t else 1
    origin: str  # "exploration" or "exploitation": how the controller chose A_t
    stage: str  # controller stage: "exploration", "discovery" or "exploitation"
    exploration_probability: float  # the schedule's alpha when A_t was chosen
    predicted_observation: tuple[float, ...]  # Pr(o | h, A_t) before O_t was seen, (n_observations,)
    naive_observation: int | None  # the naive predictor's guess of O_t (III-C), None at step 0
    core_test_predictions: dict[str, float] = field(default_factory=dict)  # test -> Pr(test | h) after the step
    frame_labels: tuple[str | None, ...] = ()  # the per-frame labels Y_t was taken from
    simulated_participant: bool = False  # marked in every output when the person is simulated
    test: str = ""  # the test (paper notation) whose actions the controller is executing

    @property
    def prediction_error(self) -> int:
        """Paper III-C: 1 when the probability given to the observed O_t is <= 0.5."""
        return int(self.predicted_observation[self.observation] <= 0.5)
