"""The participant's own skin as the colour reference that the room's normaliser cannot give.

Grey-world normalisation (perception.illuminant) takes the room's mean colour for the light.
A coloured wall is not the light: under the same lamp, a green wall and a blue one normalise
the same hand to different colours. Calibrated in one room and run in another (or in the same
room with other things in view), the hand's normalised colour then falls outside the table
learned for it, and no skin is found.

Nothing in the room's statistics tells a green wall under white light from a grey wall under
green light; one surface does: the participant's skin, whose normalised colour calibration
measured (``SkinColour.reference``). ``SkinAnchor`` keeps a small per-channel correction
(unit geometric mean: colour only, the normaliser sets the brightness) that brings the
hand's colour (the median of its palm) back to that reference, smoothed over frames and
bounded, in the frames where the person's table misses part of the palm (a table that holds
the palm is not moved: the correction only makes up for what the table cannot absorb). A
palm colour farther from the reference than the bound is not taken: it is not the palm.
When the person's table finds no hand at the band, the hand is looked for once more, only to
measure its colour (that frame stays unread, the next frames are read with the corrected
colours): with wider tables (the person's cells grown by one cell, then two, then three), and
in the camera's own colours (the normaliser's brightness without its colour change). The
second matters where the room's walls push the hand's normalised colour towards the band's
or a sleeve's, so that it is the band, not the table, that takes the hand in: the camera's
own white balance then still tells them apart, as it did at calibration. A palm found that way
always moves the correction (its table held it, yet the frame was not read). The search costs
a few segmentations, so after a frame where it found nothing, or after SEARCHES_UNREAD searches
in a row that found a hand which the corrected colours still do not read, it waits RETRY_WAIT frames.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from perception.hand import STATE_NO_HAND, STATE_OK, HandObservation, SegmentationParams, SkinColour, locate_hand
from perception.masks import CLIPPED_LEVEL, skin_mask

ANCHOR_RATE = 0.3  # weight of the newest frame in the running (log) correction
ANCHOR_LIMIT = math.log(1.35)  # [log gain] the correction never exceeds this per channel
WIDEN_CELLS = 3  # the wider tables grow the person's cells by 1..this many cells (8 levels of Cr or Cb) each way
DARK_LEVEL = 20  # pixels whose brightest channel is below this carry no colour
MIN_PIXELS = 30  # fewer hand pixels than this give no colour measurement
CHECK_EVERY = 6  # while the table holds the palm, it is checked again every this many frames
HELD_SHARE = 0.9  # the person's table holds the palm when it takes in this share of its pixels
PALM_SHARE = 0.5  # the palm disc's radius / sqrt(hand area)
RETRY_WAIT = 8  # frames without the search for the hand after one where it found nothing
SEARCHES_UNREAD = 6  # ... or after this many searches in a row found it and the frames are still unread
RETRY_REASONS = ("only the forearm is next to the band", "no skin", "no skin next to the band", "no skin at full resolution", "hand too small")


def palm_colour(image: np.ndarray, contour: np.ndarray, gains: np.ndarray) -> np.ndarray | None:
    """(3,) median B, G, R of the hand's palm (``palm_pixels``) in the frame normalised by ``gains``; None if too few.

    Saturated at 255 as the normalised frame is (a light hand's red channel pushed past 255 is
    seen, and compared with its reference, as 255), so the colour is the one the skin table sees.
    """
    pixels = palm_pixels(image, contour)
    if pixels is None:
        return None
    values = np.minimum(pixels.astype(np.float64) * np.asarray(gains, np.float64), 255.0)  # (k, 3)
    median: np.ndarray = np.median(values, axis=0)
    return median


def palm_pixels(image: np.ndarray, contour: np.ndarray, centre: tuple[float, float] | None = None,
                radius: float | None = None) -> np.ndarray | None:
    """(k, 3) uint8 B, G, R of ``image`` (as the sensor gave it) in the hand's palm; None if too few pixels.

    The palm is the filled ``contour`` (N, 2), eroded by 2 px (its edge mixes in the background),
    within ``radius`` [px] of ``centre`` (default: the outline's centroid and half the square
    root of its area): the part farthest from the band and the background, so a sleeve or the
    band that the outline takes in at its edge does not tint it. Pixels with a clipped channel
    or too dark to carry colour are left out.
    """
    points = np.asarray(contour, np.int32).reshape(-1, 2)
    if len(points) < 3:
        return None
    moments = cv2.moments(points)
    if moments["m00"] <= 0:
        return None
    if centre is None:
        centre = (moments["m10"] / moments["m00"], moments["m01"] / moments["m00"])
    if radius is None:
        radius = PALM_SHARE * math.sqrt(moments["m00"])
    height, width = image.shape[:2]
    x0, y0 = max(0, int(centre[0] - radius)), max(0, int(centre[1] - radius))
    x1, y1 = min(width, int(centre[0] + radius) + 2), min(height, int(centre[1] + radius) + 2)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None
    patch = np.ascontiguousarray(image[y0:y1, x0:x1])
    outline = np.zeros(patch.shape[:2], np.uint8)
    cv2.fillPoly(outline, [points - (x0, y0)], 255)
    disc = np.zeros_like(outline)
    cv2.circle(disc, (int(round(centre[0] - x0)), int(round(centre[1] - y0))), max(1, int(round(radius))), 255, -1)
    blue, green, red = cv2.split(patch)
    peak, low = cv2.max(cv2.max(blue, green), red), cv2.min(cv2.min(blue, green), red)
    mask: np.ndarray = cv2.bitwise_and(cv2.erode(outline, np.ones((5, 5), np.uint8)), disc)
    mask = cv2.bitwise_and(mask, cv2.inRange(peak, DARK_LEVEL, CLIPPED_LEVEL - 1))
    mask = cv2.bitwise_and(mask, cv2.inRange(low, 1, 255))  # a zero channel has no ratio to the others
    selected: np.ndarray = patch[mask > 0]  # (k, 3)
    return selected if len(selected) >= MIN_PIXELS else None


def widened(skin: SkinColour, cells: int = WIDEN_CELLS) -> SkinColour:
    """``skin`` with its table grown by ``cells`` each way (no table: itself)."""
    if skin.table is None:
        return skin
    grid = np.array([[c == "1" for c in row] for row in skin.table], np.uint8)
    size = 2 * cells + 1
    grid = cv2.dilate(grid, np.ones((size, size), np.uint8)).astype(bool)
    table = tuple("".join("1" if cell else "0" for cell in row) for row in grid)
    return SkinColour(low=skin.low, high=(255.0, 255.0, 255.0), table=table, reference=skin.reference, bands=skin.bands)


class SkinAnchor:
    """Running colour correction that keeps the hand's normalised colour at calibration's (module docstring).

    ``locate(image, params, gains)`` finds the hand with the corrected gains and folds the
    hand's colour in; with no reference in ``params.skin`` (an older calibration) it is
    ``locate_hand`` itself.
    """

    def __init__(self, rate: float = ANCHOR_RATE, limit: float = ANCHOR_LIMIT) -> None:
        if not (math.isfinite(rate) and 0.0 < rate <= 1.0):
            raise ValueError(f"SkinAnchor: rate {rate!r} outside (0, 1]")
        if not (math.isfinite(limit) and limit >= 0.0):
            raise ValueError(f"SkinAnchor: limit {limit!r} must be finite and >= 0")
        self.rate, self.limit = float(rate), float(limit)
        self._log_correction = np.zeros(3)
        self._wait = 0  # frames until the palm is checked again
        self._retry_wait = 0  # frames until the hand is searched for again (RETRY_WAIT)
        self._unread_searches = 0  # searches since the last frame read with the person's own table
        self._wide: tuple[SkinColour, tuple[SkinColour, ...]] | None = None  # (the person's skin, its widened tables)

    def reset(self) -> None:
        self._log_correction = np.zeros(3)
        self._wait = self._retry_wait = self._unread_searches = 0

    @property
    def correction(self) -> np.ndarray:
        """(3,) per-channel gains applied on top of the normaliser's (geometric mean 1)."""
        return np.exp(self._log_correction)

    def locate(self, image: np.ndarray, params: SegmentationParams, gains: np.ndarray | None) -> HandObservation:
        """``locate_hand`` on the colour-corrected frame; the hand found updates the correction."""
        reference = params.skin.reference
        if reference is None or gains is None or not params.white_balance or params.colours != "normalised":
            return locate_hand(image, params, gains)
        corrected = (gains * self.correction).astype(np.float32)
        observation = locate_hand(image, params, corrected)
        if observation.state == STATE_OK and observation.contour is not None:
            self._unread_searches = 0
            if self._wait > 0:
                self._wait -= 1
            else:
                self._update(image, observation.contour, gains, params.skin)
        elif observation.state == STATE_NO_HAND and observation.reason in RETRY_REASONS:
            if self._retry_wait > 0:
                self._retry_wait -= 1
            else:
                self._unread_searches += 1
                if not self._search(image, params, gains, corrected) or self._unread_searches >= SEARCHES_UNREAD:
                    self._retry_wait, self._unread_searches = RETRY_WAIT, 0
        return observation

    def _search(self, image: np.ndarray, params: SegmentationParams, gains: np.ndarray, corrected: np.ndarray) -> bool:
        """Look for the hand once more (module docstring) to measure its colour; True if found."""
        own_colours = np.full(3, math.exp(float(np.log(np.maximum(gains, 1e-6)).mean())), np.float32)
        attempts = [(replace(params, skin=wide), corrected) for wide in self._widened(params.skin)]
        attempts.insert(1, (params, own_colours))  # after the nearest wider table: the camera's own colours
        for attempt, attempt_gains in attempts:  # the nearest colours first: a wide table takes in the room
            found = locate_hand(image, attempt, attempt_gains)
            if found.state == STATE_OK and found.contour is not None:
                self._update(image, found.contour, gains, params.skin, force=True)
                return True
        return False

    def _widened(self, skin: SkinColour) -> tuple[SkinColour, ...]:
        if self._wide is None or self._wide[0] is not skin:
            self._wide = (skin, tuple(widened(skin, cells) for cells in range(1, WIDEN_CELLS + 1)))
        return self._wide[1]

    def _update(self, image: np.ndarray, contour: np.ndarray, gains: np.ndarray, skin: SkinColour,
                force: bool = False) -> None:
        """Move the correction towards the reference while the person's table misses part of the palm
        (``force``: also when it holds it, the frame having been unread)."""
        assert skin.reference is not None
        pixels = palm_pixels(image, contour)
        if pixels is None:
            return
        corrected = cv2.transform(pixels.reshape(-1, 1, 3), np.diag((gains * self.correction).astype(np.float32)))
        held = cv2.countNonZero(skin_mask(cv2.cvtColor(corrected, cv2.COLOR_BGR2YCrCb), skin)) / len(pixels)
        if held >= HELD_SHARE and not force:
            self._wait = CHECK_EVERY - 1  # the table holds the palm as it is: nothing to correct
            return
        measured = palm_colour(image, contour, gains)
        if measured is None:
            return
        seen = np.log(np.maximum(measured, 1e-3))  # (3,) log colour under the normaliser alone
        target = np.log(np.maximum(np.asarray(skin.reference, np.float64), 1e-3)) - seen
        target -= target.mean()  # colour only: unit geometric mean
        if float(np.abs(target).max()) > self.limit:
            return  # farther from the person's skin than any room or light puts it: not the palm
        self._log_correction += self.rate * (target - self._log_correction)
        np.clip(self._log_correction, -self.limit, self.limit, out=self._log_correction)
