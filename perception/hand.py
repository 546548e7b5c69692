"""The hand model of III-A: wrist w(t) from the marker, the skin blob nearest it, h(t), f1(t), f2(t).

The band separates two skin regions when the forearm is bare: the hand on one side and the
forearm on the other. Which side is the hand is decided per frame from what calibration
learned (``HandModel.direction``: the way this person holds the hand); without it, the hand
is the blob that does not run on to a frame edge. A frame where the side is unclear, the hand
is cut by the frame edge, or its size is unlike the calibration's is "unsure", with the points
still given for the overlay. Segmentation runs at 1/``downscale`` resolution; every point
returned is in full-image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from perception.fingertips import Point as Point
from perception.fingertips import fingertips
from perception.masks import (  # noqa: F401  (re-exported: the colour types live in perception.masks)
    CHROMA_BINS,
    COLOUR_VIEWS,
    MarkerColour as MarkerColour,
    SkinColour as SkinColour,
    balanced,
    chroma_cells,
    downscaled,
    marker_mask,
    skin_mask,
    clipped_mask,
    with_clipped_skin,
)

STATE_OK = "ok"
STATE_NO_MARKER = "no marker"
STATE_NO_HAND = "no hand"
STATE_UNSURE = "unsure"
STATES: tuple[str, ...] = (STATE_OK, STATE_NO_MARKER, STATE_NO_HAND, STATE_UNSURE)

SIDE_SURE = 0.45  # cos(angle to the learned hand direction) above which the side is clear
SIDE_WRONG = -0.2  # below this the only skin next to the band is the forearm: the hand is out of view
AREA_RANGE = (0.35, 2.8)  # hand area / calibration's median outside this: merged or mostly hidden


@dataclass(frozen=True)
class HandModel:
    """How this person holds the hand, learned from the calibration clip (None: not known)."""

    direction: tuple[float, float] | None = None  # unit vector w -> h in the image
    area_px: float | None = None  # median hand blob area [px^2] at full resolution
    reach_px: float | None = None  # 95th percentile of the farthest outline point from w [px]

    def __post_init__(self) -> None:
        if self.direction is not None:
            x, y = self.direction
            norm = math.hypot(x, y)
            if not (math.isfinite(norm) and norm > 0.5):
                raise ValueError(f"HandModel.direction: {self.direction!r} is not a unit vector")
            object.__setattr__(self, "direction", (float(x / norm), float(y / norm)))
        for name in ("area_px", "reach_px"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"HandModel.{name}: {value!r} must be finite and > 0")


@dataclass(frozen=True)
class SegmentationParams:
    """What segmentation needs to know about one participant and camera."""

    marker: MarkerColour
    skin: SkinColour = SkinColour()
    downscale: int = 4  # find the blobs at 1/downscale resolution, then refine at full resolution
    min_marker_area_px: float = 20.0  # at full resolution
    min_hand_area_px: float = 300.0  # at full resolution
    max_hand_distance: float = 3.0  # with no blob touching the band: nearest skin blob within this many band lengths
    max_hand_to_marker_area: float = 40.0  # without a learned hand area: a larger blob is not a hand
    hand: HandModel = HandModel()
    white_balance: bool = False  # colours are compared on balanced frames (perception.masks.WhiteBalance)
    colours: str = "normalised"  # which balance, one of perception.masks.COLOUR_VIEWS

    def __post_init__(self) -> None:
        if self.downscale not in (1, 2, 3, 4):
            raise ValueError(f"SegmentationParams.downscale: {self.downscale} is not 1, 2, 3 or 4")
        if not (self.min_marker_area_px > 0 and self.min_hand_area_px > 0 and self.max_hand_distance > 0):
            raise ValueError("SegmentationParams: areas and distance must be > 0")
        if self.colours not in COLOUR_VIEWS:
            raise ValueError(f"SegmentationParams.colours: {self.colours!r} is not one of {', '.join(COLOUR_VIEWS)}")


@dataclass(frozen=True)
class HandObservation:
    """The kinematic points of one frame (full-image pixels), or the reason there are none."""

    state: str  # one of STATES
    wrist: Point | None = None
    hand_centre: Point | None = None
    fingertip1: Point | None = None  # tip of the jaw on the fingers' side
    fingertip2: Point | None = None  # tip of the other jaw (the thumb)
    contour: np.ndarray | None = None  # (N, 2) int32
    hand_size_px: float = 0.0  # sqrt of the hand blob's area
    reason: str = ""  # why the frame is unsure or has no hand
    candidates: int = 0  # skin blobs touching the band
    side_cosine: float = float("nan")  # cos(angle between w -> blob and the learned hand direction)


@dataclass(frozen=True)
class BandCandidate:
    """A skin blob touching the band, seen from the wrist (coarse image)."""

    direction: tuple[float, float]  # unit vector wrist -> blob centroid
    area_px: float  # [px^2] full resolution
    touches_edge: bool  # the blob reaches the frame edge


@dataclass
class _Coarse:
    """The coarse segmentation of one frame."""

    small: np.ndarray
    marker_labels: np.ndarray
    marker_id: int
    marker_stats: np.ndarray
    wrist_small: np.ndarray  # (2,) marker centroid [coarse px]
    skin_labels: np.ndarray | None = None
    skin_stats: np.ndarray | None = None
    skin_centroids: np.ndarray | None = None
    touching: np.ndarray | None = None  # ids of skin blobs touching the band


def _coarse(image: np.ndarray, params: SegmentationParams, gains: np.ndarray | None) -> _Coarse | None:
    """Marker and skin blobs at 1/downscale resolution; None when no marker is found."""
    factor = params.downscale
    raw_small = downscaled(image, factor)
    small = balanced(raw_small, gains)
    markers = marker_mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), params.marker)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(markers, connectivity=8)
    if count <= 1:
        return None
    skin = skin_mask(cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb), params.skin)
    max_hand = (4.0 * params.hand.area_px if params.hand.area_px else 0.05 * image.shape[0] * image.shape[1]) / (factor * factor)
    skin = cv2.medianBlur(with_clipped_skin(skin, raw_small, max_hand), 3)
    best = _band_blob(stats, skin, params.min_marker_area_px / (factor * factor))
    if best is None:
        return None
    coarse = _Coarse(small, labels, best, stats[best].copy(), centroids[best].copy())
    x, y, w, h = (int(v) for v in stats[best, :4])
    height, width = skin.shape
    x0, y0, x1, y1 = max(0, x - 3), max(0, y - 3), min(width, x + w + 3), min(height, y + h + 3)
    band = (labels[y0:y1, x0:x1] == best).astype(np.uint8)
    rim = cv2.dilate(band, np.ones((3, 3), np.uint8))
    skin[y0:y1, x0:x1][rim > 0] = 0  # the band and its blurred edge separate hand from forearm
    count, skin_labels, skin_stats, skin_centroids = cv2.connectedComponentsWithStats(skin, connectivity=8)
    coarse.skin_labels, coarse.skin_stats, coarse.skin_centroids = skin_labels, skin_stats, skin_centroids
    ring = cv2.dilate(rim, np.ones((5, 5), np.uint8)) > 0
    touching = np.unique(skin_labels[y0:y1, x0:x1][ring])
    coarse.touching = touching[touching > 0]
    return coarse


BAND_CANDIDATES = 3  # largest marker-coloured blobs weighed as the band


def _band_blob(stats: np.ndarray, skin: np.ndarray, min_area: float) -> int | None:
    """The band among the largest marker-coloured blobs: the one with skin around it (the hand, the arm)."""
    order: np.ndarray | list[int] = 1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA])[:BAND_CANDIDATES]
    order = [int(b) for b in order if stats[b, cv2.CC_STAT_AREA] >= min_area]
    if len(order) <= 1:
        return order[0] if order else None
    height, width = skin.shape
    best, best_score = order[0], -1.0
    for blob in order:
        x, y, w, h = (int(v) for v in stats[blob, :4])
        x0, y0, x1, y1 = max(0, x - 3), max(0, y - 3), min(width, x + w + 3), min(height, y + h + 3)
        ring = float(np.count_nonzero(skin[y0:y1, x0:x1])) / max(1, (x1 - x0) * (y1 - y0) - w * h)
        score = ring + 1e-4 * float(stats[blob, cv2.CC_STAT_AREA]) / float(stats[order[0], cv2.CC_STAT_AREA])
        if score > best_score:
            best, best_score = blob, score
    return best


def _touches_edge(stats: np.ndarray, shape: tuple[int, ...]) -> bool:
    x, y, w, h = (int(v) for v in stats[:4])
    return x <= 0 or y <= 0 or x + w >= shape[1] or y + h >= shape[0]


def band_candidates(image: np.ndarray, params: SegmentationParams, gains: np.ndarray | None = None) -> list[BandCandidate]:
    """Every skin blob touching the band (calibration learns the hand side from these)."""
    coarse = _coarse(image, params, gains)
    if coarse is None or coarse.touching is None:
        return []
    area_scale = params.downscale ** 2
    result = []
    assert coarse.skin_stats is not None and coarse.skin_centroids is not None  # set with touching
    for blob in coarse.touching:
        stats = coarse.skin_stats[blob]
        if stats[cv2.CC_STAT_AREA] * area_scale < 0.5 * params.min_hand_area_px:
            continue
        vector = coarse.skin_centroids[blob] - coarse.wrist_small
        norm = float(np.hypot(*vector))
        if norm < 1e-6:
            continue
        result.append(BandCandidate((float(vector[0] / norm), float(vector[1] / norm)),
                                    float(stats[cv2.CC_STAT_AREA] * area_scale), _touches_edge(stats, coarse.small.shape)))
    return result


def locate_hand(image: np.ndarray, params: SegmentationParams, gains: np.ndarray | None = None) -> HandObservation:
    """Find w, h, f1, f2 and the hand contour in a BGR image (III-A); never raises on content.

    ``gains`` are the white-balance gains (perception.masks.WhiteBalance) when
    ``params.white_balance`` is set; colours are compared on the balanced image.
    """
    factor = params.downscale
    coarse = _coarse(image, params, gains if params.white_balance else None)
    if coarse is None:
        return HandObservation(STATE_NO_MARKER)
    gains = gains if params.white_balance else None
    wrist_guess = _full(coarse.wrist_small, factor)
    stats, centroids = coarse.skin_stats, coarse.skin_centroids
    assert stats is not None and centroids is not None and coarse.touching is not None
    if len(stats) <= 1:
        return HandObservation(STATE_NO_HAND, wrist=wrist_guess, reason="no skin")
    area_scale = factor * factor
    marker_area = float(coarse.marker_stats[cv2.CC_STAT_AREA])
    max_area = (4.0 * params.hand.area_px / area_scale if params.hand.area_px else
                params.max_hand_to_marker_area * marker_area)
    areas = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    candidates = [int(b) for b in coarse.touching if areas[b] * area_scale >= 0.5 * params.min_hand_area_px]
    if not candidates:
        nearest = _nearest_blob(coarse, params, max_area)
        if nearest is None:
            return HandObservation(STATE_NO_HAND, wrist=wrist_guess, reason="no skin next to the band")
        candidates = [nearest]
    hand, cosine, reason = _choose_side(coarse, candidates, params.hand.direction)
    if hand is None:  # only the forearm touches the band: the hand may sit beyond a watch or bracelet
        nearest = _nearest_blob(coarse, params, max_area, side_only=True)
        if nearest is not None:
            hand, cosine, reason = nearest, float("nan"), ""
    if hand is None:
        return HandObservation(STATE_NO_HAND, wrist=wrist_guess, reason=reason, candidates=len(candidates),
                               side_cosine=cosine)
    wrist = _wrist_near(image, coarse, hand, params, gains)
    outline = _fine_hand_outline(image, coarse, hand, params, wrist, gains)
    if outline is None:
        return HandObservation(STATE_NO_HAND, wrist=wrist, reason="no skin at full resolution")
    contour, area, centroid, at_edge = outline
    if area < params.min_hand_area_px:
        return HandObservation(STATE_NO_HAND, wrist=wrist, reason="hand too small", candidates=len(candidates))
    tip1, tip2 = fingertips(contour.astype(np.float64), np.array(wrist), np.array(centroid))
    state = STATE_OK
    if reason:
        state = STATE_UNSURE
    elif at_edge:
        state, reason = STATE_UNSURE, "hand at the frame edge"
    elif params.hand.area_px and not AREA_RANGE[0] <= area / params.hand.area_px <= AREA_RANGE[1]:
        state, reason = STATE_UNSURE, "hand size unlike the calibration"
    return HandObservation(state, wrist=wrist, hand_centre=centroid, fingertip1=tip1, fingertip2=tip2, contour=contour,
                           hand_size_px=math.sqrt(area), reason=reason, candidates=len(candidates), side_cosine=cosine)


def _full(point: np.ndarray, factor: int) -> Point:
    return ((float(point[0]) + 0.5) * factor - 0.5, (float(point[1]) + 0.5) * factor - 0.5)


def _nearest_blob(coarse: _Coarse, params: SegmentationParams, max_area: float, side_only: bool = False) -> int | None:
    """With no blob touching the band: the skin blob nearest the wrist within reach, if any.

    ``side_only``: only blobs on the learned hand side (a watch or bracelet between band and
    hand leaves only the forearm touching the band).
    """
    stats, wrist = coarse.skin_stats, coarse.wrist_small
    assert stats is not None and coarse.skin_centroids is not None
    left, top = stats[1:, 0].astype(np.float64), stats[1:, 1].astype(np.float64)
    right, bottom = left + stats[1:, 2] - 1, top + stats[1:, 3] - 1
    dx = np.maximum(0.0, np.maximum(left - wrist[0], wrist[0] - right))
    dy = np.maximum(0.0, np.maximum(top - wrist[1], wrist[1] - bottom))
    distance = np.hypot(dx, dy)
    marker_length = math.hypot(coarse.marker_stats[2], coarse.marker_stats[3])
    areas = stats[1:, cv2.CC_STAT_AREA]
    eligible = ((areas * params.downscale ** 2 >= 0.5 * params.min_hand_area_px) & (areas <= max_area)
                & (distance <= min(params.max_hand_distance, 1.0) * marker_length))  # a hand is attached to its wrist
    if side_only and params.hand.direction is not None:
        vectors = coarse.skin_centroids[1:] - wrist  # (k, 2)
        cosines = (vectors @ np.array(params.hand.direction)) / np.maximum(np.hypot(vectors[:, 0], vectors[:, 1]), 1e-6)
        eligible &= cosines >= SIDE_SURE
    if not eligible.any():
        return None
    return 1 + int(np.argmin(np.where(eligible, distance - 1e-6 * areas, np.inf)))


def _choose_side(coarse: _Coarse, candidates: list[int], direction: tuple[float, float] | None) -> tuple[int | None, float, str]:
    """(blob, cosine to the learned direction, reason if unsure) of the hand among blobs at the band."""
    stats, centroids = coarse.skin_stats, coarse.skin_centroids
    assert stats is not None and centroids is not None
    vectors = centroids[candidates] - coarse.wrist_small  # (k, 2)
    norms = np.maximum(np.hypot(vectors[:, 0], vectors[:, 1]), 1e-6)
    areas = stats[candidates, cv2.CC_STAT_AREA].astype(np.float64)
    if direction is None:
        # no calibration yet: the forearm runs on to a frame edge, the hand ends inside the frame
        edge = np.array([_touches_edge(stats[b], coarse.small.shape) for b in candidates])
        order = np.lexsort((-areas, edge))  # not at an edge first, then the largest
        best = int(order[0])
        unsure = "hand side unclear" if len(candidates) > 1 and edge.all() else ""
        return candidates[best], float("nan"), unsure
    cosines = (vectors @ np.array(direction)) / norms  # (k,)
    sure = cosines >= SIDE_SURE
    if sure.any():
        best = int(np.argmax(np.where(sure, areas, -1.0)))
        return candidates[best], float(cosines[best]), ""
    best = int(np.argmax(cosines))
    if cosines[best] < SIDE_WRONG:
        return None, float(cosines[best]), "only the forearm is next to the band"
    return candidates[best], float(cosines[best]), "hand side unclear"


def _roi(box: np.ndarray, factor: int, shape: tuple[int, ...], margin: int) -> tuple[int, int, int, int]:
    """Full-resolution (x0, y0, x1, y1) of a coarse (x, y, w, h) box grown by ``margin`` px."""
    x, y, w, h = (int(v) for v in box)
    x0, y0 = max(0, x * factor - margin), max(0, y * factor - margin)
    x1, y1 = min(shape[1], (x + w) * factor + margin), min(shape[0], (y + h) * factor + margin)
    return x0, y0, x1, y1


def _wrist_near(image: np.ndarray, coarse: _Coarse, hand: int, params: SegmentationParams,
                gains: np.ndarray | None) -> Point:
    """w: the centroid [px] of the band's pixels next to the hand (a sleeve of the band's colour is not the wrist)."""
    factor = params.downscale
    stats = coarse.marker_stats
    mx, my, mw, mh = (int(v) for v in stats[:4])
    hx, hy, hw, hh = (int(v) for v in coarse.skin_stats[hand, :4])  # type: ignore[index]
    x0, y0 = max(0, min(mx, hx) - 2), max(0, min(my, hy) - 2)
    x1, y1 = min(coarse.small.shape[1], max(mx + mw, hx + hw) + 2), min(coarse.small.shape[0], max(my + mh, hy + hh) + 2)
    band = coarse.marker_labels[y0:y1, x0:x1] == coarse.marker_id
    not_hand = (coarse.skin_labels[y0:y1, x0:x1] != hand).astype(np.uint8)  # type: ignore[index]
    distance = cv2.distanceTransform(not_hand, cv2.DIST_L2, 3)
    ys, xs = np.nonzero(band)
    if len(xs) == 0:
        return _full(coarse.wrist_small, factor)
    # the band's thickness: its extent across its long axis (a uniform strip is sqrt(12) standard deviations wide)
    moments = cv2.moments(band.astype(np.uint8), binaryImage=True)
    m00 = max(moments["m00"], 1.0)
    a, b, c = moments["mu20"] / m00, moments["mu11"] / m00, moments["mu02"] / m00
    smallest = 0.5 * (a + c) - math.sqrt(max(0.0, 0.25 * (a - c) ** 2 + b * b))
    thickness = math.sqrt(12.0 * max(smallest, 0.25))
    near = distance[ys, xs] <= 1.3 * thickness + 1.5
    if near.sum() < 2:
        near = np.ones(len(xs), bool)
    cx, cy = float(xs[near].mean()) + x0, float(ys[near].mean()) + y0
    # refine at full resolution: band pixels in the same part of the band
    gx0, gy0 = int(xs[near].min()) + x0, int(ys[near].min()) + y0
    box = np.array([gx0, gy0, int(xs[near].max()) + x0 - gx0 + 1, int(ys[near].max()) + y0 - gy0 + 1])
    fx0, fy0, fx1, fy1 = _roi(box, factor, image.shape, factor)
    patch = balanced(image[fy0:fy1, fx0:fx1], gains)
    mask = marker_mask(cv2.cvtColor(patch, cv2.COLOR_BGR2HSV), params.marker)
    moments = cv2.moments(mask, binaryImage=True)
    if moments["m00"] < 1:
        return _full(np.array([cx, cy]), factor)
    return (fx0 + moments["m10"] / moments["m00"], fy0 + moments["m01"] / moments["m00"])


def _fine_hand_outline(image: np.ndarray, coarse: _Coarse, hand: int, params: SegmentationParams, wrist: Point,
                       gains: np.ndarray | None) -> tuple[np.ndarray, float, Point, bool] | None:
    """(contour (N, 2) int32, area [px^2], centroid, touches the frame edge) of the hand at full resolution.

    Only skin inside the coarse hand blob (grown by one coarse pixel) counts, so the forearm
    across the band and skin-coloured things beside the hand stay out; with a learned reach,
    so does skin farther from the wrist than the hand ever reaches.
    """
    factor = params.downscale
    box = coarse.skin_stats[hand, :4]  # type: ignore[index]
    x0, y0, x1, y1 = _roi(box, factor, image.shape, factor)
    patch = balanced(image[y0:y1, x0:x1], gains)
    mask = skin_mask(cv2.cvtColor(patch, cv2.COLOR_BGR2YCrCb), params.skin)
    mask |= clipped_mask(np.ascontiguousarray(image[y0:y1, x0:x1]))  # no hue left, but inside the coarse hand (gated below)
    bx, by, bw, bh = (int(v) for v in box)
    gate_small = (coarse.skin_labels[max(0, by - 1) : by + bh + 1, max(0, bx - 1) : bx + bw + 1] == hand).astype(np.uint8)  # type: ignore[index]
    gate_small = cv2.dilate(gate_small, np.ones((3, 3), np.uint8))
    gate = cv2.resize(gate_small, None, fx=factor, fy=factor, interpolation=cv2.INTER_NEAREST)
    gx0, gy0 = max(0, bx - 1) * factor, max(0, by - 1) * factor
    canvas = np.zeros_like(mask)
    ox0, oy0 = max(gx0, x0), max(gy0, y0)
    ox1, oy1 = min(gx0 + gate.shape[1], x1), min(gy0 + gate.shape[0], y1)
    if ox1 <= ox0 or oy1 <= oy0:
        return None
    canvas[oy0 - y0 : oy1 - y0, ox0 - x0 : ox1 - x0] = gate[oy0 - gy0 : oy1 - gy0, ox0 - gx0 : ox1 - gx0]
    mask &= canvas * 255
    markers = marker_mask(cv2.cvtColor(patch, cv2.COLOR_BGR2HSV), params.marker)
    mask[cv2.dilate(markers, np.ones((3, 3), np.uint8)) > 0] = 0
    if params.hand.reach_px:
        limit = np.zeros_like(mask)
        cv2.circle(limit, (int(round(wrist[0] - x0)), int(round(wrist[1] - y0))), int(1.35 * params.hand.reach_px), 255, -1)
        mask &= limit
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
    points = best.reshape(-1, 2) + (x0, y0)
    height, width = image.shape[:2]
    at_edge = bool(points[:, 0].min() <= 1 or points[:, 1].min() <= 1 or points[:, 0].max() >= width - 2
                   or points[:, 1].max() >= height - 2)
    return points.astype(np.int32), float(best_moments["m00"]), centroid, at_edge
