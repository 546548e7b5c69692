"""How good a calibration is, measured on its own clip, and what to redo when it is not good.

``assess_calibration(frames, labels, calibration)`` runs the calibration's segmentation over
the clip and reports the share of frames where the marker and the hand were found, and the
cross-validated accuracy of each gesture class: the clip's examples of each class are cut
into contiguous blocks in time, and each block is classified by Gaussians (III-A) fitted
without it, so a segment that shows the wrong gesture, or a class the features cannot tell
apart, shows up as a low figure. ``warnings`` say in words what to redo.
``CalibrationQuality.worse_than(other)`` tells whether replacing ``other`` with this one would
lose recognition.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from perception.exceptions import CalibrationError
from perception.features import DispersionWindow
from perception.gaussians import fit_gaussians
from perception.hand import STATE_NO_MARKER, STATE_OK, STATE_UNSURE, SegmentationParams
from perception.labels import GESTURES
from perception.views import ColourViews

MIN_CLASS_ACCURACY = 0.9  # below this a class's segments should be recorded again
MIN_MARKER_SHARE = 0.5  # "most frames have no marker" below this
MIN_HAND_SHARE = 0.7
CV_BLOCKS = 5


@dataclass
class ClipExamples:
    """Everything one pass over a labelled clip gives: per-frame states and the feature examples."""

    states: list[str] = field(default_factory=list)  # (T,) per frame
    features: dict[str, list[np.ndarray]] = field(default_factory=lambda: {g: [] for g in GESTURES})
    frames_of: dict[str, list[int]] = field(default_factory=lambda: {g: [] for g in GESTURES})
    areas: list[float] = field(default_factory=list)  # hand areas [px^2] of "ok" frames
    reaches: list[float] = field(default_factory=list)  # farthest outline point from w [px]


def collect_examples(frames: Iterable[np.ndarray], labels: Sequence[str | None], params: SegmentationParams,
                     window_frames: int, alternative: SegmentationParams | None = None) -> ClipExamples:
    """Locate the hand in every frame (in ``params``' colours, else ``alternative``'s: perception.views);
    frame i is an example of a class when its whole window carries that label."""
    collected = ClipExamples()
    window = DispersionWindow(window_frames)
    views = ColourViews(anchored=False)  # the clip the skin's reference comes from: no anchor
    for index, image in enumerate(frames):
        if index >= len(labels):
            break
        observation = views.locate(image, params, alternative)
        collected.states.append(observation.state)
        if observation.state == STATE_OK:
            window.push(observation)
            collected.areas.append(observation.hand_size_px ** 2)
            if observation.contour is not None and observation.wrist is not None:
                offsets = observation.contour - np.array(observation.wrist)
                collected.reaches.append(float(np.sqrt((offsets ** 2).sum(axis=1)).max()))
        else:
            window.clear()
        label = labels[index]
        if label is None or len(window) < window_frames or observation.state != STATE_OK:
            continue
        if any(labels[i] != label for i in range(index - window_frames + 1, index)):
            continue
        features = window.features()
        if features is not None and np.all(np.isfinite(features)):
            collected.features[label].append(features)
            collected.frames_of[label].append(index)
    return collected


def cross_validated(examples: dict[str, np.ndarray], regularisation: float, blocks: int = CV_BLOCKS) -> tuple[dict[str, float], np.ndarray]:
    """Per-class accuracy and the (3, 3) confusion (rows truth) of Gaussians fitted without each time block."""
    confusion = np.zeros((3, 3), int)
    folds = {g: np.array_split(np.arange(len(examples[g])), blocks) for g in GESTURES}
    for fold in range(blocks):
        train, test = {}, {}
        for gesture in GESTURES:
            held = folds[gesture][fold]
            keep = np.setdiff1d(np.arange(len(examples[gesture])), held)
            train[gesture] = examples[gesture][keep] if len(keep) else examples[gesture]
            test[gesture] = examples[gesture][held]
        means, covariances = fit_gaussians(train, regularisation)
        precisions = np.linalg.inv(covariances)
        log_dets = np.linalg.slogdet(covariances)[1]
        for row, gesture in enumerate(GESTURES):
            if not len(test[gesture]):
                continue
            delta = test[gesture][:, None, :] - means[None, :, :]  # (k, 3, d)
            score = -0.5 * np.einsum("kci,cij,kcj->kc", delta, precisions, delta) - 0.5 * log_dets
            for column in np.argmax(score, axis=1):
                confusion[row, column] += 1
    accuracy = {g: float(confusion[r, r] / confusion[r].sum()) if confusion[r].sum() else 0.0 for r, g in enumerate(GESTURES)}
    return accuracy, confusion


@dataclass(frozen=True)
class CalibrationQuality:
    """A calibration measured on its own clip; ``warnings`` is empty when nothing needs redoing."""

    frames: int
    marker_found_share: float  # frames where the marker was found
    hand_found_share: float  # frames where the hand was found (and read)
    unsure_share: float  # frames where the hand was found but could not be read
    class_accuracy: dict[str, float]  # cross-validated, per gesture
    confusion: tuple[tuple[int, ...], ...]  # (3, 3) rows truth, columns predicted, GESTURES order
    examples: dict[str, int]
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()  # what calibration did by itself (e.g. replaced a marker colour matching nothing)

    @property
    def ok(self) -> bool:
        return not self.warnings

    @property
    def mean_accuracy(self) -> float:
        return float(np.mean([self.class_accuracy[g] for g in GESTURES]))

    def score(self) -> float:
        """One figure to compare calibrations: the worst class accuracy, times the hand-found share."""
        return min(self.class_accuracy[g] for g in GESTURES) * min(1.0, self.hand_found_share / MIN_HAND_SHARE)

    def worse_than(self, other: CalibrationQuality | None, margin: float = 0.02) -> bool:
        """True when installing this calibration in place of ``other`` would lose recognition."""
        if other is None:
            return False
        return self.score() < other.score() - margin

    def lines(self) -> list[str]:
        """Human-readable report: one line per figure, then one per warning."""
        accuracy = ", ".join(f"{g} {self.class_accuracy[g]:.0%}" for g in GESTURES)
        examples = ", ".join(f"{g} {self.examples.get(g, 0)}" for g in GESTURES)
        lines = [
            f"marker found in {self.marker_found_share:.0%} of {self.frames} frames, hand in {self.hand_found_share:.0%}"
            f" (unsure {self.unsure_share:.0%})",
            f"cross-validated accuracy on the calibration clip: {accuracy} (examples: {examples})",
        ]
        lines += [f"note: {note}" for note in self.notes]
        lines += [f"warning: {warning}" for warning in self.warnings]
        return lines

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["confusion"] = [list(row) for row in self.confusion]
        data["warnings"], data["notes"] = list(self.warnings), list(self.notes)
        return data

    @classmethod
    def from_dict(cls, data: Any, source: str = "quality") -> CalibrationQuality:
        try:
            return cls(
                frames=int(data["frames"]),
                marker_found_share=float(data["marker_found_share"]),
                hand_found_share=float(data["hand_found_share"]),
                unsure_share=float(data["unsure_share"]),
                class_accuracy={g: float(data["class_accuracy"][g]) for g in GESTURES},
                confusion=tuple(tuple(int(v) for v in row) for row in data["confusion"]),
                examples={g: int(data["examples"].get(g, 0)) for g in GESTURES},
                warnings=tuple(str(w) for w in data.get("warnings", ())),
                notes=tuple(str(n) for n in data.get("notes", ())),
            )
        except (TypeError, KeyError, ValueError, AttributeError) as error:
            raise CalibrationError(f"{source}: field 'quality': {error!r} is missing or not valid") from None


def quality_of(collected: ClipExamples, regularisation: float, notes: Sequence[str] = (),
               segments: Sequence[tuple[int, int, str]] = ()) -> CalibrationQuality:
    """The report of one pass over the clip (see the module docstring)."""
    total = max(1, len(collected.states))
    marker = sum(s != STATE_NO_MARKER for s in collected.states) / total
    hand = sum(s == STATE_OK for s in collected.states) / total
    unsure = sum(s == STATE_UNSURE for s in collected.states) / total
    counts = {g: len(collected.features[g]) for g in GESTURES}
    if min(counts.values()) >= 2:
        examples = {g: np.array(collected.features[g]) for g in GESTURES}
        accuracy, confusion = cross_validated(examples, regularisation, min(CV_BLOCKS, min(counts.values())))
    else:
        accuracy, confusion = {g: 0.0 for g in GESTURES}, np.zeros((3, 3), int)
    warnings = []
    if marker < MIN_MARKER_SHARE:
        warnings.append(f"the marker was found in only {marker:.0%} of the frames: check that the wrist band is in view "
                        "and pick its colour again (or leave the colour to be found automatically)")
    elif hand < MIN_HAND_SHARE:
        warnings.append(f"the hand was found in only {hand:.0%} of the frames: keep the whole hand in view, next to the "
                        "band, and record the clip again")
    for row, gesture in enumerate(GESTURES):
        if counts[gesture] < 2:
            warnings.append(f"{gesture}: no usable examples: record {gesture} again, hand in view")
            continue
        if accuracy[gesture] < MIN_CLASS_ACCURACY:
            others = [(confusion[row, c], GESTURES[c]) for c in range(3) if c != row]
            count, confused = max(others)
            where = [f"{a}-{b}" for a, b, g in segments if g == gesture]
            place = f" (frames {', '.join(where[:4])})" if where else ""
            warnings.append(f"{gesture}: only {accuracy[gesture]:.0%} recognised when held out (mostly taken for {confused}): "
                            f"record the {gesture} segment(s){place} again, and check that they show {gesture}")
    return CalibrationQuality(
        frames=len(collected.states),
        marker_found_share=float(marker),
        hand_found_share=float(hand),
        unsure_share=float(unsure),
        class_accuracy=accuracy,
        confusion=tuple(tuple(int(v) for v in row) for row in confusion),
        examples=counts,
        warnings=tuple(warnings),
        notes=tuple(notes),
    )


def label_segments(labels: Sequence[str | None]) -> list[tuple[int, int, str]]:
    """Runs of equal non-None labels as (first frame, one past the last, gesture)."""
    runs, start = [], 0
    for index in range(1, len(labels) + 1):
        if index == len(labels) or labels[index] != labels[start]:
            if labels[start] is not None:
                runs.append((start, index, str(labels[start])))
            start = index
    return runs


def assess_calibration(frames: Sequence[np.ndarray] | Callable[[], Iterable[np.ndarray]], labels: Sequence[str | None],
                       calibration: Any) -> CalibrationQuality:
    """The quality report of ``calibration`` (a perception.calibration.Calibration) on a labelled clip.

    ``frames`` are BGR images (or a callable giving a fresh iterable of them); ``labels[i]`` is
    frame i's gesture or None (not labelled). Pure: reads nothing, writes nothing.
    """
    clip = frames() if callable(frames) else frames
    labels = list(labels)
    collected = collect_examples(clip, labels, calibration.segmentation, calibration.window_frames,
                                 getattr(calibration, "alternative", None))
    notes = calibration.quality.notes if getattr(calibration, "quality", None) is not None else ()
    return quality_of(collected, calibration.regularisation, notes, label_segments(labels))


def describe_direction(direction: tuple[float, float] | None) -> str:
    """Words for the way the hand points in the image (for reports)."""
    if direction is None:
        return "unknown"
    angle = math.degrees(math.atan2(direction[1], direction[0])) % 360
    names = ["right", "down-right", "down", "down-left", "left", "up-left", "up", "up-right"]
    return names[int(((angle + 22.5) % 360) // 45)]
