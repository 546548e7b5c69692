"""Static parts of the synthetic scene: a cluttered background and banks of sensor noise."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.person import hsv_to_bgr


@dataclass(frozen=True)
class Nuisances:
    """What makes the synthetic camera look like a real one (all deterministic for a seed).

    Rates are expected events per minute of video; durations are in frames.
    """

    noise_sigma: float = 4.0  # sensor noise, grey levels (std)
    lighting_amplitude: float = 0.18  # slow global gain change, +- fraction
    lighting_period_s: float = 11.0
    tint_amplitude: float = 0.04  # slow per-channel colour-temperature drift, +- fraction
    motion_blur: bool = True  # blur the hand along its motion when it moves fast
    clutter: bool = True  # background objects (a few skin-like ones among them)
    occlusions_per_min: float = 2.0  # an object passes in front of the hand
    occlusion_frames: tuple[int, int] = (4, 10)
    leaves_per_min: float = 1.0  # the hand leaves the frame and comes back
    leave_frames: tuple[int, int] = (10, 25)

    def __post_init__(self) -> None:
        for name in ("noise_sigma", "lighting_amplitude", "tint_amplitude", "occlusions_per_min", "leaves_per_min"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Nuisances.{name}: {value!r} must be finite and >= 0")
        if self.lighting_amplitude >= 0.9:
            raise ValueError("Nuisances.lighting_amplitude: must be < 0.9")
        if self.lighting_period_s <= 0:
            raise ValueError("Nuisances.lighting_period_s: must be > 0")
        for name in ("occlusion_frames", "leave_frames"):
            low, high = getattr(self, name)
            if not 1 <= low <= high:
                raise ValueError(f"Nuisances.{name}: need 1 <= low <= high, got {(low, high)}")

    @classmethod
    def none(cls) -> Nuisances:
        """A clean camera: no noise, constant light, plain background, nothing in the way."""
        return cls(
            noise_sigma=0.0,
            lighting_amplitude=0.0,
            tint_amplitude=0.0,
            motion_blur=False,
            clutter=False,
            occlusions_per_min=0.0,
            leaves_per_min=0.0,
        )


def render_background(
    width: int, height: int, rng: np.random.Generator, clutter: bool, keep_clear: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """A wall with a vertical light gradient and, with ``clutter``, objects on it. (H, W, 3) uint8.

    ``keep_clear`` (x0, y0, x1, y1) is where the hand plays: objects are kept out of it (the
    paper's set-up has the hand in front of the wall, III-A), though they come close.
    """
    # a neutral wall: any hue but the skin hues (III-A relies on skin standing out from the wall)
    base = np.array(hsv_to_bgr(rng.uniform(35, 130), rng.uniform(0.05, 0.25), rng.uniform(0.35, 0.7)), float)
    ramp = np.linspace(1.15, 0.8, height)[:, None, None]  # brighter at the top
    image = np.clip(base[None, None, :] * ramp * np.ones((1, width, 1)), 0, 255).astype(np.uint8)
    if not clutter:
        return image
    for _ in range(int(rng.integers(6, 12))):  # shelves, posters, boxes: muted colours
        colour = hsv_to_bgr(rng.uniform(0, 180), rng.uniform(0.0, 0.45), rng.uniform(0.1, 0.9))
        x0, y0 = int(rng.integers(0, width)), int(rng.integers(0, height))
        w, h = int(rng.integers(20, width // 3)), int(rng.integers(10, height // 3))
        round_object = rng.random() >= 0.5
        if keep_clear is not None:
            left, top = (x0 - w // 2, y0 - h // 2) if round_object else (x0, y0)
            cx0, cy0, cx1, cy1 = keep_clear
            if left < cx1 and left + w > cx0 and top < cy1 and top + h > cy0:
                continue
        if not round_object:
            cv2.rectangle(image, (x0, y0), (x0 + w, y0 + h), colour, -1)
        else:
            cv2.ellipse(image, (x0, y0), (w // 2, h // 2), float(rng.uniform(0, 180)), 0, 360, colour, -1)
    for _ in range(int(rng.integers(1, 3))):  # a skin-coloured object in a corner (a wooden box, a face)
        colour = hsv_to_bgr(rng.uniform(5, 20), rng.uniform(0.35, 0.6), rng.uniform(0.5, 0.85))
        corner_x = int(rng.choice([rng.integers(0, width // 8), rng.integers(7 * width // 8, width)]))
        corner_y = int(rng.integers(0, height // 4))
        cv2.circle(image, (corner_x, corner_y), int(rng.integers(12, 30)), colour, -1)
    return cv2.GaussianBlur(image, (5, 5), 0)


def noise_bank(width: int, height: int, sigma: float, rng: np.random.Generator, count: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pairs (positive part, negative part) of zero-mean Gaussian noise, uint8, for cv2.add/subtract."""
    if sigma <= 0:
        return []
    bank = []
    for _ in range(count):
        noise = rng.normal(0.0, sigma, size=(height, width, 3))
        positive = np.clip(noise, 0, 255).astype(np.uint8)
        negative = np.clip(-noise, 0, 255).astype(np.uint8)
        bank.append((positive, negative))
    return bank
