"""The synthetic camera: what a camera sees of a participant's hand playing shadow puppets.

The hand is seen from the side as a shadow-puppet "head": a palm, an upper jaw (the fingers)
and a lower jaw (the thumb), with a coloured band on the wrist and the forearm behind it,
bare or clothed (III-A, Fig. 1a; see perception.person for every per-person factor and
perception.scene for the room and camera). Nod pitches the whole hand up and down about the wrist; Talk opens and
closes the mouth between fingers and thumb; None holds still with a slow drift. Gestures
blend in and out over a few frames, as a person's do. Every frame carries its ground-truth
label; a camera is deterministic for its seed and the sequence of ``set_gesture`` calls.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from perception.exceptions import SourceError
from perception.frames import FramePacket, FrameSource
from perception.labels import GESTURES, NOD, NONE, TALK, check_gesture
from perception.arm import ArmPose, draw_arm
from perception.person import PersonAppearance, hsv_to_bgr, skin_tone
from perception.scene import Nuisances, light_field, light_gains, noise_bank, render_background
from perception.timeline import Timeline

BLEND_PER_FRAME = 0.4  # how fast a gesture's strength follows the commanded gesture (at 30 fps)
_SCENE_STATE = frozenset({"_background", "_noise", "_field", "person", "_given_person", "nuisances", "timeline"})
"""Attributes no frame changes (the room, its noise and light, the person, the schedule):
a checkpoint shares them; every other attribute is copied."""


@dataclass(frozen=True)
class HandPose:
    """Ground-truth kinematic points of one rendered frame [px], and whether the hand is in view."""

    wrist: tuple[float, float]
    hand_centre: tuple[float, float]
    fingertip1: tuple[float, float]  # tip of the fingers (upper jaw)
    fingertip2: tuple[float, float]  # tip of the thumb (lower jaw)
    visible: bool  # the palm is inside the image
    occluded: bool = False  # an object passes in front of the hand
    partly_out: bool = False  # some of the hand is beyond the frame edge


def _wave(phase: float, shape: float = 0.7) -> float:
    """A periodic motion: |sin|**shape with its sign (< 1 turns sharply, > 1 dwells at the ends)."""
    sine = math.sin(phase)
    return math.copysign(abs(sine) ** shape, sine)


class SyntheticCamera(FrameSource):
    """Renders frames of one simulated person; a FrameSource (``read``) and a renderer (``render_next``).

    ``timeline`` drives the gesture offline (frames past its end show None; ``n_frames``
    ends the source there, else it is endless); ``set_gesture(label)`` drives it live and
    overrides the timeline from then on. ``scene_seed`` (default ``seed``) seeds the room and
    where the person sits; ``seed`` the rest (motion, noise, events): the same person in the same
    room at another time is the same ``scene_seed`` with another ``seed``.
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
        scene_seed: int | None = None,
    ) -> None:
        if not (64 <= width <= 4096 and 64 <= height <= 4096):
            raise ValueError(f"SyntheticCamera: size {width}x{height} outside 64..4096")
        if not (1.0 <= fps <= 240.0):
            raise ValueError(f"SyntheticCamera: fps {fps} outside 1..240")
        if n_frames is not None and n_frames < 0:
            raise ValueError("SyntheticCamera: n_frames must be >= 0")
        self.person = person if person is not None else PersonAppearance.random(np.random.default_rng(seed))
        self._given_person = self.person  # as given: _open scales it to the frame size (once per open)
        self.seed = int(seed)
        self.scene_seed = int(seed if scene_seed is None else scene_seed)
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.timeline = timeline
        self.nuisances = nuisances if nuisances is not None else Nuisances()
        self.n_frames = n_frames
        self.name = f"synthetic:{self.seed}"
        self._open()

    # ----------------------------------------------------------------- state
    def _open(self) -> None:
        person, nuisance = self._given_person, self.nuisances
        self.person = person
        scale = min(self.width / 640.0, self.height / 480.0)
        self._size = person.hand_size_px * scale
        if scale != 1.0:
            self.person = replace(person, hand_size_px=max(8.0, person.hand_size_px * scale))
            person = self.person
        place_rng = np.random.default_rng([self.scene_seed, 3])
        direction = person.arm_direction_rad
        axis = np.array([math.cos(direction), math.sin(direction)])
        centre = np.array([self.width * (0.5 + 0.14 * place_rng.uniform(-1, 1)),
                           self.height * (0.5 + 0.12 * place_rng.uniform(-1, 1))])
        self._rest = centre - axis * 1.6 * self._size  # the wrist, so the hand sits about the middle
        reach = 3.6 * self._size
        hand_centre = self._rest + axis * 1.7 * self._size
        keep_clear = (int(hand_centre[0] - reach), int(hand_centre[1] - reach), int(hand_centre[0] + reach),
                      int(hand_centre[1] + reach))
        scene_rng = np.random.default_rng([self.scene_seed, 1])
        self._background = render_background(self.width, self.height, scene_rng, nuisance.clutter, keep_clear,
                                             tuple(o for o in nuisance.skin_objects if o != "second_hand"))
        self._noise = noise_bank(self.width, self.height, nuisance.noise_sigma, scene_rng)
        self._gains = light_gains(nuisance.light, nuisance.light_strength)
        self._field = light_field(self.width, self.height, nuisance.light, nuisance.light_strength, scene_rng)
        self._rng = np.random.default_rng([self.seed, 2])
        self._frame = 0
        self._live: str | None = None
        self._strength = {gesture: (1.0 if gesture == NONE else 0.0) for gesture in GESTURES}
        self._nod_phase = float(self._rng.uniform(0, 2 * math.pi))
        self._talk_phase = 0.0
        self._drift_phase = self._rng.uniform(0, 2 * math.pi, size=6)
        self._light_phase = float(self._rng.uniform(0, 2 * math.pi))
        self._tint_phase = self._rng.uniform(0, 2 * math.pi, size=3)
        self._occlusion: tuple[int, int, tuple[int, int, int], float] | None = None  # end, length, colour, side
        self._leave: tuple[int, int, np.ndarray] | None = None  # start, length, offset [px]
        self._passer: tuple[int, int, np.ndarray, np.ndarray, PersonAppearance, bool] | None = None
        self._previous_tip: tuple[float, float] | None = None
        self._closed = False
        self.last_pose: HandPose | None = None

    def checkpoint(self) -> SyntheticCamera:
        """A copy that renders exactly the frames this camera renders from here on, for the same
        ``set_gesture`` calls (to render ahead and go back: sessions.render_ahead). The scene's
        read-only arrays are shared; the motion, the random generator and the events are copied."""
        clone = object.__new__(type(self))
        clone.__dict__.update({name: value if name in _SCENE_STATE else copy.deepcopy(value)
                               for name, value in self.__dict__.items()})
        return clone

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
        person = self.person
        dt = 1.0 / self.fps
        t = index * dt
        blend = 1.0 - (1.0 - BLEND_PER_FRAME) ** (30.0 * dt)
        for name in GESTURES:
            target = 1.0 if name == gesture else 0.0
            self._strength[name] += (target - self._strength[name]) * blend
        phases = self._drift_phase
        rate_jitter = 1.0 + person.rhythm_jitter * (0.6 * math.sin(0.9 * t + phases[3]) + 0.4 * math.sin(2.3 * t + phases[4]))
        self._nod_phase += 2 * math.pi * person.nod_rate_hz * rate_jitter * dt
        if self._strength[TALK] > 0.02:
            self._talk_phase += 2 * math.pi * person.talk_rate_hz * rate_jitter * dt
        nod = self._strength[NOD] * _wave(self._nod_phase, person.wave_shape)
        arm_turn = person.nod_arm_share * person.nod_amplitude_rad * nod
        pitch = person.base_pitch_rad + (1.0 - person.nod_arm_share) * person.nod_amplitude_rad * nod
        opening = 0.5 - 0.5 * math.cos(self._talk_phase)
        mouth = person.rest_mouth_rad + self._strength[TALK] * person.talk_amplitude_rad * opening ** (person.wave_shape / 0.7)
        sign = -1.0 if person.mirrored else 1.0
        arm_angle = person.arm_direction_rad + sign * arm_turn
        size, drift = self._size, person.drift_px
        arm_axis = np.array([math.cos(arm_angle), math.sin(arm_angle)])
        wrist = self._rest + np.array([
            drift * math.sin(0.7 * t + phases[0]) + drift * 0.3 * math.sin(2.3 * t + phases[2]),
            drift * math.sin(0.53 * t + phases[1]),
        ])
        wrist = wrist + sign * np.array([-arm_axis[1], arm_axis[0]]) * 6.0 * size * arm_turn  # the forearm swings
        wrist = wrist + self._leave_offset(index)
        image = self._background.copy()
        passer_in_front = self._draw_passer(image, index, wrist, behind=True)
        drawn = draw_arm(image, person, ArmPose((float(wrist[0]), float(wrist[1])),
                                                person.arm_direction_rad + sign * (arm_turn + pitch), arm_angle, mouth))
        occluded = passer_in_front and self._draw_passer(image, index, wrist, behind=False)
        visible = 0 <= drawn.hand_centre[0] < self.width and 0 <= drawn.hand_centre[1] < self.height
        partly_out = not all(0 <= p[0] < self.width and 0 <= p[1] < self.height
                             for p in (drawn.hand_centre, drawn.fingertip1, drawn.fingertip2))
        pose = HandPose(drawn.wrist, drawn.hand_centre, drawn.fingertip1, drawn.fingertip2, bool(visible), False, partly_out)
        occluded = self._apply_nuisances(image, index, t, pose) or occluded
        self.last_pose = replace(pose, occluded=occluded)
        self._frame += 1
        return FramePacket(image=image, index=index, timestamp_s=t, truth=gesture)

    def _leave_offset(self, index: int) -> np.ndarray:
        """Offset [px] of the whole arm while the hand leaves the frame, wholly or in part."""
        nuisance = self.nuisances
        rate = nuisance.leaves_per_min + nuisance.partial_leaves_per_min
        if self._leave is None and rate > 0 and self._rng.random() < rate / (60.0 * self.fps):
            low, high = nuisance.leave_frames
            length = int(self._rng.integers(low, high + 1))
            angle = float(self._rng.uniform(0, 2 * math.pi))
            direction = np.array([math.cos(angle), math.sin(angle)])
            if self._rng.random() < nuisance.partial_leaves_per_min / rate:
                # push the hand centre to just past an edge (a third to two thirds of the hand out)
                centre = self._rest + 1.7 * self._size * np.array([math.cos(self.person.arm_direction_rad),
                                                                     math.sin(self.person.arm_direction_rad)])
                limits = [(self.width - centre[0]) / direction[0] if direction[0] > 1e-6 else math.inf,
                          -centre[0] / direction[0] if direction[0] < -1e-6 else math.inf,
                          (self.height - centre[1]) / direction[1] if direction[1] > 1e-6 else math.inf,
                          -centre[1] / direction[1] if direction[1] < -1e-6 else math.inf]
                distance = min(limits) + float(self._rng.uniform(-0.6, 0.4)) * self._size
            else:
                distance = 1.2 * max(self.width, self.height)
            self._leave = (index, length, direction * distance)
        if self._leave is None:
            return np.zeros(2)
        start, length, offset = self._leave
        ramp = 5
        elapsed = index - start
        if elapsed >= length + 2 * ramp:
            self._leave = None
            return np.zeros(2)
        fraction = min(1.0, elapsed / ramp, (length + 2 * ramp - elapsed) / ramp)
        return offset * fraction

    def _draw_passer(self, image: np.ndarray, index: int, wrist: np.ndarray, behind: bool) -> bool:
        """Another person's hand passing near the participant's; True if it passes in front of it."""
        if "second_hand" not in self.nuisances.skin_objects:
            return False
        if behind and self._passer is None and self._rng.random() < self.nuisances.second_hand_per_min / (60.0 * self.fps):
            length = int(self._rng.integers(20, 45))
            angle = float(self._rng.uniform(0, 2 * math.pi))
            direction = np.array([math.cos(angle), math.sin(angle)])
            across = np.array([-direction[1], direction[0]]) * float(self._rng.uniform(-3.0, 3.0)) * self._size
            other = PersonAppearance.random(np.random.default_rng([self.seed, index, 5]))
            other = replace(other, hand_size_px=self._size * float(self._rng.uniform(0.8, 1.2)),
                            skin_bgr=skin_tone(float(self._rng.uniform(0, 6))), sleeve="bare", accessory="none",
                            marker_bgr=skin_tone(float(self._rng.uniform(0, 6))), tilt_rad=0.0,
                            arm_direction_rad=angle + float(self._rng.uniform(-1.0, 1.0)))
            self._passer = (index, length, direction, across, other, bool(self._rng.random() < 0.3))
        if self._passer is None:
            return False
        start, length, direction, across, other, in_front = self._passer
        if in_front == behind:
            return in_front
        progress = (index - start) / length
        reach = 0.6 * max(self.width, self.height)
        centre = wrist + across + direction * (progress - 0.5) * 2 * reach
        other_wrist = centre - 1.6 * self._size * np.array([math.cos(other.arm_direction_rad), math.sin(other.arm_direction_rad)])
        draw_arm(image, other, ArmPose((float(other_wrist[0]), float(other_wrist[1])), other.arm_direction_rad,
                                       other.arm_direction_rad, 0.1))
        if not behind and index + 1 >= start + length:
            self._passer = None
        if behind and not in_front and index + 1 >= start + length:
            self._passer = None
        return in_front

    def _apply_nuisances(self, image: np.ndarray, index: int, t: float, pose: HandPose) -> bool:
        """Blur, occlusion, lighting and noise, in place; True while an object hides the hand."""
        nuisance = self.nuisances
        size = self._size
        centre = pose.hand_centre
        half = int(2.6 * size)
        x0, x1 = max(0, int(centre[0]) - half), min(self.width, int(centre[0]) + half)
        y0, y1 = max(0, int(centre[1]) - half), min(self.height, int(centre[1]) + half)
        if x1 - x0 > 4 and y1 - y0 > 4:
            region = image[y0:y1, x0:x1]
            cv2.GaussianBlur(region, (3, 3), 0, dst=region)  # the lens: no edge is perfectly sharp
            if nuisance.motion_blur and self._previous_tip is not None:
                motion = np.subtract(pose.fingertip1, self._previous_tip)
                length = float(np.hypot(*motion)) * nuisance.exposure_fraction
                if length >= 1.5:
                    # only what moved is smeared: the arm over the still background behind it
                    kernel = _line_kernel(min(length, 25.0), float(math.atan2(motion[1], motion[0])))
                    moving = (np.abs(region.astype(np.int16) - self._background[y0:y1, x0:x1]).max(axis=2) > 12)
                    moving = cv2.dilate(moving.astype(np.uint8), np.ones((kernel.shape[0], kernel.shape[0]), np.uint8)) > 0
                    smeared = cv2.filter2D(region, -1, kernel)
                    region[moving] = smeared[moving]
        self._previous_tip = pose.fingertip1
        if (self._occlusion is None and nuisance.occlusions_per_min > 0
                and self._rng.random() < nuisance.occlusions_per_min / (60.0 * self.fps)):
            low, high = nuisance.occlusion_frames
            length = int(self._rng.integers(low, high + 1))
            colour = hsv_to_bgr(float(self._rng.uniform(0, 180)), float(self._rng.uniform(0, 0.4)),
                                float(self._rng.uniform(0.15, 0.6)))
            self._occlusion = (index + length, length, colour, float(self._rng.uniform(-1, 1)))
        occluded = self._occlusion is not None
        if self._occlusion is not None:
            end, length, colour, side = self._occlusion
            progress = 1.0 - (end - index) / length  # 0 -> 1 while it passes
            cx = centre[0] + (progress - 0.5) * 1.5 * size + side * 0.3 * size
            cv2.rectangle(image, (int(cx - 1.4 * size), int(centre[1] - 2.5 * size)),
                          (int(cx + 1.4 * size), int(centre[1] + 2.5 * size)), colour, -1)
            if index + 1 >= end:
                self._occlusion = None
        exposure = 1.0 + nuisance.lighting_amplitude * (
            0.7 * math.sin(2 * math.pi * t / nuisance.lighting_period_s + self._light_phase)
            + 0.3 * math.sin(2 * math.pi * t / (0.37 * nuisance.lighting_period_s) + 2 * self._light_phase))
        tint = [1.0 + nuisance.tint_amplitude * math.sin(0.37 * t + phase) for phase in self._tint_phase]
        gains = [exposure * tint[c] * self._gains[c] for c in range(3)]
        if self._field is not None:
            lit = image.astype(np.float32) * self._field
            np.multiply(lit, np.array(gains, np.float32), out=lit)
            np.clip(lit, 0, 255, out=lit)
            image[:] = lit.astype(np.uint8)
        elif any(abs(g - 1.0) > 1e-6 for g in gains):
            cv2.transform(image, np.diag(gains).astype(np.float32), dst=image)
        if self._noise:
            positive, negative = self._noise[int(self._rng.integers(len(self._noise)))]
            cv2.add(image, positive, dst=image)
            cv2.subtract(image, negative, dst=image)
        return occluded


def _line_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised motion-blur kernel: a line of ``length`` px along ``angle`` [rad]."""
    size = int(math.ceil(length)) | 1
    kernel = np.zeros((size, size), np.float32)
    c = (size - 1) / 2.0
    dx, dy = 0.5 * (length - 1) * math.cos(angle), 0.5 * (length - 1) * math.sin(angle)
    cv2.line(kernel, (int(round(4 * (c - dx))), int(round(4 * (c - dy)))), (int(round(4 * (c + dx))), int(round(4 * (c + dy)))),
             1.0, 1, cv2.LINE_AA, shift=2)
    total = float(kernel.sum())
    if total <= 0:
        kernel[int(c), int(c)] = 1.0
        total = 1.0
    return kernel / total
