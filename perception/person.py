"""How one simulated participant looks and moves in front of the synthetic camera.

Per-person variation (issue 3, item 2): hand size and shape, skin tone, wrist-marker colour,
sleeve colour, and the rate and amplitude of each gesture. ``PersonAppearance.random(rng)``
draws a plausible person; the same generator state always gives the same person.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

# Skin tones (BGR), lightest to darkest; a person's tone is a blend of two neighbours.
SKIN_TONES_BGR: tuple[tuple[int, int, int], ...] = (
    (190, 205, 245),
    (160, 185, 230),
    (120, 160, 215),
    (95, 135, 190),
    (70, 105, 160),
    (50, 80, 125),
    (40, 60, 95),
)

# Marker hues in OpenCV units (0..180), kept away from skin hues (about 0..25 and 165..180).
MARKER_HUES: tuple[int, ...] = (35, 50, 60, 75, 90, 105, 115, 125, 140, 150)


def hsv_to_bgr(hue_cv: float, saturation: float, value: float) -> tuple[int, int, int]:
    """BGR uint8 triple of an OpenCV-style HSV colour (hue 0..180, saturation and value 0..1)."""
    red, green, blue = colorsys.hsv_to_rgb((hue_cv % 180.0) / 180.0, saturation, value)
    return (round(blue * 255), round(green * 255), round(red * 255))


@dataclass(frozen=True)
class PersonAppearance:
    """Appearance and gesture style of one simulated participant (lengths in pixels at 640x480)."""

    hand_size_px: float = 40.0  # palm half-length; every other length scales with it
    finger_length: float = 1.5  # upper jaw (fingers) length / hand size
    thumb_length: float = 1.1  # lower jaw (thumb) length / hand size
    finger_width: float = 0.28  # half-width of the fingers / hand size
    palm_width: float = 0.55  # palm half-width / hand size
    skin_bgr: tuple[int, int, int] = (120, 160, 215)
    marker_bgr: tuple[int, int, int] = (40, 200, 40)
    sleeve_bgr: tuple[int, int, int] = (70, 60, 60)
    nod_rate_hz: float = 2.0
    nod_amplitude_rad: float = 0.30  # pitch of the hand about the wrist, peak
    talk_rate_hz: float = 2.6
    talk_amplitude_rad: float = 0.50  # opening of the thumb from the fingers, peak
    rest_mouth_rad: float = 0.08  # mouth opening at rest
    drift_px: float = 3.0  # slow wander of a still hand
    base_pitch_rad: float = -0.25  # hand direction at rest (0 = pointing right, <0 = up)

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name.endswith("_bgr"):
                if len(value) != 3 or not all(0 <= int(c) <= 255 for c in value):
                    raise ValueError(f"PersonAppearance.{field.name}: {value!r} is not a BGR triple 0..255")
            elif not math.isfinite(float(value)):
                raise ValueError(f"PersonAppearance.{field.name}: {value!r} is not finite")
        if not 8.0 <= self.hand_size_px <= 150.0:
            raise ValueError(f"PersonAppearance.hand_size_px: {self.hand_size_px} outside 8..150")
        for name in ("finger_length", "thumb_length", "finger_width", "palm_width"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"PersonAppearance.{name}: must be > 0")
        for name in ("nod_rate_hz", "talk_rate_hz"):
            if not 0.1 <= getattr(self, name) <= 10.0:
                raise ValueError(f"PersonAppearance.{name}: {getattr(self, name)} outside 0.1..10 Hz")

    @classmethod
    def random(cls, rng: np.random.Generator) -> PersonAppearance:
        """A plausible random person; deterministic for the generator's state."""
        tone_position = rng.uniform(0.0, len(SKIN_TONES_BGR) - 1.0)
        low = int(math.floor(tone_position))
        high = min(low + 1, len(SKIN_TONES_BGR) - 1)
        blend = tone_position - low
        skin = tuple(
            int(round((1 - blend) * a + blend * b)) for a, b in zip(SKIN_TONES_BGR[low], SKIN_TONES_BGR[high])
        )
        marker_hue = float(rng.choice(MARKER_HUES)) + rng.uniform(-4.0, 4.0)
        marker = hsv_to_bgr(marker_hue, rng.uniform(0.75, 1.0), rng.uniform(0.7, 1.0))
        # clothing: greys, greens and blues (a skin-toned sleeve would join the hand's blob)
        sleeve = hsv_to_bgr(rng.uniform(35, 130), rng.uniform(0.0, 0.3), rng.uniform(0.15, 0.45))
        return cls(
            hand_size_px=float(rng.uniform(28.0, 52.0)),
            finger_length=float(rng.uniform(1.3, 1.8)),
            thumb_length=float(rng.uniform(0.9, 1.25)),
            finger_width=float(rng.uniform(0.24, 0.34)),
            palm_width=float(rng.uniform(0.48, 0.62)),
            skin_bgr=skin,  # type: ignore[arg-type]
            marker_bgr=marker,
            sleeve_bgr=sleeve,
            nod_rate_hz=float(rng.uniform(1.6, 2.6)),
            nod_amplitude_rad=float(rng.uniform(0.22, 0.40)),
            talk_rate_hz=float(rng.uniform(2.0, 3.2)),
            talk_amplitude_rad=float(rng.uniform(0.40, 0.65)),
            rest_mouth_rad=float(rng.uniform(0.04, 0.12)),
            drift_px=float(rng.uniform(1.0, 4.0)),
            base_pitch_rad=float(rng.uniform(-0.45, -0.05)),
        )

    def to_dict(self) -> dict[str, object]:
        """Plain-JSON form (tuples become lists)."""
        return {key: (list(value) if isinstance(value, tuple) else value) for key, value in asdict(self).items()}
