"""The console's calibration wizard (paper III-A): the marker colour, then each gesture recorded.

The person performs each gesture for a moment in front of the camera (a simulated person
is told which gesture to show); the frames are kept with their label. Once every class is
recorded, perception's ``fit_calibration`` fits the per-person Gaussians and the wizard
says, class by class, how many of the recorded frames the fitted classifier recognises.
Finishing installs the fitted calibration in the loop's pipeline (and saves it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from perception.calibration import fit_calibration
from perception.colours import marker_from_pixel
from perception.exceptions import PerceptionError
from perception.hand import locate_hand
from perception.pipeline import GesturePipeline
from sessions.records import BEHAVIOURS

RECORD_SECONDS = 1.5  # [s] of each gesture per recording
MARKER_CHECK_FRAMES = 10


class CalibrationWizard:
    """Records labelled frames from a PixelSensor's camera and fits the person's calibration."""

    def __init__(self, sensor: Any, frame_rate_hz: float) -> None:
        self.sensor = sensor  # sessions.sensing.PixelSensor (camera, pipeline)
        self.frame_rate_hz = frame_rate_hz
        self.frames: dict[str, list[np.ndarray]] = {}
        self.marker = None
        self.fitted = None

    @property
    def available(self) -> bool:
        return hasattr(self.sensor, "camera") and hasattr(self.sensor, "pipeline")

    def _read(self, n: int, gesture: str | None) -> list[np.ndarray]:
        camera = self.sensor.camera
        frames = []
        for _ in range(n):
            if gesture is not None and hasattr(camera, "set_gesture"):
                camera.set_gesture(gesture)
            packet = camera.read(1.0)
            if packet is None:
                raise PerceptionError("calibration: the camera delivered no frame")
            frames.append(packet.image)
        return frames

    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str:
        """Use the picked colour as the wrist marker and say in how many frames it is found."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        patch = np.empty((7, 7, 3), np.uint8)
        patch[:] = (rgb[2], rgb[1], rgb[0])  # BGR
        self.marker = marker_from_pixel(patch, 3, 3)
        params = self.sensor.pipeline.calibration.segmentation
        params = type(params)(marker=self.marker, skin=params.skin, downscale=params.downscale)
        frames = self._read(MARKER_CHECK_FRAMES, "None")
        found = sum(locate_hand(image, params).state != "no marker" for image in frames)
        return f"marker: found in {found}/{len(frames)} frames" + ("" if found else " - pick the band's colour")

    def record(self, gesture: str) -> str:
        """Record the gesture; per-class feedback once every class has frames."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        self.frames[gesture] = self._read(int(RECORD_SECONDS * self.frame_rate_hz), gesture)
        missing = [g for g in BEHAVIOURS if g not in self.frames]
        if missing:
            return f"{gesture}: {len(self.frames[gesture])} frames recorded; still to record: {', '.join(missing)}"
        return self._fit_and_check()

    def _fit_and_check(self) -> str:
        frames = [image for g in BEHAVIOURS for image in self.frames[g]]
        labels = [g for g in BEHAVIOURS for _ in self.frames[g]]
        try:
            self.fitted = fit_calibration(frames, labels, marker=self.marker, min_examples=3)
        except PerceptionError as error:
            self.fitted = None
            return f"calibration could not be fitted ({error}); record the gestures again"
        lines = []
        for gesture in BEHAVIOURS:
            pipeline = GesturePipeline(self.fitted)
            labelled = [pipeline.process(image).label for image in self.frames[gesture]]
            counted = [label for label in labelled if label is not None]
            right = sum(label == gesture for label in counted)
            share = right / len(counted) if counted else 0.0
            verdict = "good" if share >= 0.8 else "record again" if share < 0.5 else "fair"
            lines.append(f"{gesture}: {right}/{len(counted)} frames recognised ({share:.0%}, {verdict})")
        return "; ".join(lines)

    def finish(self, save_to: Path | None) -> str:
        """Install the fitted calibration in the loop's pipeline (kept as it was if none was fitted)."""
        if not self.available:
            return "behaviour-level sensing: nothing to calibrate"
        if self.fitted is None:
            return "no new calibration fitted: the loop keeps its current one"
        self.sensor.pipeline = GesturePipeline(self.fitted)
        if save_to is not None:
            save_to.parent.mkdir(parents=True, exist_ok=True)
            self.fitted.save(save_to)
        return "calibration installed" + (f" and saved to {save_to.name}" if save_to is not None else "")
