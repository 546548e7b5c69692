"""The gesture pipeline on rendered clips with known labels (III-A)."""

from __future__ import annotations

import numpy as np
import pytest

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline, evaluate_person, recognition_delays
from perception.exceptions import PerceptionError
from perception.features import N_FEATURES
from perception.hand import STATE_NO_HAND, STATE_NO_MARKER, STATE_OK, STATE_UNSURE
from perception.labels import GESTURES
from perception.person import PersonAppearance
from perception.pipeline import GesturePipeline
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera


@pytest.fixture(scope="module")
def evaluated():
    """One simulated person, calibrated from their own clip, labelling a 20 s test clip."""
    person = PersonAppearance.random(np.random.default_rng(2))
    return evaluate_person(person, seed=15, test_frames=450, segment_frames=(30, 75))


def test_steady_frames_are_recognised(evaluated) -> None:
    matrix = evaluated.confusion()
    assert matrix.sum() > 300
    assert evaluated.accuracy() >= 0.9, matrix
    for row, gesture in enumerate(GESTURES):  # every class present and mostly right
        assert matrix[row].sum() > 0
        assert matrix[row, row] / matrix[row].sum() >= 0.8, (gesture, matrix)


def test_changes_are_recognised_within_a_window(evaluated) -> None:
    delays, missed = evaluated.delays()
    assert missed == 0
    assert np.median(delays) <= 7  # n = 7: the window holds the new gesture by then


def test_calibration_has_examples_of_every_gesture(evaluated) -> None:
    assert set(evaluated.calibration.examples) == set(GESTURES)
    assert min(evaluated.calibration.examples.values()) >= 50


def test_results_are_finite_and_states_explicit() -> None:
    person = PersonAppearance.random(np.random.default_rng(4))
    timeline = calibration_timeline(repeats=2, frames_per_gesture=45)
    camera = SyntheticCamera(person, seed=3, timeline=timeline, n_frames=timeline.n_frames)
    frames = [packet.image for packet in camera]
    calibration = fit_calibration(frames, timeline.labels())
    pipeline = GesturePipeline(calibration)
    blank = np.full((480, 640, 3), 90, np.uint8)
    for image in frames[:40] + [blank] + frames[40:60]:
        result = pipeline.process(image)
        assert np.all(np.isfinite(result.probabilities)) and result.probabilities.shape == (3,)
        assert abs(result.probabilities.sum() - 1.0) < 1e-9
        if result.label is None and result.state == STATE_UNSURE:  # keeps its features, probabilities and guess
            assert result.guess in GESTURES and np.all(np.isfinite(result.features))
        elif result.label is None:
            assert result.features is None
        else:
            assert result.state == STATE_OK and result.label in GESTURES
            assert result.features.shape == (N_FEATURES,) and np.all(np.isfinite(result.features))
    assert pipeline.process(blank).state == STATE_NO_MARKER
    # the marker alone, no skin near it: "no hand"
    marker_only = blank.copy()
    marker_only[200:240, 300:320] = person.marker_bgr
    result = pipeline.process(marker_only)
    assert result.state == STATE_NO_HAND and result.label is None and result.wrist is not None
    assert abs(result.wrist[0] - 309.5) < 2 and abs(result.wrist[1] - 219.5) < 2


def test_points_follow_the_rendered_hand() -> None:
    person = PersonAppearance.random(np.random.default_rng(6))
    timeline = calibration_timeline(repeats=1, frames_per_gesture=60)
    camera = SyntheticCamera(person, seed=8, timeline=timeline, nuisances=Nuisances.none(), n_frames=timeline.n_frames)
    frames, poses = [], []
    for packet in camera:
        frames.append(packet.image)
        poses.append(camera.last_pose)
    pipeline = GesturePipeline(fit_calibration(frames, timeline.labels(), min_examples=5))
    size = person.hand_size_px
    states = []
    for image, pose in zip(frames, poses):
        result = pipeline.process(image)
        states.append(result.state)
        if result.state != STATE_OK:
            continue
        assert np.hypot(*np.subtract(result.wrist, pose.wrist)) < 0.2 * size
        assert np.hypot(*np.subtract(result.hand_centre, pose.hand_centre)) < 0.5 * size
        assert np.hypot(*np.subtract(result.fingertip1, pose.fingertip1)) < 0.5 * size
    assert states.count(STATE_OK) >= 0.95 * len(states), states


