"""The console's calibration wizard (paper III-A): the marker colour, then each gesture recorded.

The person performs each gesture for a moment in front of the camera (a simulated person
is told which gesture to show); the frames are kept with their label. Once every class is
recorded, perception's ``fit_calibration`` fits the per-person Gaussians and the wizard
says, class by class, how many of the recorded frames the fitted classifier recognises.
Finishing installs the fitted calibration in the session (``Session.install_calibration``)
and saves it. Every camera read goes through the session's operations.

``warnings`` is what the experimenter must act on before the phases (the console shows it in
the wizard's warning slot): a marker colour found in no frame, and perception's calibration
quality report (perception.quality, the same report ``shadowpsr calibrate`` prints: per-class
cross-validated accuracy on the recorded clip, the share of frames with the marker and the
hand, and what to redo). A new calibration worse than the one in use is never installed
silently: the first Finish keeps the one in use and says so; a second Finish, with nothing
recorded in between, installs the new one anyway.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.calibration import Calibration, fit_calibration
from perception.colours import find_marker_colour, marker_from_pixel
from perception.exceptions import CalibrationError, PerceptionError
from perception.fitting import MARKER_HUE_AGREEMENT
from perception.hand import SegmentationParams, locate_hand
from perception.masks import MarkerColour, balanced, clip_gains
from perception.pipeline import GesturePipeline
from perception.quality import CalibrationQuality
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
        self.report: list[str] = []  # the fitted calibration's quality report, as `shadowpsr calibrate` prints it
        self._worse_held_back = False  # Finish kept the calibration in use once: the next Finish installs anyway

    @property
    def available(self) -> bool:
        return self.session.has_camera

    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str:
        """Use the picked colour as the wrist marker and say in how many frames it is found."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        frames = self.session.capture_frames(MARKER_CHECK_FRAMES, "None")
        gains = clip_gains(frames)
        patch = np.empty((7, 7, 3), np.uint8)
        patch[:] = (rgb[2], rgb[1], rgb[0])  # BGR
        mean_gains = np.mean(gains, axis=0) if gains else None  # colours are compared on normalised frames
        self.marker = marker_from_pixel(balanced(patch, mean_gains), 3, 3)
        calibration = self.session.calibration
        assert calibration is not None  # a session with a camera has one
        current = calibration.segmentation
        params = SegmentationParams(marker=self.marker, skin=current.skin, downscale=current.downscale, white_balance=True)
        found = sum(locate_hand(image, params, gain).state != "no marker" for image, gain in zip(frames, gains))
        try:
            band = find_marker_colour(frames, gains)  # the clip's own band, as calibration finds it
        except CalibrationError:
            band = None
        other = band is not None and abs((self.marker.hue - band.hue + 90.0) % 180.0 - 90.0) > MARKER_HUE_AGREEMENT
        self.warnings = [w for w in self.warnings if not w.startswith("marker")]
        if not found:
            self.warnings.append(f"marker colour found in none of {len(frames)} frames: pick the band's colour")
            return f"marker: found in 0/{len(frames)} frames - pick the band's colour"
        if other and band is not None:
            self.warnings.append(f"marker colour (hue {self.marker.hue:.0f}) is not the band's in view (hue {band.hue:.0f}): "
                                 "pick the band's colour")
            return (f"marker: the colour matches something in {found}/{len(frames)} frames, but not the band "
                    f"(hue {band.hue:.0f}) - pick the band's colour")
        return f"marker: found in {found}/{len(frames)} frames"

    def record(self, gesture: str) -> str:
        """Record the gesture; per-class feedback once every class has frames."""
        if not self.available:
            return "behaviour-level sensing: no camera to calibrate"
        self.frames[gesture] = self.session.capture_frames(int(RECORD_SECONDS * self.frame_rate_hz), gesture)
        self._worse_held_back = False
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
        quality = self.fitted.quality
        self.report = quality.lines() if quality is not None else []
        if quality is not None:
            self.warnings += list(quality.warnings)
            if self._worse_than_in_use():
                self.warnings.append(f"this calibration is worse than the one in use ({_summary(quality)} against "
                                     f"{_summary(self._in_use_quality())}): Finish keeps the one in use; record the "
                                     "gestures again, or press Finish twice to install this one anyway")
        for gesture in BEHAVIOURS:
            pipeline = GesturePipeline(self.fitted)
            labelled = [pipeline.process(image).label for image in self.frames[gesture]]
            counted = [label for label in labelled if label is not None]
            right = sum(label == gesture for label in counted)
            share = right / len(counted) if counted else 0.0
            verdict = "good" if share >= 0.8 else "record again" if share < 0.5 else "fair"
            if share < 0.5 and (quality is None or quality.ok):
                self.warnings.append(f"{gesture} is recognised in only {share:.0%} of its frames: record it again")
            lines.append(f"{gesture}: {right}/{len(counted)} frames recognised ({share:.0%}, {verdict})")
        return "; ".join(lines + [line for line in self.report if not line.startswith("warning:")])

    def _in_use_quality(self) -> CalibrationQuality | None:
        calibration = self.session.calibration
        return None if calibration is None else calibration.quality

    def _worse_than_in_use(self) -> bool:
        quality = None if self.fitted is None else self.fitted.quality
        return quality is not None and quality.worse_than(self._in_use_quality())

    def finish(self, save_to: Path | None) -> str:
        """Install the fitted calibration in the session (kept as it was if none was fitted)."""
        if not self.available:
            return "behaviour-level sensing: nothing to calibrate"
        if self.fitted is None:
            return "no new calibration fitted: the loop keeps its current one"
        if self._worse_than_in_use() and not self._worse_held_back:
            self._worse_held_back = True
            return ("kept the calibration in use: the new one is worse (" + _summary(self.fitted.quality) + "); "
                    "record the gestures again, or press Finish again to install it anyway")
        forced = self._worse_than_in_use()
        self.session.install_calibration(self.fitted)
        if save_to is not None:
            save_to.parent.mkdir(parents=True, exist_ok=True)
            self.fitted.save(save_to)
        self.fitted, self._worse_held_back = None, False
        return (("worse " if forced else "") + "calibration installed"
                + (f" and saved to {save_to.name}" if save_to is not None else ""))

    @property
    def holding_back(self) -> bool:
        """Finish kept the calibration in use (the new one is worse); the calibration stays open."""
        return self._worse_held_back


def _summary(quality: CalibrationQuality | None) -> str:
    """Worst cross-validated class and the hand-found share, for comparing two calibrations in words."""
    if quality is None:
        return "no report"
    worst = min(quality.class_accuracy, key=lambda label: quality.class_accuracy[label])
    return f"worst class {worst} {quality.class_accuracy[worst]:.0%}, hand found in {quality.hand_found_share:.0%}"
