"""Recognition from recordings: clips through the video writer of ``shadowpsr render`` and back.

A codec subsamples chroma and quantises DCT blocks; the pipeline must recognise gestures from
such a file nearly as well as from the rendered frames (III-A's classifier on what a
researcher's camera file holds).
"""

from __future__ import annotations

import numpy as np
import pytest

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline, evaluate_person
from perception.exceptions import PerceptionError
from perception.hand import STATE_OK, locate_hand
from perception.labels import GESTURES
from perception.person import PersonAppearance
from perception.roundtrip import jpeg_round_trip, parse_codec, video_round_trip
from perception.synthetic import SyntheticCamera
from perception.timeline import Segment, Timeline


def _person(seed: int) -> PersonAppearance:
    """A person of the base world (dark sleeve, no watch): these tests are about the codec, not the clothes."""
    from perception.factors import base_world

    return base_world(seed).person


def test_video_round_trip_is_a_real_file_of_every_frame() -> None:
    frames = [packet.image for packet in SyntheticCamera(_person(3), seed=3, n_frames=12)]
    replay = video_round_trip(".avi")(iter(frames))
    back = list(replay())
    assert len(back) == len(frames) and back[0].shape == frames[0].shape
    difference = np.mean([np.abs(a.astype(int) - b).mean() for a, b in zip(frames, back)])
    assert 0.0 < difference < 6.0  # compressed (not the same pixels), but the same pictures
    assert len(list(replay())) == len(frames)  # a replay can be read again (calibration reads twice)


def test_rendered_clip_through_a_video_file_is_recognised() -> None:
    """Person 11 calibrated and perceived through .avi once read most Nods as Talk (74 %)."""
    result = evaluate_person(_person(11), seed=11, test_frames=300, segment_frames=(30, 75),
                             through=video_round_trip(".avi"))  # before the fix: 0.71, Nods read as Talk
    matrix = result.confusion()
    assert matrix.sum() > 200
    assert result.accuracy() >= 0.9, matrix
    for row, gesture in enumerate(GESTURES):
        assert matrix[row, row] / max(1, matrix[row].sum()) >= 0.8, (gesture, matrix)


@pytest.mark.xfail(reason="wider world: f2 still jumps to the fingers' side on some closed-mouth frames of a "
                          "25 px hand; open", strict=False)
def test_closed_mouth_thumb_is_found_in_memory_and_through_jpeg() -> None:
    """A Nod keeps the mouth nearly shut: f2 must stay on the thumb, not flip to f1 and back."""
    person = _person(11)
    timeline = calibration_timeline(repeats=1, frames_per_gesture=45)
    calibration = fit_calibration([p.image for p in SyntheticCamera(person, seed=11, timeline=timeline,
                                                                    n_frames=timeline.n_frames)], timeline.labels())
    camera = SyntheticCamera(person, seed=12, timeline=Timeline([Segment(0, 40, "Nod")]), n_frames=40)
    frames, thumbs = [], []
    for packet in camera:
        frames.append(packet.image)
        thumbs.append(camera.last_pose.fingertip2)
    for images in (frames, list(jpeg_round_trip(90)(frames)())):
        errors = []
        for image, thumb in zip(images, thumbs):
            observation = locate_hand(image, calibration.segmentation)
            if observation.state == STATE_OK:
                errors.append(np.hypot(*np.subtract(observation.fingertip2, thumb)))
        assert len(errors) >= 35
        assert np.percentile(errors, 90) < 0.15 * person.hand_size_px, np.round(errors, 1)


def test_hand_stays_found_when_calibrated_from_jpeg() -> None:
    """Person 21 calibrated from JPEG-95 frames lost the hand on no-hand frames (75 %), then read None as Talk
    (0.83) while the thumb tip of the closed mouth came and went; the dispersion window now holds it."""
    result = evaluate_person(_person(21), seed=21, test_frames=150, calibration_repeats=2, frames_per_gesture=45,
                             segment_frames=(30, 75), through=jpeg_round_trip(95))  # before the fix: 8 of 132 "no hand"
    visible = result.confusion(exclude_hidden=True)
    assert visible[:, 3].sum() <= 0.03 * visible.sum(), visible
    assert result.accuracy(exclude_hidden=True) >= 0.9, visible


def test_codec_names_are_checked() -> None:
    with pytest.raises(PerceptionError, match="expected avi"):
        parse_codec("webm")
    with pytest.raises(PerceptionError, match="quality"):
        parse_codec("jpeg:high")
    with pytest.raises(PerceptionError, match="outside"):
        jpeg_round_trip(0)
