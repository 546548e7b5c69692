"""Drawing one simulated arm: forearm, sleeve, watch or bracelet, wrist band and the puppet hand.

Shapes are built in the hand's own frame (u along the hand axis, v across it towards the
thumb, both in hand sizes) and mapped to the image with the turn towards the camera
(``tilt_rad``: lengths along u shrink by cos(tilt), the hand grows a little as it comes
closer), so one person's outline is not another's with the colours swapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from perception.person import PersonAppearance

FOREARM_LENGTH = 14.0  # [hand sizes] far enough to reach a frame edge at any placement


@dataclass(frozen=True)
class ArmPose:
    """Where the arm is in one frame: wrist [px], directions [rad] and the mouth opening [rad]."""

    wrist: tuple[float, float]
    hand_angle: float  # direction w -> h in the image [rad] (0 right, pi/2 down)
    arm_angle: float  # direction elbow -> wrist [rad]
    mouth: float  # opening between fingers and thumb [rad]


@dataclass(frozen=True)
class DrawnHand:
    """Ground-truth points of a drawn hand [px]."""

    wrist: tuple[float, float]
    hand_centre: tuple[float, float]
    fingertip1: tuple[float, float]  # tip of the fingers
    fingertip2: tuple[float, float]  # tip of the thumb


class _Frame:
    """Maps (u, v) in hand sizes, about ``origin`` along ``angle``, to image pixels."""

    def __init__(self, origin: np.ndarray, angle: float, person: PersonAppearance, mirrored: bool) -> None:
        scale = person.hand_size_px * (1.0 + 0.25 * math.sin(person.tilt_rad))
        along = math.cos(person.tilt_rad)
        axis = np.array([math.cos(angle), math.sin(angle)])
        normal = np.array([-axis[1], axis[0]]) * (-1.0 if mirrored else 1.0)
        self.origin = origin
        self.matrix = np.stack([axis * scale * along, normal * scale], axis=1)  # (2, 2): columns u, v

    def points(self, uv: np.ndarray) -> np.ndarray:
        """(k, 2) image points [px] of (k, 2) local points."""
        points: npt.NDArray[np.float64] = uv @ self.matrix.T + self.origin
        return points


def _ellipse_uv(centre: tuple[float, float], half_u: float, half_v: float, angle: float = 0.0, count: int = 28) -> np.ndarray:
    t = np.linspace(0, 2 * math.pi, count, endpoint=False)
    local = np.stack([half_u * np.cos(t), half_v * np.sin(t)], axis=1)
    c, s = math.cos(angle), math.sin(angle)
    uv: npt.NDArray[np.float64] = local @ np.array([[c, s], [-s, c]]) + np.array(centre)
    return uv


def _jaw_uv(base: np.ndarray, angle: float, length: float, width: float, style: str) -> np.ndarray:
    """Outline of one jaw (fingers or thumb) from ``base`` along ``angle``."""
    if style == "ellipses":
        centre = base + 0.5 * length * np.array([math.cos(angle), math.sin(angle)])
        return _ellipse_uv((float(centre[0]), float(centre[1])), 0.55 * length, width, angle)
    direction = np.array([math.cos(angle), math.sin(angle)])
    across = np.array([-direction[1], direction[0]])
    tip = base + direction * length
    tip_width = 0.55 * width
    arc = np.linspace(-math.pi / 2, math.pi / 2, 9)
    rounded = tip + tip_width * (np.cos(arc)[:, None] * direction + np.sin(arc)[:, None] * across)
    back = base - direction * 0.1 * length
    return np.vstack([back - across * width, rounded, back + across * width])


def draw_arm(image: np.ndarray, person: PersonAppearance, pose: ArmPose) -> DrawnHand:
    """Draw forearm, clothing, accessory, hand and band for ``pose`` into ``image`` (in place)."""
    wrist = np.array(pose.wrist, dtype=np.float64)
    mirrored = person.mirrored
    arm = _Frame(wrist, pose.arm_angle, person, mirrored)
    hand = _Frame(wrist, pose.hand_angle, person, mirrored)
    skin = person.skin_bgr
    band_half = 0.5 * person.band_width
    # forearm: tapered from the wrist back past the frame edge
    half_wrist, half_far = 0.5 * person.forearm_width, 0.68 * person.forearm_width
    forearm = np.array([[0.05, -half_wrist], [0.05, half_wrist], [-FOREARM_LENGTH, half_far], [-FOREARM_LENGTH, -half_far]])
    _fill(image, arm.points(forearm), skin)
    if person.sleeve != "bare":
        start = band_half + (person.sleeve_start if person.sleeve == "partly_bare" else min(person.sleeve_start, 0.3))
        _draw_sleeve(image, arm, person, start, half_wrist, half_far)
    else:
        _draw_sleeve(image, arm, person, 7.0, half_wrist, half_far)  # a short sleeve near the elbow
    if person.accessory != "none":
        _draw_accessory(image, arm, person, band_half, half_wrist)
    # the hand: palm, thumb, fingers (the thumb a shade darker, as it is turned from the light)
    size_u = person.palm_length
    palm = np.array([size_u + 0.15, 0.0])
    thumb_angle = person.talk_thumb_share * pose.mouth
    finger_angle = -(1.0 - person.talk_thumb_share) * pose.mouth
    thumb_base = palm + np.array([0.0, 0.28])
    finger_base = palm + np.array([0.0, -0.12])
    thumb_style = "ellipses" if person.hand_style == "ellipses" else "polygon"
    shade = tuple(int(c * 0.88) for c in skin)
    _fill(image, hand.points(_jaw_uv(thumb_base, thumb_angle, person.thumb_length, person.thumb_width, thumb_style)), shade)
    _fill(image, hand.points(_ellipse_uv((float(palm[0]), float(palm[1])), size_u, person.palm_width)), skin)
    finger_tip = _draw_fingers(image, hand, person, finger_base, finger_angle)
    thumb_tip = thumb_base + person.thumb_length * np.array([math.cos(thumb_angle), math.sin(thumb_angle)])
    # the band last: it covers the joint of forearm and palm
    band = np.array([[-band_half, -0.5 * person.band_length], [band_half, -0.5 * person.band_length],
                     [band_half, 0.5 * person.band_length], [-band_half, 0.5 * person.band_length]])
    _fill(image, arm.points(band), person.marker_bgr)
    points = hand.points(np.array([[0.0, 0.0], palm, finger_tip, thumb_tip]))
    return DrawnHand(*(tuple(float(c) for c in p) for p in points))  # type: ignore[arg-type]


def _draw_fingers(image: np.ndarray, hand: _Frame, person: PersonAppearance, base: np.ndarray, angle: float) -> np.ndarray:
    """The upper jaw; returns the local point of its tip (the longest finger's)."""
    length, width = person.finger_length, person.finger_width
    direction = np.array([math.cos(angle), math.sin(angle)])
    if person.hand_style != "fingers" or person.finger_count == 1:
        _fill(image, hand.points(_jaw_uv(base, angle, length, width, person.hand_style)), person.skin_bgr)
        return base + length * direction
    count = int(person.finger_count)
    across = np.array([-direction[1], direction[0]])
    finger_width = 1.25 * width / count
    tip = base + length * direction
    for index in range(count):
        offset = (index - (count - 1) / 2) / max(1, count - 1)  # -0.5..0.5
        spread = angle - 0.05 * offset
        finger_length = length * (1.0 - 0.18 * abs(offset) * 2 + 0.04 * offset)
        finger_base = base + across * (offset * 1.4 * width)
        _fill(image, hand.points(_jaw_uv(finger_base, spread, finger_length, finger_width, "polygon")), person.skin_bgr)
        if index == 0 or finger_length > np.linalg.norm(tip - base):
            tip = finger_base + finger_length * np.array([math.cos(spread), math.sin(spread)])
    # the fingers' knuckles join the palm
    _fill(image, hand.points(_ellipse_uv((float(base[0]) + 0.2, float(base[1])), 0.35, 0.9 * width)), person.skin_bgr)
    return tip


def _draw_sleeve(image: np.ndarray, arm: _Frame, person: PersonAppearance, start: float, half_wrist: float,
                 half_far: float) -> None:
    """The sleeve from ``start`` hand sizes behind the wrist to past the frame edge (striped if patterned)."""
    def half(u: float) -> float:
        return (half_wrist + (half_far - half_wrist) * min(1.0, u / FOREARM_LENGTH)) * 1.12  # cloth is looser

    far = FOREARM_LENGTH
    outline = np.array([[-start, -half(start)], [-start, half(start)], [-far, half(far)], [-far, -half(far)]])
    _fill(image, arm.points(outline), person.sleeve_bgr)
    if person.sleeve != "patterned":
        return
    stripe = 0.35
    u = start + stripe
    while u < far:
        quad = np.array([[-u, -half(u)], [-u, half(u)], [-(u + stripe), half(u + stripe)], [-(u + stripe), -half(u + stripe)]])
        _fill(image, arm.points(quad), person.pattern_bgr)
        u += 2 * stripe


def _draw_accessory(image: np.ndarray, arm: _Frame, person: PersonAppearance, band_half: float, half_wrist: float) -> None:
    """A watch (strap and face) or a bracelet just behind the band."""
    thickness = 0.28 if person.accessory == "watch" else 0.13
    near = band_half + person.accessory_gap
    far = near + thickness
    width = half_wrist * 1.08
    strap = np.array([[-near, -width], [-near, width], [-far, width], [-far, -width]])
    _fill(image, arm.points(strap), person.accessory_bgr)
    if person.accessory == "watch":
        face = _ellipse_uv((-(near + far) / 2, -0.1), 0.3, 0.3)
        _fill(image, arm.points(face), (170, 170, 175))
        _fill(image, arm.points(_ellipse_uv((-(near + far) / 2, -0.1), 0.22, 0.22)), (235, 235, 235))


def _fill(image: np.ndarray, points: np.ndarray, colour: tuple[int, ...]) -> None:
    cv2.fillPoly(image, [np.round(points * 4).astype(np.int32)], colour, cv2.LINE_AA, shift=2)
