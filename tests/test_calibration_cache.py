"""A simulated participant's calibration kept in the data folder: read back exactly, never stale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.calibration import Calibration
from perception.person import PersonAppearance
from perception.pipeline import GesturePipeline
from perception.synthetic import SyntheticCamera
from sessions import calibration_cache
from sessions.embedded import calibrate_synthetic_person

SECONDS = 9.0  # a short clip: what is tested is the cache, not the calibration


@pytest.fixture(scope="module")
def person() -> PersonAppearance:
    return PersonAppearance.random(np.random.default_rng([4, 21]))


@pytest.fixture(scope="module")
def fitted(person: PersonAppearance) -> Calibration:
    return calibrate_synthetic_person(person, 4, 30.0, (640, 480), SECONDS)


def _files(cache: Path) -> list[Path]:
    return sorted((cache / "calibrations").glob("*.json"))


def test_the_kept_calibration_classifies_exactly_as_the_fitted_one(tmp_path: Path, person: PersonAppearance,
                                                                    fitted: Calibration) -> None:
    first = calibrate_synthetic_person(person, 4, 30.0, (640, 480), SECONDS, cache_dir=tmp_path)
    assert len(_files(tmp_path)) == 1
    read_back = calibrate_synthetic_person(person, 4, 30.0, (640, 480), SECONDS, cache_dir=tmp_path)
    for calibration in (first, read_back):
        assert calibration.to_dict() == fitted.to_dict()
        assert np.array_equal(calibration.means, fitted.means) and np.array_equal(calibration.covariances, fitted.covariances)
    camera = SyntheticCamera(person, seed=99)
    pipelines = [GesturePipeline(fitted), GesturePipeline(read_back)]
    for index in range(90):
        if index % 30 == 0:
            camera.set_gesture(["Nod", "Talk", "None"][index // 30])
        image = camera.read().image  # type: ignore[union-attr]
        a, b = (pipeline.process(image) for pipeline in pipelines)
        assert (a.state, a.label, a.wrist, a.hand_centre) == (b.state, b.label, b.wrist, b.hand_centre)
        assert np.array_equal(a.probabilities, b.probabilities)


def test_every_input_and_the_code_name_another_file(tmp_path: Path, person: PersonAppearance,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    recipe = calibrate_synthetic_person  # any function: its source is part of the key
    base = calibration_cache.calibration_key(person, 4, 30.0, (640, 480), SECONDS, recipe)
    other_person = PersonAppearance.random(np.random.default_rng([5, 21]))
    changed = [
        calibration_cache.calibration_key(other_person, 4, 30.0, (640, 480), SECONDS, recipe),
        calibration_cache.calibration_key(person, 5, 30.0, (640, 480), SECONDS, recipe),
        calibration_cache.calibration_key(person, 4, 15.0, (640, 480), SECONDS, recipe),
        calibration_cache.calibration_key(person, 4, 30.0, (320, 240), SECONDS, recipe),
        calibration_cache.calibration_key(person, 4, 30.0, (640, 480), 12.0, recipe),
        calibration_cache.calibration_key(person, 4, 30.0, (640, 480), SECONDS, GesturePipeline.process),
    ]
    assert len({base, *changed}) == len(changed) + 1
    assert calibration_cache.calibration_key(person, 4, 30.0, (640, 480), SECONDS, recipe) == base
    monkeypatch.setattr(calibration_cache, "perception_source_digest", lambda: "an edited perception module")
    assert calibration_cache.calibration_key(person, 4, 30.0, (640, 480), SECONDS, recipe) != base


def test_an_unreadable_file_is_fitted_again_and_replaced(tmp_path: Path, fitted: Calibration) -> None:
    fits: list[int] = []

    def fit() -> Calibration:
        fits.append(1)
        return fitted

    calibration_cache.cached_calibration(tmp_path, "k", fit)
    (kept,) = _files(tmp_path)
    good = kept.read_text()
    assert calibration_cache.cached_calibration(tmp_path, "k", fit).to_dict() == fitted.to_dict() and len(fits) == 1
    kept.write_text(good[: len(good) // 2])  # cut short, as by a full disk
    again = calibration_cache.cached_calibration(tmp_path, "k", fit)
    assert len(fits) == 2 and kept.read_text() == good and again.to_dict() == fitted.to_dict()
