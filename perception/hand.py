"""The hand model of III-A: wrist w(t) from the marker, the skin blob nearest it, h(t), f1(t), f2(t).

Segmentation runs on the image downscaled by ``SegmentationParams.downscale`` (speed); every
point returned is in full-image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

STATE_OK = "ok"
STATE_NO_MARKER = "no marker"
STATE_NO_HAND = "no hand"
STATES: tuple[str, str, str] = (STATE_OK, STATE_NO_MARKER, STATE_NO_HAND)

Point = tuple[float, float]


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
        for lo, hi in ((low, high),) if 0 <= low and high <= 179 else _wrapped(low, high):
            boxes.append((np.array([lo, s_min, v_min], np.float64), np.array([hi, 255, 255], np.float64)))
        return boxes


def _wrapped(low: float, high: float) -> tuple[tuple[float, float], tuple[float, float]]:
    if low < 0:
        return ((0.0, high), (180.0 + low, 179.0))
    return ((low, 179.0), (0.0, high - 180.0))


CHROMA_BINS = 32  # skin table resolution over (Cr, Cb): 8 levels a bin
_CHROMA_SHIFT = 3


@dataclass(frozen=True)
class SkinColour:
    """Skin in YCrCb: luma at least ``low[0]`` and chroma in the box ``low..high``, or, when
    ``table`` is given, chroma in the table's cells (CHROMA_BINS rows of Cr, each a string of
    CHROMA_BINS "0"/"1" over Cb), fitted to one participant's hand and camera.
    """

    low: tuple[float, float, float] = (30.0, 133.0, 77.0)
    high: tuple[float, float, float] = (255.0, 180.0, 130.0)
    table: tuple[str, ...] | None = None
    _lut: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.low) != 3 or len(self.high) != 3:
            raise ValueError("SkinColour: low and high need 3 values (Y, Cr, Cb)")
        if not all(math.isfinite(v) and 0 <= v <= 255 for v in (*self.low, *self.high)):
            raise ValueError("SkinColour: values must be finite and in 0..255")
        if any(lo > hi for lo, hi in zip(self.low, self.high)):
            raise ValueError("SkinColour: low must not exceed high")
        if self.table is not None:
            rows = tuple(self.table)
            if len(rows) != CHROMA_BINS or any(
                not isinstance(row, str) or len(row) != CHROMA_BINS or set(row) - {"0", "1"} for row in rows
            ):
                raise ValueError(f"SkinColour: table must be {CHROMA_BINS} strings of {CHROMA_BINS} '0'/'1'")
            lut = np.array([[255 if c == "1" else 0 for c in row] for row in rows], np.uint8).ravel()
            object.__setattr__(self, "table", rows)
            object.__setattr__(self, "_lut", lut)


@dataclass(frozen=True)
class SegmentationParams:
    """What segmentation needs to know about one participant and camera."""

    marker: MarkerColour
    skin: SkinColour = SkinColour()
    downscale: int = 4  # find the blobs at 1/downscale resolution, then refine at full resolution
    min_marker_area_px: float = 20.0  # at full resolution
    min_hand_area_px: float = 300.0  # at full resolution
    max_hand_distance: float = 3.0  # nearest skin blob must be within this many marker lengths
    max_hand_to_marker_area: float = 40.0  # a skin blob larger than this many markers is not a hand

    def __post_init__(self) -> None:
        if self.downscale not in (1, 2, 3, 4):
            raise ValueError(f"SegmentationParams.downscale: {self.downscale} is not 1, 2, 3 or 4")
        if not (self.min_marker_area_px > 0 and self.min_hand_area_px > 0 and self.max_hand_distance > 0):
            raise ValueError("SegmentationParams: areas and distance must be > 0")


@dataclass(frozen=True)
class HandObservation:
    """The kinematic points of one frame (full-image pixels), or the reason there are none."""

    state: str  # "ok", "no marker", "no hand"
    wrist: Point | None = None
    hand_centre: Point | None = None
    fingertip1: Point | None = None  # tip of the longer jaw (the fingers)
    fingertip2: Point | None = None  # tip of the other jaw (the thumb)
    contour: np.ndarray | None = None  # (N, 2) int32
    hand_size_px: float = 0.0  # sqrt of the hand blob's area


def marker_mask(hsv: np.ndarray, marker: MarkerColour) -> np.ndarray:
    """Binary (H, W) uint8 mask of marker-coloured pixels of an HSV image."""
    boxes = marker.ranges()
    mask = cv2.inRange(hsv, boxes[0][0], boxes[0][1])
    for low, high in boxes[1:]:
        mask |= cv2.inRange(hsv, low, high)
    return mask


def skin_mask(ycrcb: np.ndarray, skin: SkinColour) -> np.ndarray:
    """Binary (H, W) uint8 mask of skin-coloured pixels of a YCrCb image."""
    if skin._lut is None:
        return cv2.inRange(ycrcb, np.array(skin.low, np.float64), np.array(skin.high, np.float64))
    chroma = (ycrcb[..., 1] >> _CHROMA_SHIFT).astype(np.intp) * CHROMA_BINS + (ycrcb[..., 2] >> _CHROMA_SHIFT)
    mask = skin._lut[chroma]
    mask[ycrcb[..., 0] < skin.low[0]] = 0
    return mask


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


def locate_hand(image: np.ndarray, params: SegmentationParams) -> HandObservation:
    """Find w, h, f1, f2 and the hand contour in a BGR image (III-A); never raises on content.

    Coarse: marker and skin blobs on the image at 1/downscale resolution; the marker is the
    largest marker-coloured blob, the hand the skin blob nearest to it. Fine: the points and
    the contour come from the full-resolution pixels around those two blobs.
    """
    factor = params.downscale
    small = downscaled(image, factor)
    area_scale = factor * factor
    markers = marker_mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), params.marker)
    count, _, stats, centroids = cv2.connectedComponentsWithStats(markers, connectivity=8)
    if count <= 1:
        return HandObservation(STATE_NO_MARKER)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] * area_scale < params.min_marker_area_px:
        return HandObservation(STATE_NO_MARKER)
    marker_box = stats[best, :4].copy()
    stats_marker_area = stats[best, cv2.CC_STAT_AREA]
    wrist_small = centroids[best]
    marker_length = math.hypot(marker_box[2], marker_box[3])
    wrist = _refine_marker(image, marker_box, factor, params.marker, wrist_small)

    skin = cv2.medianBlur(skin_mask(cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb), params.skin), 3)  # speckle and holes
    count, _, stats, _ = cv2.connectedComponentsWithStats(skin, connectivity=8)
    if count <= 1:
        return HandObservation(STATE_NO_HAND, wrist=wrist)
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
    left = stats[1:, cv2.CC_STAT_LEFT].astype(np.float64)
    top = stats[1:, cv2.CC_STAT_TOP].astype(np.float64)
    right = left + stats[1:, cv2.CC_STAT_WIDTH] - 1
    bottom = top + stats[1:, cv2.CC_STAT_HEIGHT] - 1
    dx = np.maximum(0.0, np.maximum(left - wrist_small[0], wrist_small[0] - right))
    dy = np.maximum(0.0, np.maximum(top - wrist_small[1], wrist_small[1] - bottom))
    distance = np.hypot(dx, dy)  # from the wrist to each blob's bounding box [coarse px]
    marker_area = float(stats_marker_area)
    eligible = (
        (areas * area_scale >= params.min_hand_area_px * 0.5)
        & (areas <= params.max_hand_to_marker_area * marker_area)  # not the wall or a table
        & (distance <= params.max_hand_distance * marker_length)
    )
    if not eligible.any():
        return HandObservation(STATE_NO_HAND, wrist=wrist)
    hand = 1 + int(np.argmin(np.where(eligible, distance - 1e-6 * areas, np.inf)))
    outline = _fine_hand_outline(image, stats[hand, :4], factor, params.skin)
    if outline is None:
        return HandObservation(STATE_NO_HAND, wrist=wrist)
    contour, area, centroid = outline
    if area < params.min_hand_area_px:
        return HandObservation(STATE_NO_HAND, wrist=wrist)
    tip1, tip2 = fingertips(contour.astype(np.float64), np.array(wrist), np.array(centroid))
    return HandObservation(
        STATE_OK,
        wrist=wrist,
        hand_centre=centroid,
        fingertip1=tip1,
        fingertip2=tip2,
        contour=contour,
        hand_size_px=math.sqrt(area),
    )


def _roi(box: np.ndarray, factor: int, shape: tuple[int, ...], margin: int) -> tuple[int, int, int, int]:
    """Full-resolution (x0, y0, x1, y1) of a coarse (x, y, w, h) box grown by ``margin`` px."""
    x, y, w, h = (int(v) for v in box)
    x0, y0 = max(0, x * factor - margin), max(0, y * factor - margin)
    x1, y1 = min(shape[1], (x + w) * factor + margin), min(shape[0], (y + h) * factor + margin)
    return x0, y0, x1, y1


def _refine_marker(image: np.ndarray, box: np.ndarray, factor: int, marker: MarkerColour,
                   coarse: np.ndarray) -> Point:
    """Centroid [px] of the marker pixels at full resolution inside the coarse blob's box."""
    x0, y0, x1, y1 = _roi(box, factor, image.shape, factor)
    mask = marker_mask(cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2HSV), marker)
    moments = cv2.moments(mask, binaryImage=True)
    if moments["m00"] < 1:
        return ((coarse[0] + 0.5) * factor - 0.5, (coarse[1] + 0.5) * factor - 0.5)
    return (x0 + moments["m10"] / moments["m00"], y0 + moments["m01"] / moments["m00"])