def test_bad_images_are_refused() -> None:
    person = PersonAppearance.random(np.random.default_rng(4))
    timeline = calibration_timeline(repeats=1, frames_per_gesture=40)
    camera = SyntheticCamera(person, seed=3, timeline=timeline, n_frames=timeline.n_frames)
    pipeline = GesturePipeline(fit_calibration([p.image for p in camera], timeline.labels(), min_examples=5))
    with pytest.raises(PerceptionError, match="uint8"):
        pipeline.process(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(PerceptionError, match="shape"):
        pipeline.process(np.zeros((480, 640, 2), np.uint8))
    assert pipeline.process(np.zeros((480, 640), np.uint8)).state == STATE_NO_MARKER  # grey is converted
    with pytest.raises(PerceptionError):
        GesturePipeline("calib.json")  # type: ignore[arg-type]


def test_recognition_delays_known_answer() -> None:
    truth = ["None"] * 5 + ["Nod"] * 5 + ["Talk"] * 5
    predicted = ["None"] * 7 + ["Nod"] * 5 + [None] * 3
    assert recognition_delays(truth, predicted) == ([2], 1)


def test_a_thumb_tip_that_comes_and_goes_on_a_closed_mouth_is_not_read_as_talk() -> None:
    """f2 flipping onto f1 (no second tip found) must not make a still hand's mouth look like it opens."""
    from perception.features import FEATURE_NAMES, DispersionWindow
    from perception.hand import STATE_OK, HandObservation

    def still(flip: bool, index: int) -> HandObservation:
        wrist, centre, fingers, thumb = (100.0, 100.0), (130.0, 130.0), (160.0, 162.0), (132.0, 155.0)
        jitter = 0.3 * ((index * 7919) % 5 - 2)  # [px] a still hand's noise
        return HandObservation(STATE_OK, wrist=(wrist[0] + jitter, wrist[1]), hand_centre=centre, fingertip1=fingers,
                               fingertip2=fingers if flip else (thumb[0] + jitter, thumb[1]), hand_size_px=40.0)

    steady, flipping = DispersionWindow(7), DispersionWindow(7)
    for index in range(7):
        steady.push(still(False, index))
        flipping.push(still(index % 2 == 1, index))  # the thumb is lost in every other frame
    mouth = FEATURE_NAMES.index("std_mouth")
    steady_features, flipping_features = steady.features(), flipping.features()
    assert steady_features is not None and flipping_features is not None
    assert abs(flipping_features[mouth] - steady_features[mouth]) < 0.3  # log10 units: as still as the steady hand
    # a fist from the start (never a second tip) keeps f2 = f1: nothing is invented
    fist = DispersionWindow(7)
    for index in range(7):
        fist.push(still(True, index))
    features = fist.features()
    assert features is not None and features[mouth] == pytest.approx(np.log10(2e-3), abs=1e-6)


def test_a_thumb_lost_in_a_nod_is_carried_round_with_the_hand() -> None:
    """The carried thumb turns with w -> h: a nodding hand whose thumb is lost in every other frame
    gives the features of the same nod with the thumb always seen."""
    import math

    from perception.features import DispersionWindow
    from perception.hand import STATE_OK, HandObservation

    def nodding(angle: float, lost: bool) -> HandObservation:
        def at(length: float, offset: float) -> tuple[float, float]:  # a point of the hand, turned by the nod
            return (200.0 + length * math.cos(angle + offset), 150.0 + length * math.sin(angle + offset))
        fingers, thumb = at(70.0, -0.12), at(52.0, 0.2)
        return HandObservation(STATE_OK, wrist=(200.0, 150.0), hand_centre=at(35.0, 0.0), fingertip1=fingers,
                               fingertip2=fingers if lost else thumb, hand_size_px=40.0)

    seen, carried = DispersionWindow(7), DispersionWindow(7)
    for index in range(7):
        angle = 0.35 * math.sin(2 * math.pi * index / 10.0)  # [rad] a 3 Hz nod at 30 fps
        seen.push(nodding(angle, False))
        carried.push(nodding(angle, index % 2 == 1))
    assert np.allclose(carried.features(), seen.features(), atol=1e-6)
