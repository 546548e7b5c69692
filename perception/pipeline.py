"""The per-frame gesture pipeline: image -> hand model -> dispersion features -> p(Nod, Talk, None).

Labels: ``label`` is "Nod", "Talk" or "None" (the strings) when the hand is seen and the
dispersion window holds at least ``features.MIN_FRAMES`` frames; it is the Python ``None``
when there is nothing to classify: state "no marker" / "no hand", the window is still
filling after the hand was (re)found, or the frame is "unsure". Then ``probabilities`` is
uniform (1/3 each), except for an unsure frame, which keeps the classifier's probabilities
and its best class in ``guess``. Nothing returned ever holds a NaN.

"unsure" (``reason`` says why): the hand side is unclear, the hand is cut by the frame edge,
its size is unlike the calibration's, or its features lie far outside every class. An unsure
frame is not a "no hand" frame: callers that vote over frames (a step's majority) leave it
out of the vote, as they do frames without a hand (its ``label`` is None for that reason).
A short loss of the hand (up to ``GAP_FRAMES`` frames) keeps the dispersion window, so the
label comes back at once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from perception.calibration import Calibration
from perception.exceptions import PerceptionError
from perception.features import DispersionWindow
from perception.hand import STATE_OK, STATE_UNSURE, HandObservation, Point
from perception.labels import GESTURES
from perception.views import ColourViews

GAP_FRAMES = 3  # frames without a usable hand after which the dispersion history is dropped

UNIFORM = np.full(3, 1.0 / 3.0)
UNIFORM.setflags(write=False)


@dataclass(frozen=True)
class PerceptionResult:
    """What the pipeline saw in one frame. Points are (x, y) full-image pixels or None."""

    state: str  # "ok", "no marker", "no hand", "unsure"
    wrist: Point | None  # w(t)
    hand_centre: Point | None  # h(t)
    fingertip1: Point | None  # f1(t), fingers
    fingertip2: Point | None  # f2(t), thumb
    contour: np.ndarray | None  # (N, 2) int32 hand outline
    features: np.ndarray | None  # (d,) dispersion features, see perception.features.FEATURE_NAMES
    probabilities: np.ndarray  # (3,) over ("Nod", "Talk", "None"), sums to 1
    label: str | None  # "Nod" | "Talk" | "None", or None when nothing can be classified
    window_frames: int = 0  # frames in the dispersion window behind ``features``
    guess: str | None = None  # the classifier's best class, also on an unsure frame (None without features)
    reason: str = ""  # why the frame is unsure or has no hand


class GesturePipeline:
    """Stateful per-participant classifier; call ``process`` once per camera frame, in order."""

    def __init__(self, calibration: Calibration) -> None:
        if not isinstance(calibration, Calibration):
            raise PerceptionError(f"GesturePipeline: expected a Calibration, got {type(calibration).__name__}")
        self.calibration = calibration
        self._window = DispersionWindow(calibration.window_frames)
        self._views = ColourViews(room=calibration.room)
        self._missed = 0

    def reset(self) -> None:
        """Forget the dispersion history and the white balance (e.g. when the camera changed)."""
        self._window.clear()
        self._views.reset()
        self._missed = 0

    def process(self, image: np.ndarray) -> PerceptionResult:
        """Classify one BGR frame (H, W, 3) uint8; grey and BGRA frames are converted."""
        image = _as_bgr(image)
        observation = self._views.locate(image, self.calibration.segmentation, self.calibration.alternative)
        if observation.state == STATE_OK:
            self._window.push(observation)
            self._missed = 0
        else:
            self._missed += 1
            if self._missed > GAP_FRAMES:
                self._window.clear()
        features = self._window.features() if observation.state in (STATE_OK, STATE_UNSURE) else None
        if features is None or not np.all(np.isfinite(features)):
            return _result(observation, None, UNIFORM.copy(), None, len(self._window))
        probabilities = self.calibration.probabilities(features)
        guess = GESTURES[int(np.argmax(probabilities))]
        if observation.state == STATE_OK and self.calibration.is_outlier(features):
            observation = replace(observation, state=STATE_UNSURE, reason="features unlike every calibrated gesture")
        label = guess if observation.state == STATE_OK else None
        return _result(observation, features, probabilities, label, len(self._window), guess)


def _result(
    observation: HandObservation,
    features: np.ndarray | None,
    probabilities: np.ndarray,
    label: str | None,
    window_frames: int,
    guess: str | None = None,
) -> PerceptionResult:
    return PerceptionResult(
        state=observation.state,
        wrist=observation.wrist,
        hand_centre=observation.hand_centre,
        fingertip1=observation.fingertip1,
        fingertip2=observation.fingertip2,
        contour=observation.contour,
        features=features,
        probabilities=probabilities,
        label=label,
        window_frames=window_frames,
        guess=guess,
        reason=observation.reason,
    )


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise PerceptionError("GesturePipeline.process: expected a uint8 numpy image")
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 16 or image.shape[1] < 16:
        raise PerceptionError(f"GesturePipeline.process: expected an (H, W, 3) image, got shape {image.shape}")
    return image
