"""Colour constancy: estimate the scene's neutral colour in each frame and undo it.

Every colour the recogniser learns (the wrist marker's, the participant's skin) and every
colour it compares with them is of a *normalised* frame: each channel divided by the frame's
estimated neutral (the illuminant times the camera's white balance and exposure) and
multiplied by a fixed grey. So a warm lamp, a cool window, a dim or bright room, and a
camera's automatic exposure and white balance drifting during a clip all map to the same
colours, and thresholds learned in one frame hold in another.

Brightness is normalised too (exposure drift, a dim room), but never so far that the
brightest pixels clip: a colour pushed past 255 in one channel would lose its hue.

The estimate is grey-world (von Kries scaling) over the pixels that carry information (not
clipped by the sensor, not black), refined once on the pixels that the first estimate makes
nearly grey, so that a saturated object (the marker, a poster) or a large skin-coloured one
does not tint it. ``ColourNormaliser`` smooths the estimate over a few frames in a live clip:
an illuminant changes slowly, a hand passing changes the frame's mean colour for a moment.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

TARGET_GREY = 128.0  # the grey level a frame's neutral is mapped to (each channel)
CLIPPED = 250  # a pixel with a channel at or above this is clipped: its colour is not the scene's
DARK = 12  # a pixel whose brightest channel is below this carries no colour
NEAR_GREY = 0.25  # (max - min) / mean of a balanced pixel below this counts as grey in the refinement
GAIN_RANGE = (0.2, 6.0)  # per-channel gains are clipped to this
SMOOTHING = 0.3  # weight of the newest frame in ColourNormaliser's running (log) estimate
SUBSAMPLE = 8  # the estimate is taken on every 8th pixel of every 8th row


def neutral_estimate(pixels: np.ndarray) -> np.ndarray:
    """(3,) B, G, R of the scene's neutral in an (H, W, 3) or (k, 3) uint8 image (or pixels); all > 0.

    Grey-world over the informative pixels, refined on those the first estimate balances to
    nearly grey (see the module docstring). Native (OpenCV) per-pixel work: it runs every frame.
    """
    values = np.asarray(pixels, dtype=np.uint8)
    values = np.ascontiguousarray(values.reshape(-1, 1, 3) if values.ndim == 2 else values)  # (h, w, 3)
    peak: np.ndarray = _peak(values)  # (h, w) brightest channel
    keep = cv2.inRange(peak, DARK, CLIPPED - 1)
    count = cv2.countNonZero(keep)
    if count < max(16, 0.05 * peak.size):
        keep = cv2.inRange(peak, DARK, 255)  # almost everything clipped: use what there is
        count = cv2.countNonZero(keep)
    if count == 0:
        return np.full(3, TARGET_GREY)
    estimate: np.ndarray = np.maximum(np.array(cv2.mean(values, mask=keep)[:3]), 1.0)  # (3,)
    balanced = cv2.transform(values.astype(np.float32), np.diag((1.0 / estimate).astype(np.float32)))
    blue, green, red = cv2.split(balanced)
    spread = cv2.max(cv2.max(blue, green), red) - cv2.min(cv2.min(blue, green), red)
    level = (blue + green + red) * (NEAR_GREY / 3.0)
    grey = cv2.bitwise_and(cv2.compare(spread, level, cv2.CMP_LT), keep)  # (max - min) / mean < NEAR_GREY
    if cv2.countNonZero(grey) >= 0.2 * count:
        chroma = np.maximum(np.array(cv2.mean(values, mask=grey)[:3]), 1.0)
        # the refined estimate gives the colour; the brightness stays that of all the informative pixels
        estimate = chroma * (float(estimate.mean()) / float(chroma.mean()))
    return estimate.astype(np.float64)


def _peak(image: np.ndarray) -> np.ndarray:
    """(h, w) brightest channel of an (h, w, 3) image."""
    blue, green, red = cv2.split(image)
    peak: np.ndarray = cv2.max(cv2.max(blue, green), red)
    return peak


def normalising_gains(estimate: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(3,) float32 gains that take the neutral ``estimate`` to grey and the frame towards TARGET_GREY.

    The colour part has unit geometric mean; the brightness part brings the neutral to
    TARGET_GREY but stops where the brightest 1 % of ``pixels`` (the subsampled frame) would clip.
    """
    estimate = np.maximum(np.asarray(estimate, np.float64), 1e-3)
    level = math.exp(float(np.log(estimate).mean()))
    colour = level / estimate  # (3,) geometric mean 1
    brightness = TARGET_GREY / level
    if brightness > 1.0:
        values = np.asarray(pixels, dtype=np.uint8)
        values = np.ascontiguousarray(values.reshape(-1, 1, 3) if values.ndim == 2 else values)
        if values.size:
            peaks = _peak(cv2.transform(values.astype(np.float32), np.diag(colour.astype(np.float32)))).ravel()
            rank = 0.99 * (len(peaks) - 1)  # the 99th percentile, linearly interpolated
            below = int(math.floor(rank))
            part = np.partition(peaks, (below, min(below + 1, len(peaks) - 1)))
            peak = float(part[below]) + (rank - below) * float(part[min(below + 1, len(peaks) - 1)] - part[below])
            if peak > 0:
                brightness = max(1.0, min(brightness, (CLIPPED - 5) / peak))
    return np.clip(colour * brightness, *GAIN_RANGE).astype(np.float32)


def frame_gains(image: np.ndarray) -> np.ndarray:
    """(3,) float32 normalising gains of one BGR frame on its own (no smoothing)."""
    small = np.ascontiguousarray(image[::SUBSAMPLE, ::SUBSAMPLE])
    return normalising_gains(neutral_estimate(small), small)


class ColourNormaliser:
    """Running neutral estimate of a live clip; ``update(image)`` returns the frame's gains.

    The estimate is smoothed in log space (``smoothing``: weight of the newest frame), so a
    hand or an object passing moves it little while a change of light is followed within a
    few frames.
    """

    def __init__(self, smoothing: float = SMOOTHING) -> None:
        if not (math.isfinite(smoothing) and 0.0 < smoothing <= 1.0):
            raise ValueError(f"ColourNormaliser: smoothing {smoothing!r} outside (0, 1]")
        self.smoothing = float(smoothing)
        self._log_estimate: np.ndarray | None = None

    def reset(self) -> None:
        self._log_estimate = None

    def update(self, image: np.ndarray) -> np.ndarray:
        """Fold this BGR frame's neutral estimate in; returns its (3,) float32 gains."""
        small = np.ascontiguousarray(image[::SUBSAMPLE, ::SUBSAMPLE])
        log_estimate = np.log(neutral_estimate(small))
        if self._log_estimate is None:
            self._log_estimate = log_estimate
        else:
            self._log_estimate = (1.0 - self.smoothing) * self._log_estimate + self.smoothing * log_estimate
        return normalising_gains(np.exp(self._log_estimate), small)
