"""Finding a participant's marker and skin colours: picked from a frame, or automatically."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from perception.exceptions import CalibrationError
from perception.hand import SegmentationParams, _coarse
from perception.masks import CHROMA_BINS, CLIPPED_LEVEL, LUMA_BINS, MarkerColour, SkinColour, balanced, chroma_cells, downscaled, marker_mask

AUTO_SATURATION_MIN = 170  # a marker is more saturated than skin (<= about 0.6 * 255) and most backgrounds
AUTO_SATURATION_FALLBACKS = (140, 115)  # tried in turn when no colour that saturated is in most frames (bright light washes a band out)
AUTO_VALUE_MIN = 60
SKIN_SPREAD_CELLS = 0.8  # std [table cells] of the blur of the hand's chroma histogram
MARKER_HUE_CANDIDATES = 3  # strongest saturated hues weighed as the band
BAND_MIN_SHARE = 0.0005  # a (luma bin, chroma cell) holds at least this share of the hand's pixels to be a skin band
BAND_WIDEN_BINS = 3  # [luma bins] a band grows each way into luma the background all but lacks
BAND_ABSENT_SHARE = 0.0005  # "all but lacks": below this share of the background's pixels
BAND_COVER = 0.9  # a band holds at least this share of the hand's pixels of its cell, or is not kept
BAND_HOLD = 0.01  # and at least this share of all the hand's pixels: fewer only move the outline's edge about
BAND_APART = 0.1  # and at most this share of the background's pixels of its cell: their brightness is another
SKIN_HUE_FLOOR = 0.1  # a candidate band's score scales with this plus the share of its pixels that are not skin-coloured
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


def find_marker_colour(frames: Sequence[np.ndarray], gains: Sequence[np.ndarray | None] | None = None) -> MarkerColour:
    """The dominant saturated hue of the frames: the wrist band (III-A).

    ``gains`` are each frame's white-balance gains (None: the frames as they are). The band is
    looked for among strongly saturated pixels first; bright light or overexposure washes a band
    out, so when no such colour is in most frames, less saturated ones are tried in turn
    (AUTO_SATURATION_FALLBACKS), the candidates still scored against skin. Raises
    CalibrationError when even those are missing.
    """
    gains = list(gains) if gains is not None else [None] * len(frames)
    pixels = [cv2.cvtColor(balanced(downscaled(image, 4), gain), cv2.COLOR_BGR2HSV).reshape(-1, 3)
              for image, gain in zip(frames, gains)]
    for saturation_min in (AUTO_SATURATION_MIN, *AUTO_SATURATION_FALLBACKS):
        found = _saturated_band(frames, gains, pixels, saturation_min)
        if found is not None:
            return found
    raise CalibrationError("no marker found: no strongly saturated colour in the calibration frames")


def _saturated_band(frames: Sequence[np.ndarray], gains: Sequence[np.ndarray | None], pixels: Sequence[np.ndarray],
                    saturation_min: int) -> MarkerColour | None:
    """The band among pixels at least ``saturation_min`` saturated, or None when most frames have none."""
    histogram = np.zeros(180)
    saturations: list[np.ndarray] = []
    values: list[np.ndarray] = []
    hues: list[np.ndarray] = []
    for hsv in pixels:
        keep = (hsv[:, 1] >= saturation_min) & (hsv[:, 2] >= AUTO_VALUE_MIN)
        selected = hsv[keep]
        excess = selected[:, 1].astype(np.float64) - (saturation_min - 10)
        frame_histogram = np.bincount(selected[:, 0], weights=excess * excess, minlength=180)[:180]  # favour the most saturated
        histogram += frame_histogram / max(1.0, float(frame_histogram.sum()))  # each frame one vote: the band is in most
        hues.append(selected[:, 0])
        saturations.append(selected[:, 1])
        values.append(selected[:, 2])
    if histogram.sum() < 0.5 * len(pixels):
        return None
    kernel = np.array([1, 2, 3, 2, 1], float)
    smooth = np.convolve(np.concatenate([histogram[-2:], histogram, histogram[:2]]), kernel, "valid")
    all_hues = np.concatenate(hues).astype(np.float64)
    all_saturations, all_values = np.concatenate(saturations), np.concatenate(values)
    best, best_score = None, -1.0
    remaining = smooth.copy()
    for _ in range(MARKER_HUE_CANDIDATES):  # the strongest hues; a band is small and not skin, a table or a wall is not
        peak = float(np.argmax(remaining))
        if remaining[int(peak)] <= 0.05 * smooth.max():
            break
        remaining[np.abs((np.arange(180) - int(peak) + 90) % 180 - 90) <= 10] = 0.0  # the next candidate is another hue
        near = np.abs(((all_hues - peak + 90) % 180) - 90) <= 6
        if not near.any():
            continue
        candidate = MarkerColour(hue=_circular_mean_hue(all_hues[near]),
                                 saturation_min=max(80.0, 0.55 * float(np.median(all_saturations[near]))),
                                 value_min=max(35.0, 0.4 * float(np.median(all_values[near]))))
        fraction, skin_share = _largest_blob_fraction(frames, candidate, gains)
        score = float(smooth[int(peak)]) / (1.0 + 40.0 * fraction) * (1.0 + SKIN_HUE_FLOOR - skin_share)
        if score > best_score:
            best, best_score = candidate, score
    return best


def _largest_blob_fraction(frames: Sequence[np.ndarray], marker: MarkerColour,
                           gains: Sequence[np.ndarray | None]) -> tuple[float, float]:
    """Medians over the frames of the largest ``marker``-coloured blob's share of the frame and of
    the share of that blob's own pixels that are skin-coloured (LOOSE_SKIN).

    A bare forearm and hand made very saturated by a coloured room (grey-world pushes a light
    room's complementary colour into the skin) pass for a saturated hue; the band is a
    saturated colour that is not skin, so a candidate that is itself skin-coloured is not it.
    """
    fractions, skin_shares = [], []
    for image, gain in list(zip(frames, gains))[:: max(1, len(frames) // 10)]:
        small = balanced(downscaled(image, 4), gain)
        mask = marker_mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), marker)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            fractions.append(0.0)
            continue
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        fractions.append(float(stats[best, cv2.CC_STAT_AREA]) / mask.size)
        skin = cv2.inRange(cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb), np.array(LOOSE_SKIN.low), np.array(LOOSE_SKIN.high))
        skin_shares.append(float(np.count_nonzero(skin[labels == best])) / float(stats[best, cv2.CC_STAT_AREA]))
    return (float(np.median(fractions)) if fractions else 0.0), (float(np.median(skin_shares)) if skin_shares else 0.0)


def marker_found_share(frames: Sequence[np.ndarray], marker: MarkerColour, gains: Sequence[np.ndarray | None],
                       min_area_px: float = 20.0) -> float:
    """Share of the frames in which ``marker`` matches a blob of at least ``min_area_px`` pixels."""
    if not frames:
        return 0.0
    found = 0
    for image, gain in zip(frames, gains):
        small = balanced(downscaled(image, 4), gain)
        mask = marker_mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), marker)
        count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        found += count > 1 and float(stats[1:, cv2.CC_STAT_AREA].max()) * 16 >= min_area_px
    return found / len(frames)


def seed_skin(frames: Sequence[np.ndarray], marker: MarkerColour, gains: Sequence[np.ndarray | None]) -> SkinColour:
    """A first, loose skin table: LOOSE_SKIN's box plus the colours found right beside the band.

    Whatever skin tone and light, the hand (and a bare forearm) touch the band along the arm;
    patches just beyond the band's two long edges give their chroma, so a very light or very
    dark hand under a coloured light is still found. A sleeve's colour may come in too: the
    hand side and the final table (``estimate_skin``) leave it out again.
    """
    cells = CHROMA_BINS * CHROMA_BINS
    counts = np.zeros(cells)
    everywhere = np.zeros(cells)
    for image, gain in zip(frames, gains):
        small = balanced(downscaled(image, 4), gain)
        everywhere += np.bincount(chroma_cells(cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb).reshape(-1, 3)), minlength=cells)
        mask = marker_mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), marker)
        count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            continue
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        ys, xs = np.nonzero(labels == best)
        if len(xs) < 4:
            continue
        values, vectors = np.linalg.eigh(np.cov(np.stack([xs, ys]).astype(np.float64)))
        across, along = vectors[:, 0], vectors[:, 1]  # the band is long across the arm
        thickness, length = np.sqrt(12 * np.maximum(values, 0.25))
        ycrcb = cv2.cvtColor(balanced(image, gain), cv2.COLOR_BGR2YCrCb)
        height, width = image.shape[:2]
        for sign in (-1.0, 1.0):
            for offset in (-0.2, 0.0, 0.2):
                point = centroids[best] + across * sign * (0.5 * thickness + 0.3 * length) + along * offset * length
                x, y = int(round(point[0] * 4 + 1.5)), int(round(point[1] * 4 + 1.5))
                if 2 <= x < width - 2 and 2 <= y < height - 2:
                    patch = ycrcb[y - 2 : y + 3, x - 2 : x + 3].reshape(-1, 3)
                    counts += np.bincount(chroma_cells(patch), minlength=cells)
    grid = np.zeros((CHROMA_BINS, CHROMA_BINS), bool)
    width_cell = 256 // CHROMA_BINS
    low, high = LOOSE_SKIN.low, LOOSE_SKIN.high
    rows, columns = np.divmod(np.arange(cells), CHROMA_BINS)
    # numpy's stubs omit boolean indexing of flatiter
    grid.flat[(rows * width_cell + width_cell // 2 >= low[1]) & (rows * width_cell <= high[1])  # type: ignore[index]
              & (columns * width_cell + width_cell // 2 >= low[2]) & (columns * width_cell <= high[2])] = True
    p_frame = everywhere / max(1.0, everywhere.sum())
    if counts.sum() > 0:
        p_patch = counts / counts.sum()
        seen = ((p_patch >= 0.02) & (p_patch > 3.0 * p_frame)).reshape(CHROMA_BINS, CHROMA_BINS).astype(np.uint8)
        grid |= cv2.dilate(seen, np.ones((3, 3), np.uint8)).astype(bool)
    grid &= (p_frame < 0.08).reshape(CHROMA_BINS, CHROMA_BINS)  # a colour covering much of every frame is the room
    return SkinColour(low=(20.0, 0.0, 0.0), high=(255.0, 255.0, 255.0),
                      table=tuple("".join("1" if cell else "0" for cell in row) for row in grid))


def estimate_skin(frames: Sequence[np.ndarray], marker: MarkerColour,
                  gains: Sequence[np.ndarray | None] | None = None,
                  direction: tuple[float, float] | None = None, seed: SkinColour | None = None) -> SkinColour:
    """A per-person skin table over chroma (Cr, Cb), from the hand next to the band in each frame.

    A loose box finds the skin blobs touching the band; those on the hand's side (``direction``,
    w -> h; all of them when it is not known) are the hand. Chroma cells much more frequent on
    the hand than in the rest of the frames become skin (a likelihood ratio), so a wall or
    sleeve whose colour is close to the participant's skin stays out even when a box around the
    skin would take it in. Blobs on the other side (a bare forearm, or a sleeve the loose box
    took) count as neither.
    """
    gains = list(gains) if gains is not None else [None] * len(frames)
    params = SegmentationParams(marker=marker, skin=seed if seed is not None else LOOSE_SKIN, white_balance=True)
    hand_pixels, other_pixels, thin_pixels = [], [], []
    clipped_hand = 0  # hand pixels with a clipped channel
    for image, gain in zip(frames, gains):
        coarse = _coarse(image, params, gain)
        if coarse is None or coarse.touching is None or not len(coarse.touching):
            continue
        areas = coarse.skin_stats[coarse.touching, cv2.CC_STAT_AREA]  # type: ignore[index]
        marker_area = float(coarse.marker_stats[cv2.CC_STAT_AREA])
        blobs = coarse.touching[(areas * 16 >= 150) & (areas <= 40 * marker_area)]
        every = coarse.touching
        if direction is not None and len(blobs):
            vectors = coarse.skin_centroids[blobs] - coarse.wrist_small  # type: ignore[index]
            cosines = (vectors @ np.array(direction)) / np.maximum(np.hypot(vectors[:, 0], vectors[:, 1]), 1e-6)
            blobs = blobs[cosines >= 0.45]
        if not len(blobs):
            continue
        small_mask = np.isin(coarse.skin_labels, blobs).astype(np.uint8)  # type: ignore[arg-type]
        height, width = image.shape[:2]
        mask = cv2.resize(small_mask, (width, height), interpolation=cv2.INTER_NEAREST)
        near_band = cv2.resize(np.isin(coarse.skin_labels, every).astype(np.uint8), (width, height),  # type: ignore[arg-type]
                               interpolation=cv2.INTER_NEAREST)
        ycrcb = cv2.cvtColor(balanced(image, gain), cv2.COLOR_BGR2YCrCb)
        hued = image.min(axis=2) < CLIPPED_LEVEL  # white (every channel clipped): no hue left to teach
        inside = cv2.erode(mask, np.ones((7, 7), np.uint8)) > 0
        hand_pixels.append(ycrcb[inside & hued])
        thin_pixels.append(ycrcb[(cv2.erode(mask, np.ones((3, 3), np.uint8)) > 0) & hued])  # fingers and thumb too
        clipped_hand += int(np.count_nonzero(inside & ~hued))
        outside = cv2.dilate(near_band, np.ones((13, 13), np.uint8)) == 0
        other_pixels.append(ycrcb[::3, ::3][outside[::3, ::3]])
    if not hand_pixels or sum(len(s) for s in hand_pixels) < 100:
        if seed is not None and clipped_hand >= 100:  # the hand clipped nearly all over: it has no colour to learn
            return seed
        raise CalibrationError("no hand found next to the marker in the calibration frames")
    hand = np.concatenate(hand_pixels)  # (k, 3)
    other = np.concatenate(other_pixels)
    cells = CHROMA_BINS * CHROMA_BINS
    p_hand = np.bincount(chroma_cells(hand), minlength=cells) / len(hand)
    p_other = np.bincount(chroma_cells(other), minlength=cells) / max(1, len(other))
    # A compressed recording (4:2:0 chroma, DCT) averages away the sensor's chroma noise, so the
    # calibration hand covers fewer cells than the same hand will under a later light or tint:
    # spread each cell's share to its neighbours (about one cell) before thresholding.
    spread = cv2.GaussianBlur(p_hand.reshape(CHROMA_BINS, CHROMA_BINS), (5, 5), SKIN_SPREAD_CELLS,
                              borderType=cv2.BORDER_CONSTANT).ravel()
    skin = (p_hand >= 0.001) & (p_hand > 2.0 * p_other)
    # spread only away from grey (brighter light pushes chroma out; towards grey lie walls and shadows)
    centre = (CHROMA_BINS - 1) / 2.0
    rows, columns = np.divmod(np.arange(cells), CHROMA_BINS)
    radius = np.hypot(rows - centre, columns - centre)  # (cells,) [cells] from neutral chroma
    typical = float(np.median(radius[chroma_cells(hand)]))
    skin |= (spread >= 0.002) & (spread > 20.0 * p_other) & (radius >= typical)  # and all but absent elsewhere
    grid = skin.reshape(CHROMA_BINS, CHROMA_BINS).astype(np.uint8)
    grown = cv2.dilate(grid, np.ones((3, 3), np.uint8)).astype(bool)  # room for the light changing later
    # grow only into cells far from the background's colours (the wall drifts with the light)
    dense_elsewhere = (p_other >= 0.0005).reshape(CHROMA_BINS, CHROMA_BINS).astype(np.uint8)
    rare_elsewhere = cv2.dilate(dense_elsewhere, np.ones((3, 3), np.uint8)) == 0
    grid = grid.astype(bool) | (grown & rare_elsewhere)
    if not grid.any():
        raise CalibrationError("the hand's colour cannot be told from the background in the calibration frames")
    bands = _luma_bands(np.concatenate(thin_pixels), other, grid.ravel())
    rows, columns = np.nonzero(grid)
    width = 256 // CHROMA_BINS
    y_low = max(15.0, 0.55 * float(np.percentile(hand[:, 0], 2.0)))
    return SkinColour(
        low=(y_low, float(rows.min() * width), float(columns.min() * width)),
        high=(255.0, float(min(255, (rows.max() + 1) * width - 1)), float(min(255, (columns.max() + 1) * width - 1))),
        table=tuple("".join("1" if cell else "0" for cell in row) for row in grid),
        bands=bands,
    )


def _luma_bands(hand: np.ndarray, other: np.ndarray, table: np.ndarray) -> tuple[tuple[int, int, int, int], ...]:
    """The hand's chroma cells left out of ``table`` (a background shares their chroma) that are
    skin at the hand's own brightness: the same likelihood ratio over (luma bin, chroma cell),
    kept for cells where it holds over a run of luma bins, widened by up to BAND_WIDEN_BINS bins
    each way while the background is all but absent there (fingers in shadow, the light drifting),
    and kept only when it holds nearly all the hand's pixels of its cell: a band whose edge cuts
    through the hand would make the hand's outline flicker from frame to frame.

    ``hand``: (k, 3) YCrCb pixels of the hand, thin parts included (a thumb is often darker than
    the palm); ``other``: (m, 3) of the background; ``table``: (CHROMA_BINS ** 2,) bool cells already skin.
    """
    cells = CHROMA_BINS * CHROMA_BINS
    shift = 8 - int(np.log2(LUMA_BINS))

    def shares(pixels: np.ndarray) -> np.ndarray:  # (LUMA_BINS, cells) share of the pixels in each bin
        index = (pixels[:, 0].astype(np.intp) >> shift) * cells + chroma_cells(pixels)
        return np.bincount(index, minlength=LUMA_BINS * cells).reshape(LUMA_BINS, cells) / max(1, len(pixels))

    p_hand, p_other = shares(hand), shares(other)  # (LUMA_BINS, cells)
    passing = (p_hand >= BAND_MIN_SHARE) & (p_hand > 2.0 * p_other)
    passing[:, table] = False
    bands = []
    for cell in np.flatnonzero(passing.sum(axis=0) >= 2).tolist():  # one bin alone is noise
        luma_bins = np.flatnonzero(passing[:, cell])
        low, high = int(luma_bins.min()), int(luma_bins.max())
        if passing[low:high + 1, cell].mean() < 0.5:
            continue  # scattered, not a run
        for _ in range(BAND_WIDEN_BINS):  # fingers in shadow, a highlight, the light drifting
            if low > 0 and p_other[low - 1, cell] < BAND_ABSENT_SHARE:
                low -= 1
            if high < LUMA_BINS - 1 and p_other[high + 1, cell] < BAND_ABSENT_SHARE:
                high += 1
        held = p_hand[low:high + 1, cell].sum()
        if held < BAND_COVER * p_hand[:, cell].sum():
            continue  # the hand's own luma runs on into the background's: its edge would flicker in and out
        if held < BAND_HOLD:
            continue  # a few stray pixels at the hand's edge: they would only make its outline waver
        if p_other[low:high + 1, cell].sum() > BAND_APART * p_other[:, cell].sum():
            continue  # the background's brightness overlaps the hand's: the band would speckle it all over
        bands.append((cell // CHROMA_BINS, cell % CHROMA_BINS, low, high))
    return tuple(bands)


def _circular_mean_hue(hues: np.ndarray) -> float:
    """Mean of OpenCV hues (period 180)."""
    angles = hues * (2 * np.pi / 180.0)
    mean = float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean()))
    return (mean * 180.0 / (2 * np.pi)) % 180.0
