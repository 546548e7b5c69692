"""Skin bands: chroma cells that are skin only at the hand's own brightness (perception.masks.SkinColour.bands).

A table or wall that shares some of the hand's chroma at another brightness takes that chroma
out of the per-person skin table (its likelihood ratio fails); the band gives the hand's pixels
back at the hand's luma without taking in the table.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from perception.calibration import Calibration
from perception.colours import _luma_bands, estimate_skin, find_marker_colour
from perception.evaluation import evaluate_world
from perception.exceptions import CalibrationError
from perception.factors import factor_world
from perception.fitting import _fit_side
from perception.masks import BAND_MARGIN_BINS, CHROMA_BINS, SkinColour, _skin_mask_reference, skin_mask

EMPTY_TABLE = tuple("0" * CHROMA_BINS for _ in range(CHROMA_BINS))


def test_a_band_cell_is_skin_only_within_its_luma_and_the_fast_mask_agrees() -> None:
    skin = SkinColour(low=(40.0, 0.0, 0.0), table=EMPTY_TABLE, bands=((18, 14, 17, 20),))
    far = 8 * (20 + BAND_MARGIN_BINS + 1)  # a luma beyond the band's margin
    ycrcb = np.array([[[136, 146, 115], [far, 150, 119], [135 - 80, 146, 115], [far, 146, 112], [150, 140, 115]]], np.uint8)
    # luma bins 17, beyond the margin, 7 (below it), beyond; chroma cell (18, 14) but for the last pixel (17, 14)
    assert skin_mask(ycrcb, skin)[0].tolist() == [255, 0, 0, 0, 0]
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, size=(60, 80, 3), dtype=np.uint8)
    image[..., 1:] = rng.integers(104, 160, size=(60, 80, 2), dtype=np.uint8)  # chroma near the band's cell
    table = tuple(("1" if 16 <= row <= 17 else "0") * CHROMA_BINS for row in range(CHROMA_BINS))
    both = SkinColour(low=(40.0, 0.0, 0.0), table=table, bands=((18, 14, 10, 25), (19, 15, 0, 31)))
    assert np.array_equal(skin_mask(image, both), _skin_mask_reference(image, both))
    assert 0 < np.count_nonzero(skin_mask(image, both)) < image.shape[0] * image.shape[1]
    for bad in [((18, 14, 20, 17),), ((32, 0, 0, 1),), ((1, 2, 3),), ((1.5, 2, 3, 4),)]:
        with pytest.raises(ValueError, match="band"):
            SkinColour(table=EMPTY_TABLE, bands=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bands need a table"):
        SkinColour(bands=((1, 2, 3, 4),))


def test_a_band_cell_just_beyond_its_luma_is_skin_only_next_to_skin() -> None:
    """Hysteresis at a band's edges: a thumb a little darker than the palm's band stays whole
    where it touches the palm, and a background of that chroma and luma away from the hand stays out."""
    skin = SkinColour(low=(40.0, 0.0, 0.0), table=EMPTY_TABLE, bands=((18, 14, 17, 20),))
    strong, weak, dark = (150, 146, 115), (8 * (17 - BAND_MARGIN_BINS), 146, 115), (8 * (17 - BAND_MARGIN_BINS) - 1, 146, 115)
    row = [strong, weak, weak, (0, 128, 128), weak, dark]
    ycrcb = np.array([row], np.uint8)
    # the first weak pixel touches the band's pixel; the second only a weak one (one step, not a chain);
    # the third is alone; the last is darker than the margin
    assert skin_mask(ycrcb, skin)[0].tolist() == [255, 255, 0, 0, 0, 0]
    assert np.array_equal(skin_mask(ycrcb, skin), _skin_mask_reference(ycrcb, skin))


def test_a_band_whose_luma_the_background_shares_is_not_learned() -> None:
    """A band is skin at the hand's brightness where the background of its chroma lies at
    another one; where the background's luma overlaps the hand's, it would speckle the background."""
    rng = np.random.default_rng(5)
    cell = (18, 13)
    chroma = np.array([cell[0] * 8 + 3, cell[1] * 8 + 3])

    def pixels(count: int, luma_low: int, luma_high: int) -> np.ndarray:
        luma = rng.integers(luma_low, luma_high, count)
        return np.column_stack([luma, np.tile(chroma, (count, 1))]).astype(np.uint8)

    hand = pixels(5000, 190, 230)  # the palm, bins 23..28
    grey = np.column_stack([rng.integers(40, 220, 20000), np.full((20000, 2), 128)]).astype(np.uint8)
    table = np.zeros(CHROMA_BINS * CHROMA_BINS, bool)
    darker = np.concatenate([grey, pixels(4000, 100, 150)])  # the table: the same chroma, darker
    bands = _luma_bands(hand, darker, table)
    assert [band[:2] for band in bands] == [cell] and bands[0][2] <= 23 and bands[0][3] >= 28
    overlapping = np.concatenate([grey, pixels(3000, 100, 150), pixels(1000, 185, 235)])
    assert _luma_bands(hand, overlapping, table) == ()


def test_bands_that_lose_the_hand_in_the_calibration_clip_are_dropped() -> None:
    """A band that takes in the wall joins the hand to it: calibration keeps the table without it."""
    frames = [_table_room(shift) for shift in range(0, 24, 4)]
    marker = find_marker_colour(frames)
    skin = estimate_skin(frames, marker, None, (0.0, -1.0))
    luma = int(cv2.cvtColor(np.full((1, 1, 3), 118, np.uint8), cv2.COLOR_BGR2YCrCb)[0, 0, 0]) >> 3
    wall_bands = tuple((cr, cb, luma - 1, luma + 1) for cr in (15, 16) for cb in (15, 16))  # grey, with its noise
    joined = replace(skin, bands=skin.bands + wall_bands)
    params, found = _fit_side("camera", frames, [None] * len(frames), marker, joined, joined, (0.0, -1.0), 4, False)
    assert params.skin.bands == () and found > 0.5
    params, found = _fit_side("camera", frames, [None] * len(frames), marker, skin, skin, (0.0, -1.0), 4, False)
    assert params.skin.bands == skin.bands and found > 0.5


def _table_room(shift: int) -> np.ndarray:
    """A grey wall, a table below covering half the frame in a skin-like colour, a band, and a
    hand ``shift`` px along whose palm has the table's chroma exactly but 70 levels brighter
    (grey added keeps Cr and Cb) and whose fingers are of two other skin chromas."""
    rng = np.random.default_rng(shift)
    table_bgr = np.array([78, 96, 150], np.int16)
    image = np.full((240, 320, 3), 118, np.int16)
    image[150:] = table_bgr
    cv2.rectangle(image, (140 + shift, 110), (176 + shift, 126), (200, 60, 30), -1)  # a saturated blue band
    for top, bottom, colour in ((84, 110, table_bgr + 70), (70, 84, table_bgr + (60, 80, 85)),
                                (56, 70, table_bgr + (75, 70, 60))):
        part = np.zeros(image.shape[:2], np.uint8)
        cv2.ellipse(part, (158 + shift, 84), (16, 28), 0, 0, 360, 255, -1)
        part[:top] = 0
        part[bottom:] = 0
        image[part > 0] = colour
    image += rng.normal(0, 2.0, size=image.shape).astype(np.int16)
    return np.clip(image, 0, 255).astype(np.uint8)


def test_a_table_with_the_hands_chroma_at_another_brightness_leaves_the_hand_skin() -> None:
    frames = [_table_room(shift) for shift in range(0, 24, 2)]
    marker = find_marker_colour(frames)
    skin = estimate_skin(frames, marker, None, (0.0, -1.0))  # seeded by the loose box (the room's one flat
    # colour would leave the seed table: seed_skin drops a cell covering much of every frame)
    assert skin.bands, "the hand's chroma is the table's: only a band can give it back"
    mask = skin_mask(cv2.cvtColor(frames[0], cv2.COLOR_BGR2YCrCb), skin)
    without = skin_mask(cv2.cvtColor(frames[0], cv2.COLOR_BGR2YCrCb), replace(skin, bands=()))
    palm = np.zeros(mask.shape, np.uint8)
    cv2.ellipse(palm, (158, 84), (13, 25), 0, 0, 360, 255, -1)
    palm[:88] = 0
    assert np.count_nonzero(mask[palm > 0]) > 0.9 * np.count_nonzero(palm)  # the palm, of the table's chroma
    assert np.count_nonzero(without[palm > 0]) < 0.5 * np.count_nonzero(palm)  # lost without the band
    assert np.array_equal(mask[155:], without[155:])  # and the band takes in none of the table


def test_bands_survive_the_calibration_file_and_a_bad_band_is_named(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from tests.test_perception_calibration import _toy_calibration  # a small fitted calibration

    calibration = _toy_calibration()
    segmentation = calibration.segmentation
    banded = SkinColour(low=segmentation.skin.low, table=segmentation.skin.table, reference=segmentation.skin.reference,
                        bands=((18, 14, 17, 20), (3, 4, 0, 31)))
    calibration = replace(calibration, segmentation=replace(segmentation, skin=banded))
    path = tmp_path / "c.json"
    calibration.save(path)
    assert Calibration.load(path).segmentation.skin.bands == banded.bands
    data = json.loads(path.read_text())
    data["skin"]["bands"] = [[18, 14, 21, 17]]
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="skin.*band"):
        Calibration.load(path)
    data["skin"]["bands"] = "none"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="skin.bands"):
        Calibration.load(path)


def test_a_wooden_table_below_the_band_no_longer_takes_the_fingers() -> None:
    """Tune seed 1007 of the factor benchmark: the table's chroma covered the lit fingers', so the
    fingertips jumped between thumb and fingers and a still hand read as Talk (0.66 at 300 frames)."""
    world = factor_world("wooden table", 1007)
    result = evaluate_world(world, 1007, test_frames=200, calibration_repeats=2)
    assert result.frame_accuracy() >= 0.95, result.confusion()


def test_a_thumb_darker_than_the_palms_band_does_not_flicker() -> None:
    """Tune seed 1013: the band made the palm solid while the thumb, darker than the band's lower
    edge, came and went from frame to frame, and a still hand read as Talk (0.75 at 300 frames)."""
    world = factor_world("wooden table", 1013)
    result = evaluate_world(world, 1013, test_frames=200, calibration_repeats=2)
    assert result.frame_accuracy() >= 0.95, result.confusion()
