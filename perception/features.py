"""Dispersion features of the hand model over the last n = 7 frames (III-A).

The paper identifies a behaviour from "the statistical dispersion of these parameters over
the most recent history of length n = 7". The parameters here are angles about the wrist
(scale-free) and lengths divided by the hand's size (sqrt of its blob area), so one person's
features look like another's; each dispersion is taken as log10(value + floor) so that the
per-class Gaussians of the calibration fit them well.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt

from perception.hand import STATE_OK, HandObservation
from perception.labels import WINDOW_FRAMES

FEATURE_NAMES: tuple[str, ...] = (
    "std_angle_hand",  # std of the direction w -> h [rad]: a Nod pitches the hand
    "std_angle_tip1",  # std of the direction w -> f1 [rad]
    "std_angle_tip2",  # std of the direction w -> f2 [rad]
    "std_mouth",  # std of |f1 - f2| / size: Talk opens and closes the mouth
    "std_mouth_angle",  # std of the angle f1 - w - f2 [rad]
    "std_wrist",  # std of w / size: the whole arm moving
    "speed_angle_tip1",  # mean |frame-to-frame change| of the direction w -> f1 [rad/frame]
    "speed_mouth",  # mean |frame-to-frame change| of |f1 - f2| / size [1/frame]
)
N_FEATURES = len(FEATURE_NAMES)
LOG_FLOOR = 2e-3  # below the jitter of a still hand; keeps log10 finite
MIN_FRAMES = 3  # fewest frames a dispersion is taken over (while the window fills)


class DispersionWindow:
    """The last ``n`` hand observations and their dispersion feature vector."""

    def __init__(self, n: int = WINDOW_FRAMES) -> None:
        if not 2 <= n <= 120:
            raise ValueError(f"DispersionWindow: n = {n} outside 2..120")
        self.n = n
        self._frames: deque[tuple[float, float, float, float, float, float, float, float, float]] = deque(maxlen=n)

    def __len__(self) -> int:
        return len(self._frames)

    def clear(self) -> None:
        """Forget the history (the hand was lost: its points would jump)."""
        self._frames.clear()

    def push(self, observation: HandObservation) -> None:
        """Add one frame; an observation without a hand clears the window.

        A frame where the contour shows no second tip (f2 = f1) right after one that did keeps
        the last thumb tip, carried with the hand (its offset from w turned and scaled as w -> h
        turned and grew since the last frame): on a closed mouth the thumb's bump comes and
        goes with noise, and f2 flipping onto f1 would read as a mouth opening (Talk).
        """
        if observation.state != STATE_OK:
            self.clear()
            return
        w, h = observation.wrist, observation.hand_centre
        f1, f2 = observation.fingertip1, observation.fingertip2
        assert w is not None and h is not None and f1 is not None and f2 is not None
        if f2 == f1 and self._frames and self._frames[-1][6:8] != self._frames[-1][4:6]:
            # no second tip in this frame (a closed mouth whose thumb bump noise hid) after one in the last:
            # the thumb is where it was on the hand (turned and moved with w -> h), not on the fingers' tip
            f2 = _carried_thumb(self._frames[-1], w, h)
        self._frames.append((w[0], w[1], h[0], h[1], f1[0], f1[1], f2[0], f2[1], max(observation.hand_size_px, 1.0)))

    def features(self) -> np.ndarray | None:
        """(N_FEATURES,) log10 dispersions, or None while fewer than MIN_FRAMES frames are held."""
        if len(self._frames) < MIN_FRAMES:
            return None
        return dispersion_features(np.array(self._frames, dtype=np.float64))


def _carried_thumb(last: tuple[float, ...], wrist: tuple[float, float], centre: tuple[float, float]) -> tuple[float, float]:
    """The last frame's thumb tip f2 carried to this frame with the hand: w -> f2 turned and scaled as w -> h was."""
    before = complex(last[2] - last[0], last[3] - last[1])  # w -> h in the last frame [px]
    now = complex(centre[0] - wrist[0], centre[1] - wrist[1])
    turn = now / before if abs(before) > 1e-6 else 1.0 + 0j
    if not 0.5 < abs(turn) < 2.0:  # the hand's outline jumped: keep the thumb's offset as it was
        turn = 1.0 + 0j
    thumb = complex(last[6] - last[0], last[7] - last[1]) * turn
    return (wrist[0] + thumb.real, wrist[1] + thumb.imag)


def dispersion_features(frames: np.ndarray) -> np.ndarray:
    """Features of a (T, 9) array of rows (wx, wy, hx, hy, f1x, f1y, f2x, f2y, size), T >= 2."""
    count = len(frames)
    wrist = frames[:, 0:2]
    size = float(np.median(frames[:, 8]))
    vectors = frames[:, 2:8].reshape(count, 3, 2) - wrist[:, None, :]  # (T, 3, 2): h - w, f1 - w, f2 - w
    angles = np.arctan2(vectors[..., 1], vectors[..., 0])  # (T, 3)
    angles = _wrap(angles - angles[0])  # about the first frame: a window never turns by pi
    tips = frames[:, 4:6] - frames[:, 6:8]
    series = np.empty((count, 5))
    series[:, 0:3] = angles  # directions of h, f1, f2 about the wrist [rad]
    series[:, 3] = np.sqrt(np.einsum("ij,ij->i", tips, tips)) / size  # mouth |f1 - f2| / size
    series[:, 4] = _wrap(angles[:, 2] - angles[:, 1])  # mouth angle f1 - w - f2 [rad]
    spread = series.std(axis=0)  # (5,)
    wrist_spread = math.sqrt(float(wrist.var(axis=0).sum())) / size
    speeds = np.abs(np.diff(series[:, [1, 3]], axis=0)).mean(axis=0)  # (2,)
    raw = np.array([spread[0], spread[1], spread[2], spread[3], spread[4], wrist_spread, speeds[0], speeds[1]])
    logs: npt.NDArray[np.float64] = np.log10(np.nan_to_num(raw, nan=0.0, posinf=1e3) + LOG_FLOOR)
    return logs


def _wrap(angles: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped into [-pi, pi)."""
    return (angles + math.pi) % (2 * math.pi) - math.pi
