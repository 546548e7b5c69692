"""Static parts of the synthetic scene: a cluttered background and banks of sensor noise."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from perception.person import hsv_to_bgr


LIGHTS: tuple[str, ...] = ("neutral", "warm", "cool", "dim", "bright", "uneven")
"""The room's light: colour temperature (warm, cool), level (dim, bright) or a strong spatial gradient."""
SKIN_OBJECTS: tuple[str, ...] = ("face", "table", "second_hand")
"""Skin-coloured things in the room: a face behind the hand, a wooden table, another person's hand passing."""


@dataclass(frozen=True)
class Nuisances:
    """What makes the synthetic camera look like a real camera in a real room (deterministic for a seed).

    Rates are expected events per minute of video; durations are in frames. Documented ranges
    (what ``random`` draws from): noise_sigma 0..12 grey levels; lighting_amplitude (auto-exposure
    drift) 0..0.35; tint_amplitude (white-balance drift) 0..0.12; light one of LIGHTS with
    light_strength 0..1; exposure_fraction (motion blur: part of the 1/fps frame time the
    shutter is open) 0..1; skin_objects any subset of SKIN_OBJECTS; partial_leaves_per_min 0..4.
    """

    noise_sigma: float = 4.0  # sensor noise, grey levels (std)
    lighting_amplitude: float = 0.18  # slow global gain change (auto-exposure), +- fraction
    lighting_period_s: float = 11.0
    tint_amplitude: float = 0.04  # slow per-channel colour-temperature drift (white balance), +- fraction
    motion_blur: bool = True  # blur the hand along its motion (see exposure_fraction)
    clutter: bool = True  # background objects (a few skin-like ones among them)
    occlusions_per_min: float = 2.0  # an object passes in front of the hand
    occlusion_frames: tuple[int, int] = (4, 10)
    leaves_per_min: float = 1.0  # the hand leaves the frame and comes back
    leave_frames: tuple[int, int] = (10, 25)
    light: str = "neutral"
    light_strength: float = 0.5  # how far the light is from neutral, 0..1
    exposure_fraction: float = 0.5  # shutter open for this part of each frame (motion blur length)
    skin_objects: tuple[str, ...] = ()
    partial_leaves_per_min: float = 0.0  # the hand goes partly out of the frame (fingers cut off) and back
    second_hand_per_min: float = 3.0  # passes of another person's hand, when "second_hand" is in skin_objects

    def __post_init__(self) -> None:
        for name in ("noise_sigma", "lighting_amplitude", "tint_amplitude", "occlusions_per_min", "leaves_per_min",
                     "light_strength", "exposure_fraction", "partial_leaves_per_min", "second_hand_per_min"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Nuisances.{name}: {value!r} must be finite and >= 0")
        if self.lighting_amplitude >= 0.9:
            raise ValueError("Nuisances.lighting_amplitude: must be < 0.9")
        if self.lighting_period_s <= 0:
            raise ValueError("Nuisances.lighting_period_s: must be > 0")
        if self.light not in LIGHTS:
            raise ValueError(f"Nuisances.light: {self.light!r} is not one of {', '.join(LIGHTS)}")
        if self.light_strength > 1 or self.exposure_fraction > 1:
            raise ValueError("Nuisances.light_strength and exposure_fraction: must be <= 1")
        unknown = set(self.skin_objects) - set(SKIN_OBJECTS)
        if unknown:
            raise ValueError(f"Nuisances.skin_objects: {sorted(unknown)} not among {', '.join(SKIN_OBJECTS)}")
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

    @classmethod
    def random(cls, rng: np.random.Generator) -> Nuisances:
        """A room and camera with every factor drawn over its documented range."""
        objects = tuple(name for name in SKIN_OBJECTS if rng.random() < 0.4)
        return cls(
            noise_sigma=float(rng.uniform(0.0, 12.0)),
            lighting_amplitude=float(rng.uniform(0.0, 0.35)),
            lighting_period_s=float(rng.uniform(5.0, 20.0)),
            tint_amplitude=float(rng.uniform(0.0, 0.12)),
            motion_blur=True,
            clutter=True,
            occlusions_per_min=float(rng.uniform(0.0, 3.0)),
            leaves_per_min=float(rng.uniform(0.0, 2.0)),
            light=str(rng.choice(LIGHTS)),
            light_strength=float(rng.uniform(0.0, 1.0)),
            exposure_fraction=float(rng.uniform(0.0, 1.0)),
            skin_objects=objects,
            partial_leaves_per_min=float(rng.uniform(0.0, 4.0)),
        )


def light_gains(light: str, strength: float) -> tuple[float, float, float]:
    """Static (B, G, R) gains of the room's light (``light`` in LIGHTS, ``strength`` 0..1)."""
    if light == "warm":  # tungsten: red up, blue down
        return (1.0 - 0.4 * strength, 1.0 - 0.05 * strength, 1.0 + 0.2 * strength)
    if light == "cool":  # daylight through a window, shade: blue up, red down
        return (1.0 + 0.25 * strength, 1.0 + 0.05 * strength, 1.0 - 0.3 * strength)
    if light == "dim":
        gain = 1.0 - 0.65 * strength
        return (gain, gain, gain)
    if light == "bright":  # overexposed: highlights clip
        gain = 1.0 + 0.7 * strength
        return (gain, gain, gain)
    return (1.0, 1.0, 1.0)


def light_field(width: int, height: int, light: str, strength: float, rng: np.random.Generator) -> np.ndarray | None:
    """(H, W, 1) float32 spatial gain of uneven light (a lamp to one side), or None for even light."""
    if light != "uneven" or strength <= 0:
        return None
    angle = float(rng.uniform(0, 2 * np.pi))
    xs = (np.arange(width, dtype=np.float32) - width / 2) / width
    ys = (np.arange(height, dtype=np.float32) - height / 2) / height
    ramp = np.cos(angle) * xs[None, :] + np.sin(angle) * ys[:, None]  # -0.7..0.7
    spot_x, spot_y = rng.uniform(-0.4, 0.4, size=2)
    spot = np.exp(-((xs[None, :] - spot_x) ** 2 + (ys[:, None] - spot_y) ** 2) / 0.05)
    gain = 1.0 + strength * (1.1 * ramp + 0.5 * spot - 0.2)
    gain_field: npt.NDArray[np.float32] = np.clip(gain, 0.25, 2.0).astype(np.float32)[:, :, None]
    return gain_field


def render_background(
    width: int,
    height: int,
    rng: np.random.Generator,
    clutter: bool,
    keep_clear: tuple[int, int, int, int] | None = None,
    skin_objects: tuple[str, ...] = (),
) -> np.ndarray:
    """A wall with a vertical light gradient and, with ``clutter``, objects on it. (H, W, 3) uint8.

    ``keep_clear`` (x0, y0, x1, y1) is where the hand plays: clutter is kept out of it, though
    it comes close. ``skin_objects`` "face" puts a face (any skin tone) right beside that
    region, "table" a wooden table top across the lower part of the frame, under the arm.
    """
    from perception.person import skin_tone

    # a neutral wall: any hue but the skin hues
    base = np.array(hsv_to_bgr(rng.uniform(35, 130), rng.uniform(0.05, 0.25), rng.uniform(0.35, 0.7)), float)
    ramp = np.linspace(1.15, 0.8, height)[:, None, None]  # brighter at the top
    image = np.clip(base[None, None, :] * ramp * np.ones((1, width, 1)), 0, 255).astype(np.uint8)
    if clutter:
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
    if "table" in skin_objects:
        _draw_table(image, rng)
    if "face" in skin_objects:
        _draw_face(image, rng, keep_clear, skin_tone(float(rng.uniform(0, 6))))
    return cv2.GaussianBlur(image, (5, 5), 0)


def _draw_table(image: np.ndarray, rng: np.random.Generator) -> None:
    """A wooden table top (skin-like hue, with grain) across the lower 25..45 % of the frame."""
    height, width = image.shape[:2]
    top = int(height * rng.uniform(0.55, 0.75))
    wood = np.array(hsv_to_bgr(rng.uniform(8, 22), rng.uniform(0.35, 0.7), rng.uniform(0.45, 0.85)), float)
    rows = np.arange(height - top, dtype=np.float64)[:, None]
    columns = np.arange(width, dtype=np.float64)[None, :]
    grain = 1.0 + 0.08 * np.sin(columns / rng.uniform(6, 14) + 3 * np.sin(rows / rng.uniform(20, 60)))
    shade = np.linspace(0.9, 1.1, height - top)[:, None]
    image[top:] = np.clip(wood[None, None, :] * (grain * shade)[:, :, None], 0, 255).astype(np.uint8)


def _draw_face(image: np.ndarray, rng: np.random.Generator, keep_clear: tuple[int, int, int, int] | None,
               skin: tuple[int, int, int]) -> None:
    """A face with hair and eyes, beside the hand's region (it may reach into it a little)."""
    height, width = image.shape[:2]
    x0, y0, x1, y1 = keep_clear if keep_clear is not None else (width // 3, height // 3, 2 * width // 3, 2 * height // 3)
    radius = int(rng.uniform(0.12, 0.2) * height)
    side = rng.choice([-1, 1])
    cx = int(x0 - 0.8 * radius if side < 0 else x1 + 0.8 * radius)
    cx = int(np.clip(cx, radius // 2, width - radius // 2))
    cy = int(np.clip(rng.uniform(y0, y1), radius, height - radius))
    hair = hsv_to_bgr(rng.uniform(0, 30), rng.uniform(0.2, 0.7), rng.uniform(0.05, 0.35))
    cv2.ellipse(image, (cx, cy - radius // 5), (int(radius * 0.95), int(radius * 1.2)), 0, 180, 360, hair, -1)
    cv2.ellipse(image, (cx, cy), (int(radius * 0.8), radius), 0, 0, 360, skin, -1)
    cv2.rectangle(image, (cx - radius // 3, cy + int(0.9 * radius)), (cx + radius // 3, min(height - 1, cy + int(1.5 * radius))), skin, -1)
    for eye in (-1, 1):
        cv2.circle(image, (cx + eye * radius // 3, cy - radius // 6), max(2, radius // 10), (30, 30, 30), -1)
    cv2.ellipse(image, (cx, cy + radius // 2), (radius // 4, max(2, radius // 12)), 0, 0, 180, (60, 60, 140), -1)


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
