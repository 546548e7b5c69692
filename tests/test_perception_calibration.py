"""Calibration: Gaussians with regularisation, the versioned JSON file and its errors (III-A)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.calibration import VERSION, Calibration, fit_calibration, fit_gaussians
from perception.colours import find_marker_colour, marker_from_pixel
from perception.exceptions import CalibrationError, PerceptionError
from perception.features import N_FEATURES
from perception.hand import CHROMA_BINS, MarkerColour, SegmentationParams, SkinColour
from perception.labels import GESTURES
from perception.person import PersonAppearance, hsv_to_bgr
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera
from perception.evaluation import calibration_timeline
from perception.factors import factor_world


def _toy_calibration() -> Calibration:
    rng = np.random.default_rng(0)
    examples = {g: rng.normal(i, 0.3, size=(20, N_FEATURES)) for i, g in enumerate(GESTURES)}
    means, covariances = fit_gaussians(examples, 0.01)
    table = tuple(("1" if 16 <= row <= 22 else "0") * CHROMA_BINS for row in range(CHROMA_BINS))
    segmentation = SegmentationParams(MarkerColour(hue=60.0), skin=SkinColour(table=table, reference=(90.0, 120.0, 170.0)))
    return Calibration(segmentation, means, covariances, examples={g: 20 for g in GESTURES})


def test_gaussians_known_answer_and_regularised() -> None:
    examples = {
        "Nod": np.array([[1.0] * N_FEATURES, [3.0] * N_FEATURES]),
        "Talk": np.zeros((1, N_FEATURES)),  # a single example: covariance is the ridge alone
        "None": np.full((5, N_FEATURES), -1.0),  # identical examples
    }
    means, covariances = fit_gaussians(examples, regularisation=0.05)
    assert np.allclose(means[0], 2.0) and np.allclose(means[1], 0.0) and np.allclose(means[2], -1.0)
    assert np.allclose(np.diag(covariances[0]), 2.0 + 0.05)  # sample variance of {1, 3} is 2
    assert np.allclose(covariances[1], 0.05 * np.eye(N_FEATURES))
    assert np.allclose(covariances[2], 0.05 * np.eye(N_FEATURES))
    for covariance in covariances:
        np.linalg.cholesky(covariance)  # never singular
    with pytest.raises(CalibrationError):
        fit_gaussians(examples, regularisation=0.0)


def test_classifies_to_the_nearest_class_mean() -> None:
    calibration = _toy_calibration()
    for index in range(3):
        probabilities = calibration.probabilities(calibration.means[index])
        assert int(np.argmax(probabilities)) == index and probabilities[index] > 0.9


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=N_FEATURES, max_size=N_FEATURES))
def test_probabilities_are_a_distribution_for_any_finite_input(values: list[float]) -> None:
    probabilities = _toy_calibration().probabilities(np.array(values))
    assert probabilities.shape == (3,) and np.all(np.isfinite(probabilities)) and np.all(probabilities >= 0)
    assert math.isclose(probabilities.sum(), 1.0, rel_tol=1e-9)


def test_round_trip(tmp_path: Path) -> None:
    calibration = _toy_calibration()
    path = tmp_path / "calib.json"
    calibration.save(path)
    loaded = Calibration.load(path)
    assert np.array_equal(loaded.means, calibration.means)
    assert np.array_equal(loaded.covariances, calibration.covariances)
    assert loaded.segmentation == calibration.segmentation and loaded.segmentation.skin.table is not None
    assert loaded.segmentation.skin.reference == (90.0, 120.0, 170.0)
    assert loaded.examples == calibration.examples and loaded.window_frames == 7
    features = np.linspace(-1, 2, N_FEATURES)
    assert np.allclose(loaded.probabilities(features), calibration.probabilities(features))
    assert [p.name for p in tmp_path.iterdir()] == ["calib.json"]  # no temp file left


def _mutated(tmp_path: Path, change) -> Path:
    data = _toy_calibration().to_dict()
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.update(version=VERSION + 1), "version"),
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(means=d["means"][:2]), "means"),
        (lambda d: d["covariances"][0].pop(), "covariances"),
        (lambda d: d["means"][1].__setitem__(0, float("nan")), "means"),
        (lambda d: d["covariances"][2][0].__setitem__(0, float("inf")), "covariances"),
        (lambda d: d["covariances"][1].__setitem__(0, [-1.0] * N_FEATURES), "covariances"),
        (lambda d: d.update(priors=[0.5, 0.5, 0.5]), "priors"),
        (lambda d: d.pop("marker"), "marker"),
        (lambda d: d["marker"].update(hue=400), "marker"),
        (lambda d: d["skin"].update(low=[1, 2]), "skin.low"),
        (lambda d: d["skin"].update(table=["01"] * 3), "skin.table"),
        (lambda d: d["skin"].update(table=[7] * CHROMA_BINS), "skin.table"),
        (lambda d: d["skin"].update(reference=[1, 2]), "skin.reference"),
        (lambda d: d["skin"].update(reference=[-1, 2, 3]), "reference"),
        (lambda d: d.update(window_frames=1), "window_frames"),
        (lambda d: d.update(feature_names=["x"]), "feature_names"),
        (lambda d: d.update(means="abc"), "means"),
    ],
)
def test_bad_files_name_file_and_field(tmp_path: Path, change, field: str) -> None:
    path = _mutated(tmp_path, change)
    with pytest.raises(CalibrationError) as caught:
        Calibration.load(path)
    message = str(caught.value)
    assert str(path) in message and field in message and "\n" not in message


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="cannot read"):
        Calibration.load(tmp_path / "missing.json")
    (tmp_path / "text.json").write_text("not json {")
    with pytest.raises(CalibrationError, match="not a JSON"):
        Calibration.load(tmp_path / "text.json")
    assert issubclass(CalibrationError, PerceptionError)


def test_fit_from_a_clip_finds_the_marker_and_needs_every_gesture() -> None:
    person = PersonAppearance.random(np.random.default_rng(9))
    timeline = calibration_timeline(repeats=1, frames_per_gesture=50)
    camera = SyntheticCamera(person, seed=4, timeline=timeline, n_frames=timeline.n_frames)
    frames = [packet.image for packet in camera]
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)
    true_hue = _hue(person.marker_bgr)
    assert abs(calibration.segmentation.marker.hue - true_hue) < 4
    assert min(calibration.examples.values()) >= 30
    labels = timeline.labels()
    no_talk = [None if label == "Talk" else label for label in labels]
    with pytest.raises(CalibrationError, match="Talk"):
        fit_calibration(frames, no_talk)
    with pytest.raises(CalibrationError, match="Wave"):
        fit_calibration(frames, ["Wave"] * len(frames))
    with pytest.raises(CalibrationError, match="no frames"):
        fit_calibration([], [])


def test_marker_picked_from_a_pixel_and_missing_marker() -> None:
    person = PersonAppearance.random(np.random.default_rng(9))
    camera = SyntheticCamera(person, seed=4, nuisances=Nuisances.none())
    image = camera.read().image
    x, y = (int(round(v)) for v in camera.last_pose.wrist)
    marker = marker_from_pixel(image, x, y)
    assert abs(marker.hue - _hue(person.marker_bgr)) < 3
    with pytest.raises(CalibrationError, match="outside"):
        marker_from_pixel(image, 10_000, 5)
    grey = np.full((120, 160, 3), 128, np.uint8)
    with pytest.raises(CalibrationError, match="not a saturated"):
        marker_from_pixel(grey, 5, 5)
    with pytest.raises(CalibrationError, match="no marker"):
        find_marker_colour([grey, grey])


def test_a_band_washed_out_by_bright_light_is_still_found() -> None:
    """Overexposure lowers a band's saturation below the first threshold; the less saturated
    fallbacks still find it, and a clip with no saturated colour at all still fails."""
    import cv2

    band_hsv = np.uint8([[[120, 150, 240]]])  # a blue band at saturation 150 (< AUTO_SATURATION_MIN)
    band_bgr = cv2.cvtColor(band_hsv, cv2.COLOR_HSV2BGR)[0, 0]
    frames = []
    for shift in range(8):
        image = np.full((240, 320, 3), 215, np.uint8)
        cv2.circle(image, (160 + shift, 120), 30, (190, 205, 240), -1)  # a pale, clipped hand
        cv2.rectangle(image, (120 + shift, 150), (200 + shift, 170), tuple(int(v) for v in band_bgr), -1)
        frames.append(image)
    assert abs(find_marker_colour(frames).hue - 120) < 3
    world = factor_world("light bright", 1007)  # a person whose band the bright room washes out
    camera = SyntheticCamera(world.person, seed=1007, nuisances=world.nuisances, n_frames=60)
    assert abs(find_marker_colour([packet.image for packet in camera]).hue - _hue(world.person.marker_bgr)) < 6


def _hue(bgr: tuple[int, int, int]) -> float:
    import cv2

    return float(cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def test_hsv_helper_round_trip() -> None:
    assert abs(_hue(hsv_to_bgr(100.0, 1.0, 1.0)) - 100.0) <= 1
