"""Measuring the pipeline against the synthetic camera's ground truth.

Per-frame confusion matrices after the n = 7 warm-up, and the delay from a gesture change to
its recognition, for one simulated person calibrated from their own short clip (III-A).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from perception.calibration import Calibration, fit_calibration
from perception.labels import GESTURES, WINDOW_FRAMES
from perception.person import PersonAppearance
from perception.pipeline import GesturePipeline
from perception.factors import World
from perception.roundtrip import ClipTransform, parse_codec
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera
from perception.timeline import Segment, Timeline

PREDICTED = (*GESTURES, "no hand")  # columns of a confusion matrix
SCORE_SKIP_FRAMES = 7  # frames from each gesture change that frame accuracy does not score


def calibration_timeline(repeats: int = 3, frames_per_gesture: int = 60) -> Timeline:
    """The participant performs Nod, Talk, None in turn, ``repeats`` times (III-A's training phase)."""
    segments, start = [], 0
    for _ in range(repeats):
        for gesture in GESTURES:
            segments.append(Segment(start, start + frames_per_gesture, gesture))
            start += frames_per_gesture
    return Timeline(segments)


def frames_since_change(truth: Sequence[str]) -> np.ndarray:
    """(T,) number of frames since the truth last changed (0 on the frame of a change and frame 0)."""
    since = np.zeros(len(truth), dtype=int)
    for index in range(1, len(truth)):
        since[index] = since[index - 1] + 1 if truth[index] == truth[index - 1] else 0
    return since


def confusion_matrix(truth: Sequence[str], predicted: Sequence[str | None], mask: np.ndarray) -> np.ndarray:
    """(3, 4) counts: rows truth (Nod, Talk, None), columns predicted (Nod, Talk, None, no hand)."""
    matrix = np.zeros((3, 4), dtype=int)
    for index in np.flatnonzero(mask).tolist():
        column = GESTURES.index(predicted[index]) if predicted[index] is not None else 3
        matrix[GESTURES.index(truth[index]), column] += 1
    return matrix


def recognition_delays(truth: Sequence[str], predicted: Sequence[str | None]) -> tuple[list[int], int]:
    """Frames from each gesture change to the first frame labelled with the new gesture.

    Returns (delays of the changes that were recognised before the next change, number missed).
    """
    delays, missed = [], 0
    changes = [i for i in range(1, len(truth)) if truth[i] != truth[i - 1]]
    for number, start in enumerate(changes):
        end = changes[number + 1] if number + 1 < len(changes) else len(truth)
        hit = next((i for i in range(start, end) if predicted[i] == truth[start]), None)
        if hit is None:
            missed += 1
        else:
            delays.append(hit - start)
    return delays, missed


@dataclass
class PersonEvaluation:
    """One simulated person's results on a test clip."""

    person: PersonAppearance
    calibration: Calibration
    truth: list[str]
    predicted: list[str | None]
    hidden: np.ndarray  # (T,) bool: the camera hid the hand (out of frame or occluded)
    states: list[str] = field(default_factory=list)  # (T,) pipeline state of each frame
    render_s: float = 0.0
    process_s: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)
    partly_out: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (T,) bool: part of the hand past a frame edge

    def steady_mask(self, exclude_hidden: bool = False) -> np.ndarray:
        """Frames whose whole n = 7 window shows one gesture (optionally: and the hand was seen)."""
        mask = frames_since_change(self.truth) >= WINDOW_FRAMES - 1
        mask[: WINDOW_FRAMES - 1] = False
        if exclude_hidden:
            recently_hidden = np.convolve(self.hidden.astype(float), np.ones(WINDOW_FRAMES), "full")[: len(self.hidden)] > 0
            mask &= ~recently_hidden
        return mask

    def confusion(self, exclude_hidden: bool = False) -> np.ndarray:
        return confusion_matrix(self.truth, self.predicted, self.steady_mask(exclude_hidden))

    def accuracy(self, exclude_hidden: bool = False) -> float:
        matrix = self.confusion(exclude_hidden)
        return float(np.trace(matrix[:, :3]) / max(1, matrix.sum()))

    def delays(self) -> tuple[list[int], int]:
        return recognition_delays(self.truth, self.predicted)

    def scored_mask(self, after_change: int = SCORE_SKIP_FRAMES) -> np.ndarray:
        """Every frame except the ``after_change`` frames from each gesture change on (and the first ones)."""
        mask = frames_since_change(self.truth) >= after_change
        mask[:after_change] = False
        return mask

    def frame_accuracy(self, after_change: int = SCORE_SKIP_FRAMES) -> float:
        """Share of scored frames labelled with the true gesture (unsure and no-hand frames count as wrong)."""
        mask = self.scored_mask(after_change)
        right = sum(self.predicted[i] == self.truth[i] for i in np.flatnonzero(mask))
        return right / max(1, int(mask.sum()))

    def in_view_mask(self, after_change: int = SCORE_SKIP_FRAMES) -> np.ndarray:
        """The scored frames whose last ``after_change`` frames all showed the whole hand, unoccluded.

        A hand out of the frame, behind something or cut by the frame edge cannot be read as
        a gesture by anyone; these frames, and the ``after_change`` frames the dispersion
        window takes to refill after them, are what ``frame_accuracy`` holds beyond this mask.
        """
        out = self.hidden.astype(bool)
        if len(self.partly_out) == len(out):
            out = out | self.partly_out.astype(bool)
        return self._scored_apart_from(out, after_change)

    def visible_mask(self, after_change: int = SCORE_SKIP_FRAMES) -> np.ndarray:
        """The scored frames whose last ``after_change`` frames all showed at least part of the hand.

        Unlike ``in_view_mask`` a hand cut by the frame edge stays in: only frames where the
        hand was wholly out of the frame or behind something (and the window's refill after
        them) are left out, as no reading of them can be right.
        """
        return self._scored_apart_from(self.hidden.astype(bool), after_change)

    def _scored_apart_from(self, out: np.ndarray, after_change: int) -> np.ndarray:
        """Scored frames with no ``out`` frame (T,) bool among their last ``after_change``."""
        recently_out = np.convolve(out.astype(float), np.ones(after_change), "full")[: len(out)] > 0
        return self.scored_mask(after_change) & ~recently_out

    def visible_accuracy(self, after_change: int = SCORE_SKIP_FRAMES) -> float:
        """``frame_accuracy`` over ``visible_mask``'s frames only (1.0 when there are none)."""
        return self._accuracy_over(self.visible_mask(after_change))

    def in_view_accuracy(self, after_change: int = SCORE_SKIP_FRAMES) -> float:
        """``frame_accuracy`` over ``in_view_mask``'s frames only (1.0 when there are none)."""
        return self._accuracy_over(self.in_view_mask(after_change))

    def _accuracy_over(self, mask: np.ndarray) -> float:
        if not mask.any():
            return 1.0
        return sum(self.predicted[i] == self.truth[i] for i in np.flatnonzero(mask)) / int(mask.sum())

    def unsure_share(self, after_change: int = SCORE_SKIP_FRAMES) -> float:
        """Share of scored frames the pipeline called unsure."""
        mask = self.scored_mask(after_change)
        return sum(self.states[i] == "unsure" for i in np.flatnonzero(mask)) / max(1, int(mask.sum()))


