"""How the loop sees the person: real pixels through perception, or a behaviour-level model.

A sensor turns what the person is doing this frame (the truth, where a simulated
participant knows it) into what the loop gets from one camera frame: the image, the
perception result and the frame label.

- :class:`PixelSensor` renders the person with perception's camera (the synthetic camera is
  driven live with ``set_gesture``) and runs the real :class:`perception.GesturePipeline`.
  This is the embedded default.
- :class:`ConfusionSensor` skips the pixels for large sweeps. Its perception model
  (documented here, used by ``benchmarks/loop_intent_study.py``): the frame label is the
  gesture shown ``lag_frames`` frames ago (the recogniser's dispersion window of n = 7
  frames, III-A, lags the hand), replaced with probability ``1 - accuracy`` by one of the
  two other gestures at random, and missing (no hand found, label None) with probability
  ``no_hand_probability``. Defaults measured on the real GesturePipeline with synthetic
  persons (3 persons, 1200 frames each, gestures held 0.2-2 s, 640 x 480): best agreement
  at a lag of 3-4 frames, 0.87-0.92 agreement, 1-3 % frames without a hand.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from perception.calibration import Calibration
from perception.exceptions import SourceError
from perception.frames import FramePacket
from perception.pipeline import GesturePipeline, PerceptionResult
from sessions.exceptions import SessionError
from sessions.records import BEHAVIOURS


class CameraLost(SessionError):
    """The camera delivered no frame (unplugged, ended, timed out): not a perception bug.

    Anything else raised while sensing (the pipeline, the classifier) propagates as itself."""


@dataclass(frozen=True)
class SensedFrame:
    """What one camera frame told the loop about the person."""

    image: np.ndarray | None  # (H, W, 3) uint8 BGR, None for behaviour-level sensing
    perception: PerceptionResult | None  # None for behaviour-level sensing
    label: str | None  # the frame's gesture label, None when no hand was found
    truth: str | None  # the gesture the person really showed, where known


class PersonSensor(Protocol):
    """One frame of the person; ``truth`` is what a simulated person shows (None for a real one)."""

    def sense(self, truth: str | None) -> SensedFrame:
        """The next frame; :class:`CameraLost` when the camera delivers none."""
        ...

    def probe(self) -> bool:
        """Camera health: does a frame arrive now? (True where there is no camera.)"""
        ...


class Camera(Protocol):
    """What the loop needs of a frame source (perception.frames.FrameSource has it)."""

    name: str

    def read(self, timeout_s: float = 2.0) -> FramePacket | None: ...


@runtime_checkable
class PersonCamera(Camera, Protocol):
    """A camera that renders a simulated person (perception.synthetic.SyntheticCamera):
    told the gesture to show before each frame."""

    def set_gesture(self, label: str) -> None: ...


class ConfusionSensor:
    """Behaviour-level perception model (no pixels); see the module docstring."""

    def __init__(self, accuracy: float = 0.9, lag_frames: int = 4, no_hand_probability: float = 0.02, seed: int = 0) -> None:
        if not 0.0 <= accuracy <= 1.0 or not 0.0 <= no_hand_probability < 1.0:
            raise SessionError(f"accuracy and no_hand_probability must be probabilities, got {accuracy}, {no_hand_probability}")
        if lag_frames < 0:
            raise SessionError(f"lag_frames must be >= 0, got {lag_frames}")
        self.accuracy = float(accuracy)
        self.lag_frames = int(lag_frames)
        self.no_hand_probability = float(no_hand_probability)
        self._rng = np.random.default_rng([int(seed), 11])
        self._shown: deque[str] = deque(["None"] * (self.lag_frames + 1), maxlen=self.lag_frames + 1)

    def sense(self, truth: str | None) -> SensedFrame:
        if truth is None:
            raise SessionError("ConfusionSensor needs the simulated person's gesture (truth) every frame")
        self._shown.append(truth)
        seen = self._shown[0]
        u = self._rng.random(2)
        label: str | None
        if u[0] < self.no_hand_probability:
            label = None
        elif u[1] < self.accuracy:
            label = seen
        else:
            others = [b for b in BEHAVIOURS if b != seen]
            label = others[int(self._rng.integers(len(others)))]
        return SensedFrame(image=None, perception=None, label=label, truth=truth)

    def probe(self) -> bool:
        return True


class PixelSensor:
    """Real pixels: a frame source (live-driven synthetic camera or a real camera) and the pipeline.

    A :class:`PersonCamera` (perception.synthetic.SyntheticCamera) is told the simulated
    person's gesture before every frame. A camera that fails or delivers nothing raises :class:`CameraLost`;
    a failure of the pipeline is not a lost camera and propagates as itself.
    """

    def __init__(self, camera: Camera, pipeline: GesturePipeline, read_timeout_s: float = 2.0) -> None:
        if not read_timeout_s > 0:
            raise SessionError(f"read_timeout_s must be positive, got {read_timeout_s}")
        self.camera = camera
        self._pipeline = pipeline
        self.read_timeout_s = float(read_timeout_s)

    @property
    def calibration(self) -> Calibration:
        """The person's calibration the pipeline classifies with."""
        return self._pipeline.calibration

    def install_calibration(self, calibration: Calibration) -> None:
        """Classify with ``calibration`` from the next frame on (a fresh dispersion window)."""
        self._pipeline = GesturePipeline(calibration)

    def read(self, gesture: str | None = None) -> FramePacket:
        """One camera frame (a simulated person is shown ``gesture`` first); CameraLost if none comes."""
        if gesture is not None and isinstance(self.camera, PersonCamera):
            self.camera.set_gesture(gesture)
        try:
            packet = self.camera.read(self.read_timeout_s)
        except SourceError as error:
            raise CameraLost(str(error)) from error
        if packet is None:
            raise CameraLost(f"camera {self.camera.name!r} ended")
        return packet

    def classify(self, image: np.ndarray) -> PerceptionResult:
        return self._pipeline.process(image)

    def sense(self, truth: str | None) -> SensedFrame:
        packet = self.read(truth)
        result = self._pipeline.process(packet.image)
        return SensedFrame(image=packet.image, perception=result, label=result.label,
                           truth=packet.truth if packet.truth is not None else truth)

    def probe(self) -> bool:
        try:
            self.read()
        except CameraLost:
            return False
        return True
