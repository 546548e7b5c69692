"""Finding a participant's marker and skin colours: picked from a frame, or automatically."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from perception.exceptions import CalibrationError
from perception.hand import (
    MarkerColour,
    SegmentationParams,
    SkinColour,
    downscaled,
    locate_hand,
    STATE_OK,
)

AUTO_SATURATION_MIN = 170  # a marker is more saturated than skin (<= about 0.6 * 255) and most backgrounds
AUTO_VALUE_MIN = 60
LOOSE_SKIN = SkinColour(low=(25.0, 134.0, 70.0), high=(255.0, 190.0, 135.0))


def marker_from_pixel(image: np.ndarray, x: int, y: int, radius: int = 3) -> MarkerColour:
    """The marker colour at pixel (x, y) of a BGR frame (the experimenter clicks the band)."""
    height, width = image.shape[:2]
    if not (0 <= x < width and 0 <= y < height):
        raise CalibrationError(f"marker pixel ({x}, {y}) is outside the {width}x{height} frame")
    patch = image[max(0, y - radius) : y + radius + 1, max(0, x - radius) : x + radius + 1]
    hsv = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(np.float64)
    hue = _circular_mean_hue(hsv[:, 0])
    saturation, value = float(np.median(hsv[:, 1])), float(np.median(hsv[:, 2]))
    if saturation < 60:
        raise CalibrationError(f"marker pixel ({x}, {y}) is not a saturated colour (saturation {saturation:.0f} < 60)")
    return MarkerColour(hue=hue, saturation_min=max(60.0, 0.5 * saturation), value_min=max(35.0, 0.45 * value))


def find_marker_colour(frames: Sequence[np.ndarray]) -> MarkerColour:
    """The dominant saturated hue of the frames: the wrist band (III-A).

    Raises CalibrationError when the frames hold no strongly saturated colour.
    """
    histogram = np.zeros(180)
    saturations: list[np.ndarray] = []
    values: list[np.ndarray] = []
    hues: list[np.ndarray] = []
    for image in frames:
        hsv = cv2.cvtColor(downscaled(image, 4), cv2.COLOR_BGR2HSV).reshape(-1, 3)
        keep = (hsv[:, 1] >= AUTO_SATURATION_MIN) & (hsv[:, 2] >= AUTO_VALUE_MIN)
        selected = hsv[keep]
        excess = selected[:, 1].astype(np.float64) - (AUTO_SATURATION_MIN - 10)
        frame_histogram = np.bincount(selected[:, 0], weights=excess * excess, minlength=180)[:180]  # favour the most saturated
        histogram += frame_histogram / max(1.0, float(frame_histogram.sum()))  # each frame one vote: the band is in most
        hues.append(selected[:, 0])
        saturations.append(selected[:, 1])
        values.append(selected[:, 2])
    if histogram.sum() < 0.5 * len(frames):
        raise CalibrationError("no marker found: no strongly saturated colour in the calibration frames")
    kernel = np.array([1, 2, 3, 2, 1], float)
    smooth = np.convolve(np.concatenate([histogram[-2:], histogram, histogram[:2]]), kernel, "valid")
    peak = float(np.argmax(smooth))
    all_hues = np.concatenate(hues).astype(np.float64)
    near = np.abs(((all_hues - peak + 90) % 180) - 90) <= 6
    saturation = float(np.median(np.concatenate(saturations)[near]))
    value = float(np.median(np.concatenate(values)[near]))
    hue = _circular_mean_hue(all_hues[near])
    return MarkerColour(hue=hue, saturation_min=max(80.0, 0.55 * saturation), value_min=max(35.0, 0.4 * value))


def estimate_skin(frames: Sequence[np.ndarray], marker: MarkerColour) -> SkinColour:
    """A YCrCb skin box fitted to the blob nearest the marker in each frame (loose box first)."""
    params = SegmentationParams(marker=marker, skin=LOOSE_SKIN)
    samples = []
    for image in frames:
        observation = locate_hand(image, params)
        if observation.state != STATE_OK or observation.contour is None:
            continue
        mask = np.zeros(image.shape[:2], np.uint8)
        cv2.drawContours(mask, [observation.contour.reshape(-1, 1, 2)], -1, 255, -1)
        mask = cv2.erode(mask, np.ones((5, 5), np.uint8))
        ycrcb = cv2.cvtColor(image, cv2.COLOR_BGR2YCrCb)
        samples.append(ycrcb[mask > 0])
    if not samples or sum(len(s) for s in samples) < 100:
        raise CalibrationError("no hand found next to the marker in the calibration frames")
    pixels = np.concatenate(samples).astype(np.float64)  # (k, 3)
    low = np.percentile(pixels, 3.0, axis=0)
    high = np.percentile(pixels, 97.0, axis=0)
    spread = high - low
    margin = np.maximum(8.0, 0.3 * spread)  # room for the light changing after calibration
    y_low = max(15.0, 0.55 * low[0])
    return SkinColour(
        low=(y_low, float(max(0, low[1] - margin[1])), float(max(0, low[2] - margin[2]))),
        high=(255.0, float(min(255, high[1] + margin[1])), float(min(255, high[2] + margin[2]))),
    )


def _circular_mean_hue(hues: np.ndarray) -> float:
    """Mean of OpenCV hues (period 180)."""
    angles = hues * (2 * np.pi / 180.0)
    mean = float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean()))
    return (mean * 180.0 / (2 * np.pi)) % 180.0
