"""Colour masks of the wrist marker (HSV box) and of skin (YCrCb table), and the frames' colour normalisation.

Every colour is compared on a colour-normalised frame (perception.illuminant): the room's
light, the camera's white balance and exposure, and their drift during a clip are taken
out, so the colours learned from a person's calibration clip hold under another light.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from perception.illuminant import ColourNormaliser, frame_gains


@dataclass(frozen=True)
class MarkerColour:
    """The wrist marker's colour as an HSV box (OpenCV units: hue 0..180, s and v 0..255)."""

    hue: float  # centre
    hue_tolerance: float = 9.0
    saturation_min: float = 100.0
    value_min: float = 50.0

    def __post_init__(self) -> None:
        values = (self.hue, self.hue_tolerance, self.saturation_min, self.value_min)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("MarkerColour: every field must be finite")
        if not (0 <= self.hue <= 180 and 1 <= self.hue_tolerance <= 45):
            raise ValueError(f"MarkerColour: hue {self.hue} (0..180) or tolerance {self.hue_tolerance} (1..45) out of range")
        if not (0 <= self.saturation_min <= 255 and 0 <= self.value_min <= 255):
            raise ValueError("MarkerColour: saturation_min and value_min must be in 0..255")

    def ranges(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """One or two (low, high) HSV boxes for cv2.inRange (two where the hue wraps at 180)."""
        low, high = self.hue - self.hue_tolerance, self.hue + self.hue_tolerance
        s_min, v_min = self.saturation_min, self.value_min
        boxes = []
        for lo, hi in ((low, high),) if low >= 0 and high <= 179 else _wrapped(low, high):
            boxes.append((np.array([lo, s_min, v_min], np.float64), np.array([hi, 255, 255], np.float64)))
        return boxes


def _wrapped(low: float, high: float) -> tuple[tuple[float, float], tuple[float, float]]:
    if low < 0:
        return ((0.0, high), (180.0 + low, 179.0))
    return ((low, 179.0), (0.0, high - 180.0))


CHROMA_BINS = 32  # skin table resolution over (Cr, Cb): 8 levels a bin
_CHROMA_SHIFT = 3
LUMA_BINS = 32  # luma resolution of a skin band (SkinColour.bands): 8 levels a bin
_LUMA_SHIFT = 3
BAND_MARGIN_BINS = 3  # [luma bins] beyond a band's range, its chroma is skin only next to skin (hysteresis)
_STRONG, _WEAK = 255.0, 128.0  # band histogram values: skin; skin where it touches skin


@dataclass(frozen=True)
class SkinColour:
    """Skin in YCrCb: luma at least ``low[0]`` and chroma in the box ``low..high``, or, when
    ``table`` is given, chroma in the table's cells (CHROMA_BINS rows of Cr, each a string of
    CHROMA_BINS "0"/"1" over Cb), fitted to one participant's hand and camera. ``reference`` is
    the hand's mean B, G, R in the normalised calibration frames (perception.anchor: the colour
    the hand is brought back to in another room); None when not measured.

    ``bands`` are chroma cells outside the table that are skin only within a luma range, each
    (Cr bin, Cb bin, lowest luma bin, highest luma bin) in CHROMA_BINS / LUMA_BINS bins: a
    table or wall sharing some of the hand's chroma at another brightness keeps that chroma
    out of the table, but not the hand's pixels at the hand's own brightness.
    """

    low: tuple[float, float, float] = (30.0, 133.0, 77.0)
    high: tuple[float, float, float] = (255.0, 180.0, 130.0)
    table: tuple[str, ...] | None = None
    reference: tuple[float, float, float] | None = None
    bands: tuple[tuple[int, int, int, int], ...] = ()
    _lut: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _hist: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _band_hist: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)  # (LUMA, CHROMA, CHROMA)
    _band_mat: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.low) != 3 or len(self.high) != 3:
            raise ValueError("SkinColour: low and high need 3 values (Y, Cr, Cb)")
        if not all(math.isfinite(v) and 0 <= v <= 255 for v in (*self.low, *self.high)):
            raise ValueError("SkinColour: values must be finite and in 0..255")
        if any(lo > hi for lo, hi in zip(self.low, self.high)):
            raise ValueError("SkinColour: low must not exceed high")
        if self.reference is not None:
            if len(self.reference) != 3 or not all(math.isfinite(v) and 0 < v <= 255 for v in self.reference):
                raise ValueError("SkinColour: reference must be 3 values (B, G, R) in (0, 255]")
            object.__setattr__(self, "reference", tuple(float(v) for v in self.reference))
        if self.table is not None:
            rows = tuple(self.table)
            if len(rows) != CHROMA_BINS or any(
                not isinstance(row, str) or len(row) != CHROMA_BINS or set(row) - {"0", "1"} for row in rows
            ):
                raise ValueError(f"SkinColour: table must be {CHROMA_BINS} strings of {CHROMA_BINS} '0'/'1'")
            lut = np.array([[255 if c == "1" else 0 for c in row] for row in rows], np.uint8).ravel()
            object.__setattr__(self, "table", rows)
            object.__setattr__(self, "_lut", lut)
        bands = tuple(tuple(band) for band in self.bands)
        for band in bands:
            if (len(band) != 4 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in band)
                    or not (0 <= band[0] < CHROMA_BINS and 0 <= band[1] < CHROMA_BINS and 0 <= band[2] <= band[3] < LUMA_BINS)):
                raise ValueError(f"SkinColour: a band must be 4 whole numbers (Cr bin, Cb bin 0..{CHROMA_BINS - 1}, "
                                 f"lowest <= highest luma bin 0..{LUMA_BINS - 1}), got {band!r}")
        if bands and self.table is None:
            raise ValueError("SkinColour: bands need a table")
        object.__setattr__(self, "bands", tuple(tuple(int(v) for v in band) for band in bands))
        if bands:
            hist = np.zeros((LUMA_BINS, CHROMA_BINS, CHROMA_BINS), np.float32)
            for cr, cb, y_low, y_high in self.bands:
                hist[max(0, y_low - BAND_MARGIN_BINS):y_high + 1 + BAND_MARGIN_BINS, cr, cb] = _WEAK
            for cr, cb, y_low, y_high in self.bands:
                hist[y_low:y_high + 1, cr, cb] = _STRONG
            object.__setattr__(self, "_band_hist", hist)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_band_mat"] = None  # a cv2.Mat does not survive pickling as one (made again when needed)
        return state


