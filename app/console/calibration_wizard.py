"""The console's calibration wizard (paper III-A): the marker colour, then each gesture recorded.

The person performs each gesture for a moment in front of the camera (a simulated person
is told which gesture to show); the frames are kept with their label. Once every class is
recorded, perception's ``fit_calibration`` fits the per-person Gaussians and the wizard
says, class by class, how many of the recorded frames the fitted classifier recognises.
Finishing installs the fitted calibration in the session (``Session.install_calibration``)
and saves it. Every camera read goes through the session's operations.

``warnings`` is what the experimenter must act on before the phases (the console shows it in
the wizard's warning slot): a marker colour found in no frame, a gesture the fitted classifier
does not recognise. Perception's own calibration quality report belongs in this list too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.calibration import Calibration, fit_calibration
from perception.colours import marker_from_pixel
from perception.exceptions import PerceptionError
from perception.hand import SegmentationParams, locate_hand
from perception.masks import MarkerColour
from perception.pipeline import GesturePipeline
from sessions.records import BEHAVIOURS
from sessions.session import Session

RECORD_SECONDS = 1.5  # [s] of each gesture per recording
MARKER_CHECK_FRAMES = 10


class CalibrationWizard:
    """Records labelled frames from the session's camera and fits the person's calibration."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.frame_rate_hz = session.frame_rate_hz
        self.frames: dict[str, list[np.ndarray]] = {}
        self.marker: MarkerColour | None = None
        self.fitted: Calibration | None = None
        self.warnings: list[str] = []

    @property
    def available(self) -> bool:
        return self.session.has_camera

    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str:
        """Use the picked colour as the wrist marker and say in how many frames it is found."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        patch = np.empty((7, 7, 3), np.uint8)
        patch[:] = (rgb[2], rgb[1], rgb[0])  # BGR
        self.marker = marker_from_pixel(patch, 3, 3)
        calibration = self.session.calibration
        assert calibration is not None  # a session with a camera has one
        current = calibration.segmentation
        params = SegmentationParams(marker=self.marker, skin=current.skin, downscale=current.downscale)
        frames = self.session.capture_frames(MARKER_CHECK_FRAMES, "None")
        found = sum(locate_hand(image, params).state != "no marker" for image in frames)
        self.warnings = [w for w in self.warnings if not w.startswith("marker")]
        if not found:
            self.warnings.append(f"marker colour found in none of {len(frames)} frames: pick the band's colour")
        return f"marker: found in {found}/{len(frames)} frames" + ("" if found else " - pick the band's colour")

    def record(self, gesture: str) -> str:
        """Record the gesture; per-class feedback once every class has frames."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        self.frames[gesture] = self.session.capture_frames(int(RECORD_SECONDS * self.frame_rate_hz), gesture)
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
            self.warnings = [f"calibration could not be fitted ({error}): record the gestures again"]
            return f"calibration could not be fitted ({error}); record the gestures again"
        lines = []
        self.warnings = [w for w in self.warnings if w.startswith("marker")]
        for gesture in BEHAVIOURS:
            pipeline = GesturePipeline(self.fitted)
            labelled = [pipeline.process(image).label for image in self.frames[gesture]]
            counted = [label for label in labelled if label is not None]
            right = sum(label == gesture for label in counted)
            share = right / len(counted) if counted else 0.0
            verdict = "good" if share >= 0.8 else "record again" if share < 0.5 else "fair"
            if share < 0.5:
                self.warnings.append(f"{gesture} is recognised in only {share:.0%} of its frames: record it again")
            lines.append(f"{gesture}: {right}/{len(counted)} frames recognised ({share:.0%}, {verdict})")
        return "; ".join(lines)

    def finish(self, save_to: Path | None) -> str:
        """Install the fitted calibration in the session (kept as it was if none was fitted)."""
        if not self.available:
            return "behaviour-level sensing: nothing to calibrate"
        if self.fitted is None:
            return "no new calibration fitted: the loop keeps its current one"
        self.session.install_calibration(self.fitted)
        if save_to is not None:
            save_to.parent.mkdir(parents=True, exist_ok=True)
            self.fitted.save(save_to)
        return "calibration installed" + (f" and saved to {save_to.name}" if save_to is not None else "")
