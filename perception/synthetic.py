"""The synthetic camera: what a camera sees of a participant's hand playing shadow puppets.

The hand is seen from the side as a shadow-puppet "head": a palm, an upper jaw (the fingers
together) and a lower jaw (the thumb), with a coloured band on the wrist and a sleeve behind
it (III-A, Fig. 1a). Nod pitches the whole hand up and down about the wrist; Talk opens and
closes the mouth between fingers and thumb; None holds still with a slow drift. Gestures
blend in and out over a few frames, as a person's do. Every frame carries its ground-truth
label; a camera is deterministic for its seed and the sequence of ``set_gesture`` calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from perception.exceptions import SourceError
from perception.frames import FramePacket, FrameSource
from perception.labels import GESTURES, NOD, NONE, TALK, check_gesture
from perception.person import PersonAppearance, hsv_to_bgr
from perception.scene import Nuisances, noise_bank, render_background
from perception.timeline import Timeline

BLEND_PER_FRAME = 0.4  # how fast a gesture's strength follows the commanded gesture (at 30 fps)


@dataclass(frozen=True)
class HandPose:
    """Ground-truth kinematic points of one rendered frame [px], and whether the hand is in view."""

    wrist: tuple[float, float]
    hand_centre: tuple[float, float]
    fingertip1: tuple[float, float]  # tip of the fingers (upper jaw)
    fingertip2: tuple[float, float]  # tip of the thumb (lower jaw)
    visible: bool  # the palm is inside the image
    occluded: bool = False  # an object passes in front of the hand


def _wave(phase: float) -> float:
    """A periodic motion between a sine and a triangle wave (people do not dwell at the ends)."""
    sine = math.sin(phase)
    return math.copysign(abs(sine) ** 0.7, sine)


class SyntheticCamera(FrameSource):
    """Renders frames of one simulated person; a FrameSource (``read``) and a renderer (``render_next``).

    ``timeline`` drives the gesture offline (frames past its end show None; ``n_frames``
    ends the source there, else it is endless); ``set_gesture(label)`` drives it live and
    overrides the timeline from then on.
    """

    def __init__(
        self,
        person: PersonAppearance | None = None,
        seed: int = 0,
        *,
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        timeline: Timeline | None = None,
        nuisances: Nuisances | None = None,
        n_frames: int | None = None,
    ) -> None:
        if not (64 <= width <= 4096 and 64 <= height <= 4096):
            raise ValueError(f"SyntheticCamera: size {width}x{height} outside 64..4096")
        if not (1.0 <= fps <= 240.0):
            raise ValueError(f"SyntheticCamera: fps {fps} outside 1..240")
        if n_frames is not None and n_frames < 0:
            raise ValueError("SyntheticCamera: n_frames must be >= 0")
        self.person = person if person is not None else PersonAppearance.random(np.random.default_rng(seed))
        self.seed = int(seed)
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.timeline = timeline
        self.nuisances = nuisances if nuisances is not None else Nuisances()
        self.n_frames = n_frames
        self.name = f"synthetic:{self.seed}"
        self._open()

    # ----------------------------------------------------------------- state
    def _open(self) -> None:
        place_rng = np.random.default_rng([self.seed, 3])
        self._rest = ((0.32 + 0.1 * place_rng.uniform(-1, 1)) * self.width, (0.55 + 0.08 * place_rng.uniform(-1, 1)) * self.height)
        reach = 3.6 * self.person.hand_size_px
        keep_clear = (int(self._rest[0] - reach * 0.6), int(self._rest[1] - reach), int(self._rest[0] + reach * 1.2),
                      int(self._rest[1] + reach * 0.8))
        scene_rng = np.random.default_rng([self.seed, 1])
        self._background = render_background(self.width, self.height, scene_rng, self.nuisances.clutter, keep_clear)
        self._noise = noise_bank(self.width, self.height, self.nuisances.noise_sigma, scene_rng)
        self._rng = np.random.default_rng([self.seed, 2])
        self._frame = 0
        self._live: str | None = None
        self._strength = {gesture: (1.0 if gesture == NONE else 0.0) for gesture in GESTURES}
        self._nod_phase = float(self._rng.uniform(0, 2 * math.pi))
        self._talk_phase = 0.0
        self._drift_phase = self._rng.uniform(0, 2 * math.pi, size=4)
        self._light_phase = float(self._rng.uniform(0, 2 * math.pi))
        self._tint_phase = self._rng.uniform(0, 2 * math.pi, size=3)
        self._occlusion: tuple[int, int, tuple[int, int, int], float] | None = None  # end, length, colour, side
        self._leave: tuple[int, int, float] | None = None  # start, length, direction
        self._previous_tip: tuple[float, float] | None = None
        self._closed = False
        self.last_pose: HandPose | None = None

    def set_gesture(self, label: str) -> None:
        """Perform ``label`` ("Nod", "Talk" or "None") from the next frame on (live driving)."""
        try:
            self._live = check_gesture(label, "SyntheticCamera.set_gesture")
        except ValueError as error:
            raise SourceError(str(error)) from None

    @property
    def frame_index(self) -> int:
        """Index of the next frame to be rendered."""
        return self._frame

    def gesture_at_next_frame(self) -> str:
        """The commanded gesture of the next frame (its ground-truth label)."""
        if self._live is not None:
            return self._live
        if self.timeline is not None:
            return self.timeline.gesture_at(self._frame)
        return NONE

    # ----------------------------------------------------------------- FrameSource
    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        """Render the next frame (never blocks); None after ``n_frames`` frames."""
        if self._closed:
            raise SourceError(f"{self.name}: source is closed")
        if self.n_frames is not None and self._frame >= self.n_frames:
            return None
        return self.render_next()

    def close(self) -> None:
        self._closed = True

    def reopen(self) -> None:
        """Start again from frame 0: the same seed gives the same frames."""
        self._open()

    # ----------------------------------------------------------------- rendering
    def render_next(self) -> FramePacket:
        """Render and return the next frame, advancing the camera's clock by one frame."""
        index = self._frame
        gesture = self.gesture_at_next_frame()
        person, nuisance = self.person, self.nuisances
        dt = 1.0 / self.fps
        t = index * dt
        blend = 1.0 - (1.0 - BLEND_PER_FRAME) ** (30.0 * dt)
        for name in GESTURES:
            target = 1.0 if name == gesture else 0.0
            self._strength[name] += (target - self._strength[name]) * blend
        rate_jitter = 1.0 + 0.08 * math.sin(0.9 * t + self._drift_phase[3])
        self._nod_phase += 2 * math.pi * person.nod_rate_hz * rate_jitter * dt
        if self._strength[TALK] > 0.02:
            self._talk_phase += 2 * math.pi * person.talk_rate_hz * rate_jitter * dt
        nod = self._strength[NOD] * _wave(self._nod_phase)
        pitch = person.base_pitch_rad + person.nod_amplitude_rad * nod
        mouth = person.rest_mouth_rad + self._strength[TALK] * person.talk_amplitude_rad * (
            0.5 - 0.5 * math.cos(self._talk_phase)
        )
        size = person.hand_size_px
        drift = person.drift_px
        wrist_x = self._rest[0] + drift * math.sin(0.7 * t + self._drift_phase[0]) + drift * 0.3 * math.sin(
            2.3 * t + self._drift_phase[2]
        )
        wrist_y = self._rest[1] + drift * math.sin(0.53 * t + self._drift_phase[1]) + 0.12 * size * nod
        wrist_x += self._leave_offset(index)
        pose = self._draw_hand(wrist_x, wrist_y, pitch, mouth)
        image = self._image
        occluded = self._apply_nuisances(image, index, t, pose)
        self.last_pose = replace(pose, occluded=occluded)
        self._frame += 1
        return FramePacket(image=image, index=index, timestamp_s=t, truth=gesture)

    def _leave_offset(self, index: int) -> float:
        """Horizontal offset [px] of the whole arm while the hand is leaving the frame."""
        nuisance = self.nuisances
        if self._leave is None and nuisance.leaves_per_min > 0:
            if self._rng.random() < nuisance.leaves_per_min / (60.0 * self.fps):
                low, high = nuisance.leave_frames
                self._leave = (index, int(self._rng.integers(low, high + 1)), float(self._rng.choice([-1.0, 1.0])))
        if self._leave is None:
            return 0.0
        start, length, direction = self._leave
        ramp = 5
        elapsed = index - start
        if elapsed >= length + 2 * ramp:
            self._leave = None
            return 0.0
        fraction = min(1.0, elapsed / ramp, (length + 2 * ramp - elapsed) / ramp)
        distance = self.width * 0.95 if direction > 0 else self.width * 0.75
        return direction * distance * fraction

    def _draw_hand(self, wrist_x: float, wrist_y: float, pitch: float, mouth: float) -> HandPose:
        person = self.person
        size = person.hand_size_px
        image = self._background.copy()
        self._image = image
        axis = np.array([math.cos(pitch), math.sin(pitch)])
        normal = np.array([-axis[1], axis[0]])  # points "down" on screen for a rightward hand
        wrist = np.array([wrist_x, wrist_y])
        # sleeve behind the wrist band
        elbow = wrist - axis * 6.0 * size + np.array([0.0, 2.0 * size])
        cv2.line(image, _pt(wrist - axis * 0.1 * size), _pt(elbow), person.sleeve_bgr, max(2, int(1.1 * size)))
        palm = wrist + axis * 0.95 * size
        finger_dir = _rotate(axis, -0.35 * mouth)
        thumb_dir = _rotate(axis, 0.65 * mouth)
        finger_base = palm - normal * 0.12 * size
        finger_tip = finger_base + finger_dir * person.finger_length * size
        thumb_base = palm + normal * 0.28 * size
        thumb_tip = thumb_base + thumb_dir * person.thumb_length * size
        skin = person.skin_bgr
        shade = tuple(int(c * 0.9) for c in skin)
        _ellipse(image, thumb_base + thumb_dir * 0.5 * person.thumb_length * size,
                 0.55 * person.thumb_length * size, 0.2 * size, thumb_dir, shade)
        _ellipse(image, palm, 0.8 * size, person.palm_width * size, axis, skin)
        _ellipse(image, finger_base + finger_dir * 0.5 * person.finger_length * size,
                 0.55 * person.finger_length * size, person.finger_width * size, finger_dir, skin)
        # wrist band (drawn last: it covers the joint of sleeve and palm)
        band = cv2.boxPoints(((float(wrist[0]), float(wrist[1])), (0.45 * size, 1.25 * size), math.degrees(pitch)))
        cv2.fillConvexPoly(image, band.astype(np.int32), person.marker_bgr)
        visible = 0 <= palm[0] < self.width and 0 <= palm[1] < self.height
        return HandPose(
            wrist=(float(wrist[0]), float(wrist[1])),
            hand_centre=(float(palm[0]), float(palm[1])),
            fingertip1=(float(finger_tip[0]), float(finger_tip[1])),
            fingertip2=(float(thumb_tip[0]), float(thumb_tip[1])),
            visible=bool(visible),
        )

    def _apply_nuisances(self, image: np.ndarray, index: int, t: float, pose: HandPose) -> bool:
        """Blur, occlusion, lighting and noise, in place; True while an object hides the hand."""
        nuisance = self.nuisances
        size = self.person.hand_size_px
        centre = pose.hand_centre
        # the hand region (for blur and occlusion), clipped to the image
        half = int(2.2 * size)
        x0, x1 = max(0, int(centre[0]) - half), min(self.width, int(centre[0]) + half)
        y0, y1 = max(0, int(centre[1]) - half), min(self.height, int(centre[1]) + half)
        if x1 - x0 > 4 and y1 - y0 > 4:
            region = image[y0:y1, x0:x1]
            kernel = 3
            if nuisance.motion_blur and self._previous_tip is not None:
                speed = math.dist(self._previous_tip, pose.fingertip1)
                kernel = int(min(9, max(3, round(speed * 0.6)))) | 1
            cv2.blur(region, (kernel, kernel), dst=region)
        self._previous_tip = pose.fingertip1
        if self._occlusion is None and nuisance.occlusions_per_min > 0:
            if self._rng.random() < nuisance.occlusions_per_min / (60.0 * self.fps):
                low, high = nuisance.occlusion_frames
                length = int(self._rng.integers(low, high + 1))
                colour = hsv_to_bgr(float(self._rng.uniform(0, 180)), float(self._rng.uniform(0, 0.4)),
                                    float(self._rng.uniform(0.15, 0.6)))
                self._occlusion = (index + length, length, colour, float(self._rng.uniform(-1, 1)))  # type: ignore[assignment]
        occluded = self._occlusion is not None
        if self._occlusion is not None:
            end, length, colour, side = self._occlusion
            progress = 1.0 - (end - index) / length  # 0 -> 1 while it passes
            cx = centre[0] + (progress - 0.5) * 1.5 * size + side * 0.3 * size
            cv2.rectangle(image, (int(cx - 1.4 * size), int(centre[1] - 2.5 * size)),
                          (int(cx + 1.4 * size), int(centre[1] + 2.5 * size)), colour, -1)
            if index + 1 >= end:
                self._occlusion = None
        if nuisance.lighting_amplitude > 0 or nuisance.tint_amplitude > 0:
            gain = 1.0 + nuisance.lighting_amplitude * math.sin(2 * math.pi * t / nuisance.lighting_period_s + self._light_phase)
            tint = [1.0 + nuisance.tint_amplitude * math.sin(0.37 * t + phase) for phase in self._tint_phase]
            colour_matrix = np.diag([gain * tint[0], gain * tint[1], gain * tint[2]]).astype(np.float32)
            cv2.transform(image, colour_matrix, dst=image)
        if self._noise:
            positive, negative = self._noise[int(self._rng.integers(len(self._noise)))]
            cv2.add(image, positive, dst=image)
            cv2.subtract(image, negative, dst=image)
        return occluded


def _pt(point: np.ndarray) -> tuple[int, int]:
    return (int(round(point[0])), int(round(point[1])))


def _rotate(vector: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1]])


def _ellipse(image: np.ndarray, centre: np.ndarray, half_length: float, half_width: float,
             direction: np.ndarray, colour: tuple[int, ...]) -> None:
    angle = math.degrees(math.atan2(direction[1], direction[0]))
    cv2.ellipse(image, _pt(centre), (max(1, int(half_length)), max(1, int(half_width))), angle, 0, 360, colour, -1)
