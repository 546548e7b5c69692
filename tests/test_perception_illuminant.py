"""Colour constancy (perception.illuminant): one scene under different lights maps to the same colours;
the skin anchor (perception.anchor): the same hand in a room with other walls is brought back to its colour."""

from __future__ import annotations

import numpy as np
import pytest

from perception.illuminant import ColourNormaliser, frame_gains, neutral_estimate
from perception.masks import balanced
from perception.person import PersonAppearance
from perception.scene import Nuisances, light_gains
from perception.synthetic import SyntheticCamera


def _scene() -> np.ndarray:
    camera = SyntheticCamera(PersonAppearance(), seed=3, nuisances=Nuisances.none(), n_frames=1)
    return next(iter(camera)).image


def _lit(image: np.ndarray, gains: tuple[float, float, float]) -> np.ndarray:
    return np.clip(image.astype(np.float32) * np.array(gains, np.float32), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("light", ["warm", "cool", "dim"])
def test_a_coloured_or_dim_light_is_undone(light: str) -> None:
    scene = _scene()
    lit = _lit(scene, light_gains(light, 1.0))
    reference = balanced(scene, frame_gains(scene)).astype(np.float32)
    restored = balanced(lit, frame_gains(lit)).astype(np.float32)
    before = float(np.abs(lit.astype(np.float32) - reference).mean())
    after = float(np.abs(restored - reference).mean())
    assert after < 0.25 * before and after < 8.0, (before, after)


def test_the_estimate_ignores_clipped_and_black_pixels() -> None:
    pixels = np.full((100, 3), (60, 90, 120), np.uint8)
    pixels[:40] = 255  # blown out
    pixels[40:60] = 0  # black
    estimate = neutral_estimate(pixels)
    assert np.allclose(estimate / estimate.mean(), np.array([60, 90, 120]) / 90.0, atol=0.01)


def test_the_running_estimate_follows_a_change_of_light_within_a_few_frames() -> None:
    scene = _scene()
    normaliser = ColourNormaliser()
    for _ in range(5):
        normaliser.update(scene)
    warm = _lit(scene, light_gains("warm", 1.0))
    gains = [normaliser.update(warm) for _ in range(15)]
    assert np.allclose(gains[-1], frame_gains(warm), rtol=0.03)
    assert not np.allclose(gains[0], frame_gains(warm), rtol=0.03)  # smoothed: one frame does not jump


def test_smoothing_outside_its_range_is_refused() -> None:
    with pytest.raises(ValueError, match="smoothing"):
        ColourNormaliser(smoothing=0.0)


def _anchored_person() -> tuple[object, list[np.ndarray]]:
    """The default person calibrated in one room, and frames of them in a room with other walls."""
    from perception.calibration import fit_calibration
    from perception.evaluation import calibration_timeline

    timeline = calibration_timeline(2, 30)
    camera = SyntheticCamera(PersonAppearance(), seed=63353, timeline=timeline, n_frames=timeline.n_frames,
                             width=320, height=240)
    calibration = fit_calibration([p.image for p in camera], timeline.labels())
    other = SyntheticCamera(PersonAppearance(), seed=63354, n_frames=40, width=320, height=240)  # another room
    return calibration, [p.image for p in other]


def _normalised_view(calibration: object) -> object:
    """The calibration's grey-world normalised colour view (the one the skin anchor keeps on the palm)."""
    views = [calibration.segmentation, calibration.alternative]  # type: ignore[attr-defined]
    return next(view for view in views if view is not None and view.colours == "normalised")


def test_the_skin_anchor_brings_the_hand_back_in_a_room_with_other_walls() -> None:
    from perception.anchor import SkinAnchor
    from perception.hand import locate_hand
    from perception.masks import WhiteBalance

    calibration, frames = _anchored_person()
    params = _normalised_view(calibration)
    assert params.skin.reference is not None and all(0 < v < 255 for v in params.skin.reference)
    balance, plain = WhiteBalance(params.colours), []
    for image in frames:
        plain.append(locate_hand(image, params, balance.update(image)).state)
    balance, anchor, anchored = WhiteBalance(params.colours), SkinAnchor(), []
    for image in frames:
        anchored.append(anchor.locate(image, params, balance.update(image)).state)
    # the room's walls alone throw the hand out of its table; the anchor finds it within a few frames
    assert plain.count("ok") < 0.2 * len(frames), plain
    assert anchored[5:].count("ok") >= 0.9 * len(anchored[5:]), anchored
    correction = anchor.correction
    assert abs(float(np.log(correction).sum())) < 1e-6  # colour only (unit geometric mean)
    assert np.abs(np.log(correction)).max() > 0.03  # it did correct


def test_the_skin_anchor_leaves_a_held_palm_alone_and_refuses_bad_settings() -> None:
    from perception.anchor import SkinAnchor
    from perception.masks import WhiteBalance

    calibration, _ = _anchored_person()
    params = _normalised_view(calibration)
    frames = [p.image for p in SyntheticCamera(PersonAppearance(), seed=63360, scene_seed=63353, n_frames=30,
                                               width=320, height=240)]  # the calibration room, another time
    balance, anchor = WhiteBalance(params.colours), SkinAnchor()
    states = [anchor.locate(image, params, balance.update(image)).state for image in frames]
    assert states.count("ok") >= 28 and np.allclose(anchor.correction, 1.0, atol=0.02)
    with pytest.raises(ValueError, match="rate"):
        SkinAnchor(rate=0.0)
    with pytest.raises(ValueError, match="limit"):
        SkinAnchor(limit=float("nan"))


def test_the_camera_view_reads_the_hand_in_a_room_with_other_walls_from_the_first_frame() -> None:
    from perception.pipeline import GesturePipeline

    calibration, frames = _anchored_person()
    assert calibration.segmentation.colours == "camera"  # type: ignore[attr-defined]  # read first: walls do not move the skin
    pipeline = GesturePipeline(calibration)  # type: ignore[arg-type]
    states = [pipeline.process(image).state for image in frames]
    assert states.count("ok") >= 0.9 * len(frames), states