def _fine_hand_outline(image: np.ndarray, box: np.ndarray, factor: int,
                       skin: SkinColour) -> tuple[np.ndarray, float, Point] | None:
    """(contour (N, 2) int32, area [px^2], centroid) of the largest full-res skin blob in the box."""
    x0, y0, x1, y1 = _roi(box, factor, image.shape, 2 * factor)
    mask = skin_mask(cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2YCrCb), skin)
    mask = cv2.medianBlur(mask, 5)  # removes noise speckles and fills pinholes of a washed-out hand
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    best, best_moments = None, None
    for contour in contours:
        moments = cv2.moments(contour)
        if best_moments is None or moments["m00"] > best_moments["m00"]:
            best, best_moments = contour, moments
    assert best is not None and best_moments is not None
    if best_moments["m00"] <= 0:
        return None
    centroid = (x0 + best_moments["m10"] / best_moments["m00"], y0 + best_moments["m01"] / best_moments["m00"])
    return (best.reshape(-1, 2) + (x0, y0)).astype(np.int32), float(best_moments["m00"]), centroid


def fingertips(contour: np.ndarray, wrist: np.ndarray, centre: np.ndarray) -> tuple[Point, Point]:
    """f1, f2: the tips of the two jaws of the shadow-puppet hand (III-A, Fig. 1a).

    Along the contour, the distance from the wrist has its highest peak at the tip of the
    longer jaw; walking down that peak on both sides ends at the wrist on one side and at the
    corner of the mouth on the other; the highest point beyond is the other jaw's tip. f1 is
    the tip on the side of the axis w -> h where the fingers are for a right hand pointing
    right (image y down), f2 the other; with no second peak (a fist), f2 = f1.
    """
    relative = contour - wrist  # (N, 2)
    distance = np.sqrt(np.einsum("ij,ij->i", relative, relative))  # (N,)
    count = len(distance)
    if count < 8:
        first = int(np.argmax(distance))
        point = (float(contour[first, 0]), float(contour[first, 1]))
        return point, point
    half = max(1, count // 80)
    kernel = np.full(2 * half + 1, 1.0 / (2 * half + 1))
    smooth = np.convolve(np.concatenate([distance[-half:], distance, distance[:half]]), kernel, "valid")  # (N,)
    first = int(np.argmax(smooth))
    steps = np.arange(count)
    forward = smooth[(first + steps) % count]
    backward = smooth[(first - steps) % count]
    tolerance = max(1.5, 0.04 * float(smooth[first]))  # [px] a rise smaller than this is staircase or noise
    end_forward = _descent_length(forward, tolerance)
    end_backward = _descent_length(backward, tolerance)
    tip1 = (float(contour[first, 0]), float(contour[first, 1]))
    if end_forward + end_backward >= count - 2:
        # no rise above the tolerance (a closed mouth): the thumb is the biggest bump below it,
        # so f2 does not flip between the thumb and f1 as codec or sensor noise nudges the bump
        second = _largest_bump(forward, backward, first, count, 0.15 * tolerance)
        if second is None:
            return tip1, tip1
    else:
        beyond = (first + np.arange(end_forward, count - end_backward)) % count
        second = int(beyond[np.argmax(smooth[beyond])])
    tip2 = (float(contour[second, 0]), float(contour[second, 1]))
    # name the jaws by side of the hand axis w -> h, not by length, so they never swap
    axis = centre - wrist
    across_first = axis[0] * relative[first, 1] - axis[1] * relative[first, 0]
    across_second = axis[0] * relative[second, 1] - axis[1] * relative[second, 0]
    return (tip1, tip2) if across_first <= across_second else (tip2, tip1)


def _largest_bump(forward: np.ndarray, backward: np.ndarray, first: int, count: int, minimum: float) -> int | None:
    """Contour index of the top of the largest rise (>= ``minimum`` [px]) along either descent from f1."""
    best, best_rise = None, minimum
    for whole, sign in ((forward, 1), (backward, -1)):
        profile = whole[: int(np.argmin(whole)) + 1]  # f1 down to the wrist on this side
        rise = profile - np.minimum.accumulate(profile)  # height above the lowest point so far [px]
        rise[: max(2, count // 40)] = 0.0  # the peak's own shoulder
        top = int(np.argmax(rise))
        if rise[top] > best_rise:
            # climb to the bump's top: the highest point before the profile falls below its foot again
            foot = profile[top] - rise[top]
            after = np.flatnonzero(profile[top:] < foot + 0.5 * rise[top])
            stop = top + (int(after[0]) if len(after) else len(profile) - top)
            peak = top + int(np.argmax(profile[top:stop]))
            best, best_rise = (first + sign * peak) % count, float(rise[top])
    return best


def _descent_length(profile: np.ndarray, tolerance: float) -> int:
    """Steps from profile[0] (a peak) to the lowest point before the profile rises by ``tolerance``."""
    lowest = np.minimum.accumulate(profile)
    rising = profile - lowest > tolerance
    if not rising.any():
        return len(profile) - 1
    end = int(np.argmax(rising))
    return int(np.argmin(profile[:end]))
