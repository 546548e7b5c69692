"""A stand-in session for building and testing the console before the real session is wired in.

Draws a moving "hand" on a plain image and produces behaviour records with numpy only;
``make_backend`` prefers the real session whenever it is importable.
"""

from __future__ import annotations

import cv2
import numpy as np

from app.console.backend import PsrSnapshot, RobotScene, SessionSetup
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord


class DemoBackend:
    """Simulated person and robot at 30 fps, a step every 4 frames; camera loss can be simulated."""

    frame_rate_hz = 30.0

    def __init__(self, seed: int = 0, frames_per_step: int = 4) -> None:
        self.rng = np.random.default_rng(seed)
        self.frames_per_step = frames_per_step
        self.frame_index = 0
        self.step = 0
        self.phase = "pilot"
        self.person = "None"
        self.robot = "None"
        self.previous_person = "None"
        self.camera_available = True
        self.stopped = False
        self.surveys: list[tuple[str, int, int, str]] = []
        self.calls: list[str] = []
        self._labels: list[str] = []

    def _call(self, name: str) -> None:
        self.calls.append(name)

    def choose_sources(self, camera: str, robot: str) -> None:
        self._call(f"choose_sources:{camera}:{robot}")

    def new_participant(self, setup: SessionSetup) -> None:
        self._call(f"new_participant:{setup.participant_id}")

    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str:
        self._call(f"set_marker_colour:{rgb}")
        return f"marker {rgb}: found in 98% of frames"

    def record_gesture(self, gesture: str) -> str:
        self._call(f"record_gesture:{gesture}")
        return f"{gesture}: 20 frames recorded, 95% recognised"

    def finish_calibration(self) -> None:
        self._call("finish_calibration")

    def start_phase(self, phase: str) -> None:
        self._call(f"start_phase:{phase}")
        self.phase = phase
        self.step = 0

    def tick(self) -> tuple[FrameRecord | None, StepRecord | None]:
        if not self.camera_available:
            return None, None
        if self.rng.random() < 0.05:
            self.person = str(self.rng.choice(BEHAVIOURS))
        image = np.full((240, 320, 3), 40, np.uint8)
        wobble = 10 * np.sin(self.frame_index / 3.0) if self.person != "None" else 0.0
        cv2.circle(image, (160, int(120 + wobble)), 30, (90, 160, 220), -1)
        q = np.zeros(4)
        q[1] = 0.3 * np.sin(self.frame_index / 4.0) if self.robot == "Nod" else 0.0
        frame = FrameRecord(self.frame_index, self.frame_index / self.frame_rate_hz, self.step,
                            image, None, self.person, q, q)
        self._labels.append(self.person)
        self.frame_index += 1
        step = None
        if self.frame_index % self.frames_per_step == 0:
            person = self.person
            action = int(self.robot != self.previous_person)
            observation = int(person != self.robot)
            step = StepRecord(
                step=self.step, time_s=frame.time_s, phase=self.phase, robot_behaviour=self.robot,
                person_behaviour=person, measured_robot_behaviour=self.robot, action=action,
                observation=observation, origin="exploration", stage="exploration",
                exploration_probability=0.5, predicted_observation=(0.6, 0.4), naive_observation=0,
                core_test_predictions={"[0 0]": 0.5, "[1 1]": 0.4}, frame_labels=tuple(self._labels),
                simulated_participant=True,
            )
            self._labels = []
            self.step += 1
            self.previous_person = person
            self.robot = person if self.rng.random() < 0.7 else str(self.rng.choice(BEHAVIOURS))
        return frame, step

    def pause(self) -> None:
        self._call("pause")

    def resume(self) -> None:
        self._call("resume")

    def stop_phase(self) -> None:
        self._call("stop_phase")

    def submit_survey(self, phase: str, q1: int, q2: int, q3: str) -> None:
        self._call(f"submit_survey:{phase}")
        self.surveys.append((phase, q1, q2, q3))

    def finish(self) -> None:
        self._call("finish")

    def abort(self) -> None:
        self._call("abort")

    def emergency_stop(self) -> None:
        self._call("emergency_stop")
        self.stopped = True

    def release_emergency_stop(self) -> None:
        self._call("release_emergency_stop")
        self.stopped = False

    def psr_snapshot(self) -> PsrSnapshot:
        return PsrSnapshot("exploration", 0.5, {"[0 0]": 0.5, "[1 1]": 0.4},
                           (("[0 0]", "[0 0]", 0.8), ("[1 1]", "[1 1]", 0.7)))

    def robot_scene(self) -> RobotScene | None:
        return None

    def overlay(self, frame: FrameRecord) -> np.ndarray:
        assert frame.image is not None
        return frame.image

    def shadow(self, q: np.ndarray) -> np.ndarray | None:
        return None

    def close(self) -> None:
        self._call("close")
