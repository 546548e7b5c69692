"""The calibration room (perception.room): a frame of the calibrated room under a drift of exposure
and white balance gets its gains back; another layout, or a change no camera drift makes, gets none;
the room is kept in the calibration file; a session whose camera drifted since calibration is read."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perception.calibration import Calibration
from perception.exceptions import CalibrationError
from perception.person import PersonAppearance
from perception.room import MATCH_SPREAD, MAX_MATCH_SPREAD, RoomReference
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera
from tests.test_perception_calibration import _toy_calibration

ROOM = 71


def _frames(scene_seed: int, n_frames: int = 12, seed: int = 5) -> list[np.ndarray]:
    nuisances = replace(Nuisances.none(), clutter=6)
    return [p.image for p in SyntheticCamera(PersonAppearance(), seed=seed, scene_seed=scene_seed, nuisances=nuisances,
                                             n_frames=n_frames, width=320, height=240)]


def _lit(image: np.ndarray, gains: tuple[float, float, float]) -> np.ndarray:
    return np.clip(image.astype(np.float32) * np.array(gains, np.float32), 0, 255).astype(np.uint8)


def test_a_frame_of_the_calibrated_room_under_drift_gets_its_gains_back() -> None:
    room = RoomReference.from_frames(_frames(ROOM))
    assert MATCH_SPREAD <= room.match_spread <= MAX_MATCH_SPREAD
    later = _frames(ROOM, seed=6)[-1]  # the same room, the hand elsewhere
    drift = (1.25, 0.95, 1.1)  # exposure up, white balance towards blue
    gains = room.gains(_lit(later, drift))
    assert gains is not None
    assert np.allclose(gains, 1.0 / np.array(drift), rtol=0.03), gains
    assert np.allclose(room.gains(later), 1.0, atol=0.03)


def test_another_layout_or_a_change_no_camera_drift_makes_gets_no_gains() -> None:
    room = RoomReference.from_frames(_frames(ROOM))
    later = _frames(ROOM, seed=6)[0]
    assert room.gains(np.ascontiguousarray(later[::-1])) is None  # the camera turned: another layout
    assert room.gains(_lit(later, (1.0, 1.0, 2.0))) is None  # far more red than white balance drifts
    assert room.gains(_lit(later, (0.25, 0.25, 0.25))) is None  # far darker than exposure drifts
    assert room.gains(later[:120]) is None  # the camera cropped or moved: not the room as calibrated


def test_the_camera_view_reads_a_lost_hand_again_in_the_calibration_room_s_colours() -> None:
    """A frame whose colours drifted far from the calibration clip's: the camera view's own running
    estimate takes its first frame as it is and loses the hand; the calibration room's colours find it."""
    from perception.hand import STATE_OK, locate_hand
    from perception.views import ColourViews

    calibration = _fitted_in_room()
    frame = _lit(_frames(ROOM, seed=6)[0], (0.7, 0.85, 1.0))  # a strong drift of exposure and white balance
    params = calibration.segmentation
    assert params.colours == "camera"
    assert locate_hand(frame, params, np.ones(3, np.float32)).state != STATE_OK  # lost in the drifted colours
    assert ColourViews().locate(frame, params).state != STATE_OK
    assert ColourViews(room=calibration.room).locate(frame, params).state == STATE_OK
    turned = np.ascontiguousarray(frame[::-1])  # another layout: the room's colours are not used
    assert ColourViews(room=calibration.room).locate(turned, params).state == ColourViews().locate(turned, params).state
    alternative = calibration.alternative
    assert alternative is not None and alternative.colours == "normalised"
    assert ColourViews().locate(frame, params, alternative).state == STATE_OK  # grey world undoes this drift
    views = ColourViews(room=calibration.room)
    assert views.locate(frame, params, alternative).state == STATE_OK
    assert views.used is alternative  # the room's colours are the last reading, not ahead of the normalised view


def _fitted_in_room() -> Calibration:
    from perception.evaluation import calibration_timeline
    from perception.fitting import fit_calibration

    timeline = calibration_timeline(2, 30)
    nuisances = replace(Nuisances.none(), clutter=6)
    frames = [p.image for p in SyntheticCamera(PersonAppearance(), seed=5, scene_seed=ROOM, nuisances=nuisances,
                                               timeline=timeline, n_frames=timeline.n_frames, width=320, height=240)]
    return fit_calibration(frames, timeline.labels())


def test_the_room_is_kept_in_the_calibration_file_and_bad_rooms_are_named(tmp_path: Path) -> None:
    calibration = _toy_calibration()
    calibration.room = RoomReference.from_frames(_frames(ROOM))
    path = tmp_path / "calib.json"
    calibration.save(path)
    loaded = Calibration.load(path)
    assert loaded.room is not None and abs(loaded.room.match_spread - calibration.room.match_spread) < 1e-12
    assert np.array_equal(loaded.room.thumbnail, calibration.room.thumbnail)  # exact: a cached calibration reads alike
    older = calibration.to_dict()
    older.update(version=3)
    older.pop("room")
    (tmp_path / "v3.json").write_text(json.dumps(older))
    assert Calibration.load(tmp_path / "v3.json").room is None  # files from before the room still load
    for change, field in [
        (lambda room: room.update(thumbnail=room["thumbnail"][:3]), "room"),
        (lambda room: room["thumbnail"][0][0].__setitem__(0, 300.0), "room"),
        (lambda room: room.update(match_spread="x"), "room.match_spread"),
        (lambda room: room.update(match_spread=5.0), "room"),
        (lambda room: room.update(thumbnail="abc"), "room"),
    ]:
        data = calibration.to_dict()
        change(data["room"])
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        with pytest.raises(CalibrationError) as caught:
            Calibration.load(bad)
        message = str(caught.value)
        assert str(bad) in message and field in message and "\n" not in message, message
    data = calibration.to_dict()
    data["room"] = [1, 2]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="field 'room'"):
        Calibration.load(tmp_path / "bad.json")


def test_a_session_whose_camera_drifted_since_calibration_is_read() -> None:
    """A dim room, the camera's white balance and exposure at another phase of their drift in the session
    than in calibration (tune person 1508 of the random group: every frame was unsure before the room)."""
    from perception.evaluation import evaluate_world
    from perception.factors import random_world

    result = evaluate_world(random_world(1508), 1508, test_frames=240, calibration_repeats=3)
    assert result.calibration.room is not None
    assert result.frame_accuracy() >= 0.8, (result.frame_accuracy(), result.confusion())