def evaluate_person(
    person: PersonAppearance,
    seed: int,
    *,
    test_frames: int = 1800,
    calibration_repeats: int = 3,
    frames_per_gesture: int = 60,
    nuisances: Nuisances | None = None,
    segment_frames: tuple[int, int] = (30, 120),
    through: ClipTransform | None = None,
    width: int = 640,
    height: int = 480,
    downscale: int = 4,
    test_scene_seed: int | None = None,
) -> PersonEvaluation:
    """Calibrate ``person`` from their own clip, then label a random-timeline test clip.

    Both clips are of the same room and seat (scene seed ``seed``), as a participant calibrates
    where the session runs; the test clip's motion, noise and events are another draw.
    ``test_scene_seed`` puts the test clip in another room (walls, clutter, seat) instead.

    ``through`` (e.g. a video-file round trip) maps each whole clip, calibration and test, to
    the frames the pipeline sees instead of the rendered ones.
    """
    import time

    timeline = calibration_timeline(calibration_repeats, frames_per_gesture)
    camera = SyntheticCamera(person, seed=seed, timeline=timeline, nuisances=nuisances, n_frames=timeline.n_frames,
                             width=width, height=height)
    if through is None:
        calibration = fit_calibration([packet.image for packet in camera], timeline.labels(), downscale=downscale)
    else:
        calibration = fit_calibration(through(packet.image for packet in camera), timeline.labels(), downscale=downscale)
    test = Timeline.random(np.random.default_rng([seed, 9]), test_frames, *segment_frames)
    camera = SyntheticCamera(person, seed=seed + 1, timeline=test, nuisances=nuisances, n_frames=test_frames,
                             width=width, height=height,
                             scene_seed=seed if test_scene_seed is None else test_scene_seed)  # by default the same room
    truth, hidden, partly_out = [], [], []

    def rendered() -> Iterator[np.ndarray]:
        for packet in camera:
            pose = camera.last_pose
            truth.append(str(packet.truth))
            hidden.append(pose is not None and (not pose.visible or pose.occluded))
            partly_out.append(pose is not None and pose.partly_out)
            yield packet.image

    images = iter(rendered()) if through is None else through(rendered())()  # through: the file is written here
    pipeline = GesturePipeline(calibration)
    predicted: list[str | None] = []
    states: list[str] = []
    render_s = process_s = 0.0
    while True:
        started = time.perf_counter()
        image = next(images, None)
        render_s += time.perf_counter() - started  # rendering, or reading the file back
        if image is None:
            break
        started = time.perf_counter()
        result = pipeline.process(image)
        process_s += time.perf_counter() - started
        predicted.append(result.label)
        states.append(result.state)
    return PersonEvaluation(person, calibration, truth, predicted, np.array(hidden), states, render_s, process_s,
                            partly_out=np.array(partly_out, bool))


def evaluate_world(world: World, seed: int, **options: object) -> PersonEvaluation:
    """``evaluate_person`` for a perception.factors.World (its person, room and codec)."""
    through = None if world.codec == "none" else parse_codec(world.codec)
    return evaluate_person(world.person, seed, nuisances=world.nuisances, through=through, **options)  # type: ignore[arg-type]
