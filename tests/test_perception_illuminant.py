"""Colour constancy (perception.illuminant): one scene under different lights maps to the same colours."""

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
