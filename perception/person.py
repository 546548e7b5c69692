"""How one simulated participant looks and moves in front of the synthetic camera.

Every per-person factor is a named field with a documented range (``RANGES``), so a
benchmark can sweep it: hand shape (palm, finger and thumb lengths and widths, how many
fingers show, how the outline is drawn), skin tone, the wrist marker's colour and width,
clothing (dark, bare, partly bare, skin-toned, patterned or marker-coloured sleeves), a watch
or bracelet next to the band, which way the arm points (from any frame edge) and how far it
turns towards or away from the camera, and the rate, amplitude, waveform and rhythm of each
gesture. ``PersonAppearance.random(rng)`` draws every factor over its whole range; the same
generator state always gives the same person.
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

SLEEVES: tuple[str, ...] = ("dark", "bare", "partly_bare", "skin_toned", "patterned", "marker_coloured")
"""Clothing of the forearm: a dark sleeve up to the band, a bare forearm, a sleeve pushed up
(``sleeve_start`` hand sizes behind the band), a skin-toned, a striped, or a marker-coloured sleeve."""
ACCESSORIES: tuple[str, ...] = ("none", "watch", "bracelet")
HAND_STYLES: tuple[str, ...] = ("ellipses", "polygon", "fingers")
"""How the outline is built: smooth ellipses, a tapered polygon, or separate fanned fingers."""

# Documented range of each numeric factor (what ``random`` draws from; the constructor accepts any
# value in the validated bounds of ``__post_init__``).
RANGES: dict[str, tuple[float, float]] = {
    "hand_size_px": (24.0, 60.0),  # palm half-length at 640x480 [px]
    "palm_length": (0.7, 0.95),  # palm half-length / hand size
    "palm_width": (0.45, 0.65),  # palm half-width / hand size
    "finger_length": (1.2, 1.9),  # upper jaw (fingers) / hand size
    "finger_width": (0.2, 0.36),
    "thumb_length": (0.8, 1.3),  # lower jaw (thumb) / hand size
    "thumb_width": (0.15, 0.26),
    "finger_count": (1, 4),  # fingers drawn apart in the "fingers" style
    "band_width": (0.3, 0.7),  # band thickness along the arm / hand size
    "band_length": (1.1, 1.45),  # band length across the arm / hand size
    "forearm_width": (1.0, 1.35),  # forearm thickness at the wrist / hand size
    "sleeve_start": (1.2, 4.0),  # hand sizes from the band to a pushed-up sleeve's edge
    "accessory_gap": (0.0, 0.6),  # hand sizes from the band to the watch or bracelet
    "arm_direction_rad": (-math.pi, math.pi),  # direction the hand points (0 right, pi/2 down the image)
    "tilt_rad": (-0.6, 0.6),  # turn towards (+) or away from (-) the camera: foreshortening
    "base_pitch_rad": (-0.35, 0.1),  # hand pitch at rest about the arm direction
    "nod_rate_hz": (1.2, 3.0),
    "nod_amplitude_rad": (0.18, 0.45),
    "nod_arm_share": (0.0, 0.5),  # part of a Nod made by moving the forearm rather than the wrist
    "talk_rate_hz": (1.6, 3.6),
    "talk_amplitude_rad": (0.35, 0.75),
    "talk_thumb_share": (0.35, 0.85),  # part of the mouth opening made by the thumb
    "rest_mouth_rad": (0.02, 0.14),
    "rhythm_jitter": (0.0, 0.3),  # relative wander of the gesture rate
    "wave_shape": (0.5, 1.3),  # exponent of |sin|: < 1 sharp turns, > 1 dwell at the ends
    "drift_px": (0.5, 5.0),  # slow wander of a still hand [px]
}


def hsv_to_bgr(hue_cv: float, saturation: float, value: float) -> tuple[int, int, int]:
    """BGR uint8 triple of an OpenCV-style HSV colour (hue 0..180, saturation and value 0..1)."""
    red, green, blue = colorsys.hsv_to_rgb((hue_cv % 180.0) / 180.0, saturation, value)
    return (round(blue * 255), round(green * 255), round(red * 255))


def skin_tone(position: float) -> tuple[int, int, int]:
    """BGR skin colour at ``position`` in 0..6 along SKIN_TONES_BGR (lightest to darkest)."""
    position = min(max(position, 0.0), len(SKIN_TONES_BGR) - 1.0)
    low = int(math.floor(position))
    high = min(low + 1, len(SKIN_TONES_BGR) - 1)
    blend = position - low
    return tuple(int(round((1 - blend) * a + blend * b)) for a, b in zip(SKIN_TONES_BGR[low], SKIN_TONES_BGR[high]))  # type: ignore[return-value]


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
    base_pitch_rad: float = -0.25  # hand pitch at rest about the arm direction (<0 = up for a rightward hand)
    # --- shape
    palm_length: float = 0.8
    thumb_width: float = 0.2
    finger_count: int = 1
    hand_style: str = "ellipses"
    band_width: float = 0.45
    band_length: float = 1.25
    forearm_width: float = 1.1
    # --- clothing and accessories
    sleeve: str = "dark"
    sleeve_start: float = 0.1  # hand sizes from the band to the sleeve's edge ("partly_bare"; others fixed)
    pattern_bgr: tuple[int, int, int] = (200, 200, 200)  # second colour of a patterned sleeve
    accessory: str = "none"
    accessory_bgr: tuple[int, int, int] = (40, 40, 40)
    accessory_gap: float = 0.2
    # --- how the arm is held
    arm_direction_rad: float = 0.0  # 0: the hand points right, the arm enters from the left
    mirrored: bool = False  # thumb on the other side of the hand axis (the other hand)
    tilt_rad: float = 0.0
    # --- how the gestures are made
    nod_arm_share: float = 0.15
    talk_thumb_share: float = 0.65
    rhythm_jitter: float = 0.08
    wave_shape: float = 0.7

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name.endswith("_bgr"):
                if len(value) != 3 or not all(0 <= int(c) <= 255 for c in value):
                    raise ValueError(f"PersonAppearance.{field.name}: {value!r} is not a BGR triple 0..255")
            elif isinstance(value, str):
                continue
            elif not math.isfinite(float(value)):
                raise ValueError(f"PersonAppearance.{field.name}: {value!r} is not finite")
        if not 8.0 <= self.hand_size_px <= 150.0:
            raise ValueError(f"PersonAppearance.hand_size_px: {self.hand_size_px} outside 8..150")
        for name in ("finger_length", "thumb_length", "finger_width", "palm_width", "palm_length", "thumb_width",
                     "band_width", "band_length", "forearm_width"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"PersonAppearance.{name}: must be > 0")
        for name in ("nod_rate_hz", "talk_rate_hz"):
            if not 0.1 <= getattr(self, name) <= 10.0:
                raise ValueError(f"PersonAppearance.{name}: {getattr(self, name)} outside 0.1..10 Hz")
        for name, allowed in (("sleeve", SLEEVES), ("accessory", ACCESSORIES), ("hand_style", HAND_STYLES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"PersonAppearance.{name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")
        if not 1 <= int(self.finger_count) <= 4:
            raise ValueError(f"PersonAppearance.finger_count: {self.finger_count} outside 1..4")
        if not abs(self.tilt_rad) <= 1.2:
            raise ValueError(f"PersonAppearance.tilt_rad: {self.tilt_rad} outside -1.2..1.2")
        for name in ("nod_arm_share", "talk_thumb_share", "rhythm_jitter"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PersonAppearance.{name}: {getattr(self, name)} outside 0..1")
        if not 0.2 <= self.wave_shape <= 3.0:
            raise ValueError(f"PersonAppearance.wave_shape: {self.wave_shape} outside 0.2..3")

    @classmethod
    def random(cls, rng: np.random.Generator) -> PersonAppearance:
        """A person with every factor drawn over its documented range; deterministic for ``rng``."""
        def draw(name: str) -> float:
            low, high = RANGES[name]
            return float(rng.uniform(low, high))

        skin = skin_tone(float(rng.uniform(0.0, len(SKIN_TONES_BGR) - 1.0)))
        marker_hue = float(rng.choice(MARKER_HUES)) + rng.uniform(-4.0, 4.0)
        marker = hsv_to_bgr(marker_hue, rng.uniform(0.75, 1.0), rng.uniform(0.7, 1.0))
        sleeve = str(rng.choice(SLEEVES))
        accessory = str(rng.choice(ACCESSORIES, p=[0.5, 0.25, 0.25]))
        values = {name: draw(name) for name in RANGES if name not in ("finger_count",)}
        values["finger_count"] = int(rng.integers(1, 5))
        return cls(
            skin_bgr=skin,
            marker_bgr=marker,
            sleeve_bgr=sleeve_colour(sleeve, skin, marker, rng),
            pattern_bgr=hsv_to_bgr(rng.uniform(0, 180), rng.uniform(0.0, 0.6), rng.uniform(0.5, 1.0)),
            sleeve=sleeve,
            accessory=accessory,
            accessory_bgr=accessory_colour(accessory, rng),
            hand_style=str(rng.choice(HAND_STYLES)),
            mirrored=bool(rng.random() < 0.3),
            **values,  # type: ignore[arg-type]
        )

    def to_dict(self) -> dict[str, object]:
        """Plain-JSON form (tuples become lists)."""
        return {key: (list(value) if isinstance(value, tuple) else value) for key, value in asdict(self).items()}


def sleeve_colour(sleeve: str, skin: tuple[int, int, int], marker: tuple[int, int, int],
                  rng: np.random.Generator) -> tuple[int, int, int]:
    """A sleeve colour for the clothing kind ``sleeve`` (the skin shows through for bare arms)."""
    if sleeve == "skin_toned":  # a beige jumper: the skin's hue, a little paler or darker
        factor = float(rng.uniform(0.85, 1.15))
        return tuple(int(min(255, max(0, c * factor + rng.uniform(-12, 12)))) for c in skin)  # type: ignore[return-value]
    if sleeve == "marker_coloured":
        factor = float(rng.uniform(0.8, 1.0))
        return tuple(int(c * factor) for c in marker)  # type: ignore[return-value]
    if sleeve == "patterned":
        return hsv_to_bgr(rng.uniform(0, 180), rng.uniform(0.2, 0.7), rng.uniform(0.2, 0.8))
    return hsv_to_bgr(rng.uniform(0, 180), rng.uniform(0.0, 0.35), rng.uniform(0.12, 0.5))


def accessory_colour(accessory: str, rng: np.random.Generator) -> tuple[int, int, int]:
    """A watch strap (dark leather, metal) or a bracelet (gold, silver, a bright bead colour)."""
    if accessory == "bracelet":
        kind = int(rng.integers(3))
        if kind == 0:
            return hsv_to_bgr(rng.uniform(18, 28), rng.uniform(0.5, 0.8), rng.uniform(0.6, 0.9))  # gold
        if kind == 1:
            return hsv_to_bgr(0, 0, rng.uniform(0.6, 0.85))  # silver
        return hsv_to_bgr(rng.uniform(0, 180), rng.uniform(0.6, 1.0), rng.uniform(0.5, 0.9))  # beads
    return hsv_to_bgr(rng.uniform(0, 30), rng.uniform(0.0, 0.5), rng.uniform(0.08, 0.35))