def marker_mask(hsv: np.ndarray, marker: MarkerColour) -> np.ndarray:
    """Binary (H, W) uint8 mask of marker-coloured pixels of an HSV image."""
    boxes = marker.ranges()
    mask: np.ndarray = cv2.inRange(hsv, boxes[0][0], boxes[0][1])
    for low, high in boxes[1:]:
        mask |= cv2.inRange(hsv, low, high)
    return mask


def skin_mask(ycrcb: np.ndarray, skin: SkinColour) -> np.ndarray:
    """Binary (H, W) uint8 mask of skin-coloured pixels of a YCrCb image."""
    if skin._lut is not None:
        return skin_mask_fast(ycrcb, skin)
    return _skin_mask_reference(ycrcb, skin)


def _skin_mask_reference(ycrcb: np.ndarray, skin: SkinColour) -> np.ndarray:
    """The mask in plain numpy (the definition ``skin_mask_fast`` reproduces)."""
    if skin._lut is None:
        return cv2.inRange(ycrcb, np.array(skin.low, np.float64), np.array(skin.high, np.float64))
    chroma = (ycrcb[..., 1] >> _CHROMA_SHIFT).astype(np.intp) * CHROMA_BINS + (ycrcb[..., 2] >> _CHROMA_SHIFT)
    mask = skin._lut[chroma]
    mask[ycrcb[..., 0] < skin.low[0]] = 0
    if skin._band_hist is not None:
        value = skin._band_hist[ycrcb[..., 0] >> _LUMA_SHIFT, ycrcb[..., 1] >> _CHROMA_SHIFT, ycrcb[..., 2] >> _CHROMA_SHIFT]
        mask[value == _STRONG] = 255
        mask = _with_margin(mask, value == _WEAK)
    return mask


def _with_margin(mask: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """``mask`` with the ``weak`` pixels (a band's chroma just beyond its luma range) that touch it.

    A hand's thin parts (the thumb turned from the light, a finger in shadow) are a little
    darker than its palm; where a band's lower edge runs between them, the thin part would be
    skin in one frame and not in the next. Next to skin it is skin; a background of that
    chroma and luma away from the hand is not.
    """
    grown = cv2.dilate(mask, _MARGIN_KERNEL)
    mask[weak & (grown > 0)] = 255
    return mask


_MARGIN_KERNEL = np.ones((3, 3), np.uint8)


def skin_mask_fast(ycrcb: np.ndarray, skin: SkinColour) -> np.ndarray:
    """``skin_mask`` by histogram back-projection (native code; the same mask)."""
    if skin._lut is None:
        return _skin_mask_reference(ycrcb, skin)
    if skin._hist is None:
        object.__setattr__(skin, "_hist", skin._lut.reshape(CHROMA_BINS, CHROMA_BINS).astype(np.float32))
    assert skin._hist is not None
    mask = cv2.calcBackProject([ycrcb], [1, 2], skin._hist, [0, 256, 0, 256], 1.0)
    luma = cv2.inRange(ycrcb[..., 0] if not ycrcb.flags["C_CONTIGUOUS"] else cv2.extractChannel(ycrcb, 0),
                       float(skin.low[0]), 255.0)
    mask = cv2.bitwise_and(mask, luma)
    if skin._band_hist is not None:
        if skin._band_mat is None:  # a 3-d histogram (numpy would pass it as 2-d with 32 channels)
            band_mat = cv2.Mat(skin._band_hist, wrap_channels=False)  # type: ignore[no-untyped-call]
            object.__setattr__(skin, "_band_mat", band_mat)
        bands = cv2.calcBackProject([ycrcb], [0, 1, 2], skin._band_mat, [0, 256, 0, 256, 0, 256], 1.0)
        mask = cv2.bitwise_or(mask, cv2.inRange(bands, _STRONG, 255))
        grown = cv2.dilate(mask, _MARGIN_KERNEL)
        weak = cv2.inRange(bands, _WEAK, _WEAK)
        mask = cv2.bitwise_or(mask, cv2.bitwise_and(weak, grown))
    return mask


CLIPPED_LEVEL = 250  # a pixel with a channel at or above this (before normalisation) is clipped by the sensor


def clipped_mask(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 mask of the pixels of a BGR image (as the sensor gave it) with a clipped channel."""
    peak = cv2.max(cv2.max(cv2.extractChannel(image, 0), cv2.extractChannel(image, 1)), cv2.extractChannel(image, 2))
    return cv2.inRange(peak, CLIPPED_LEVEL, 255)


def with_clipped_skin(skin: np.ndarray, image: np.ndarray, max_area: float, band: np.ndarray | None = None) -> np.ndarray:
    """``skin`` (H, W uint8 mask of ``image``) plus the clipped regions that touch it or the ``band`` mask.

    A light hand overexposed, or its red channel clipped under a strong warm lamp, has no
    hue left where it clipped: those pixels are skin when they join the skin around them, or
    the band (a hand clipped all over). A clipped region larger than ``max_area`` [px of this
    mask] (a window, a lamp) stays out.
    """
    clipped = clipped_mask(image)
    anchor = skin if band is None else cv2.bitwise_or(skin, band)
    if not cv2.countNonZero(clipped) or not cv2.countNonZero(anchor):
        return skin
    count, labels, stats, _ = cv2.connectedComponentsWithStats(clipped, connectivity=8)
    touching = np.unique(labels[(cv2.dilate(anchor, np.ones((3, 3), np.uint8)) > 0) & (clipped > 0)])
    touching = touching[(touching > 0)]
    touching = touching[stats[touching, cv2.CC_STAT_AREA] <= max_area]
    if not len(touching):
        return skin
    lut = np.zeros(count, np.uint8)
    lut[touching] = 255
    return cv2.bitwise_or(skin, lut[labels])


def chroma_cells(ycrcb_pixels: np.ndarray) -> np.ndarray:
    """(k,) flat skin-table cell of each of (k, 3) YCrCb pixels."""
    pixels = ycrcb_pixels.astype(np.intp)
    return (pixels[:, 1] >> _CHROMA_SHIFT) * CHROMA_BINS + (pixels[:, 2] >> _CHROMA_SHIFT)


def downscaled(image: np.ndarray, factor: int) -> np.ndarray:
    """The image at 1/factor resolution."""
    if factor == 1:
        return image
    height, width = image.shape[:2]
    return cv2.resize(image, (width // factor, height // factor), interpolation=cv2.INTER_LINEAR)


COLOUR_VIEWS: tuple[str, ...] = ("camera", "normalised")
"""How a frame's colours are compared with the learned ones.

"camera": the camera's own colours, with only the drift of its automatic exposure and white
balance during a clip taken out (``CameraDrift``): a participant's skin keeps its colour from
room to room under the same light, whatever the walls. "normalised": each frame normalised by
its estimated neutral (perception.illuminant, grey world): a warm, cool, dim or bright light
maps to the same colours, but a coloured wall tints the estimate.
"""

DRIFT_SMOOTHING = 0.3  # weight of the newest frame in the fast estimate of the frame's mean colour
REFERENCE_SMOOTHING = 1.0 / 600  # weight of the newest frame in the slow reference (about 20 s at 30 fps)


def frame_means(image: np.ndarray) -> np.ndarray:
    """(3,) mean B, G, R of ``image`` (pass a subsampled view: ``image[::8, ::8]``)."""
    means: np.ndarray = np.maximum(np.array(cv2.mean(np.ascontiguousarray(image))[:3]), 1.0)
    return means


def relative_gains(means: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(3,) float32 gains that bring a frame's mean colour back to the reference's (clipped to 0.5..2)."""
    gains: np.ndarray = np.clip(reference / np.maximum(means, 1.0), 0.5, 2.0).astype(np.float32)
    return gains


class CameraDrift:
    """The "camera" view's gains: the drift of automatic exposure and white balance during a clip.

    The frame's mean colour (fast average) is compared with its slow average over about 20 s;
    the gains bring the first back to the second, so changes faster than that are undone while
    the room's own colour (and a different room) is left as it is. ``update(image)`` takes the
    whole BGR frame and returns its (3,) float32 gains.
    """

    def __init__(self, smoothing: float = DRIFT_SMOOTHING, reference_smoothing: float = REFERENCE_SMOOTHING) -> None:
        self.smoothing = float(smoothing)
        self.reference_smoothing = float(reference_smoothing)
        self._fast: np.ndarray | None = None
        self._slow: np.ndarray | None = None

    def reset(self) -> None:
        self._fast = self._slow = None

    def update(self, image: np.ndarray) -> np.ndarray:
        """Fold this frame's mean colour in; returns its (3,) float32 gains."""
        means = frame_means(image[::8, ::8])
        if self._fast is None or self._slow is None:
            self._fast, self._slow = means, means
        else:
            self._fast = (1 - self.smoothing) * self._fast + self.smoothing * means
            self._slow = (1 - self.reference_smoothing) * self._slow + self.reference_smoothing * means
        return relative_gains(self._fast, self._slow)


class WhiteBalance:
    """The gains that bring each frame of a live clip into a colour view (``COLOUR_VIEWS``).

    ``update(image)`` takes the whole BGR frame (it subsamples it itself) and returns the
    frame's (3,) float32 gains; ``reset()`` forgets the running estimate (a new camera).
    """

    def __init__(self, view: str = "normalised") -> None:
        if view not in COLOUR_VIEWS:
            raise ValueError(f"WhiteBalance: view {view!r} is not one of {', '.join(COLOUR_VIEWS)}")
        self.view = view
        self._estimator: ColourNormaliser | CameraDrift = ColourNormaliser() if view == "normalised" else CameraDrift()

    def reset(self) -> None:
        self._estimator.reset()

    def update(self, image: np.ndarray) -> np.ndarray:
        """This frame's (3,) float32 gains (the running estimate folded in)."""
        return self._estimator.update(image)


def clip_gains(images: list[np.ndarray], view: str = "normalised") -> list[np.ndarray]:
    """Gains of frames spread over a clip (calibration samples) in colour ``view``.

    "normalised": each frame on its own; "camera": each relative to the clip's mean colour.
    """
    if view == "normalised":
        return [frame_gains(image) for image in images]
    means = [frame_means(image[::8, ::8]) for image in images]
    if not means:
        return []
    reference = np.mean(means, axis=0)
    return [relative_gains(m, reference) for m in means]


def balanced(image: np.ndarray, gains: np.ndarray | None) -> np.ndarray:
    """``image`` with per-channel ``gains`` applied (saturating); the image itself when gains is None."""
    if gains is None or float(np.abs(gains - 1.0).max()) < 0.002:
        return image  # under half a grey level of change: not worth a pass over the pixels
    return cv2.transform(image, np.diag(gains.astype(np.float32)))
