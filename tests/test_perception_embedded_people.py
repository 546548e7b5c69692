"""The embedded default's own participants are read: what the console shows a new user first.

Each participant is built exactly as the console builds it (calibrated from its clip in one
room, read in another). Participant 0 is the console's first; a perception change that loses
it fails here. Participant 7's camera colours lose its hand in the run room: it is read in the
normalised colours.
"""

from __future__ import annotations

import numpy as np
import pytest

from perception.colours import find_marker_colour
from perception.masks import clip_gains
from perception.person import PersonAppearance
from perception.synthetic import SyntheticCamera
from perception.timeline import Timeline
from sessions.embedded import build_embedded_loop
from sessions.perception_check import read_embedded_participant


@pytest.mark.parametrize("seed", [0, 2, 7, 8])
def test_the_consoles_participants_are_read(seed: int) -> None:
    accuracy, _ = read_embedded_participant(seed, hold=45, skip=10)
    assert accuracy >= 0.9, f"participant {seed}: frame accuracy {accuracy:.2f}"


def test_a_hand_the_band_mask_takes_in_after_normalisation_is_read_in_the_run_room() -> None:
    # participant 0: a yellow band next to a yellow-olive sleeve; the run room's bluish walls
    # push the normalised hand into the band's hue, so its palm is found in the camera's own colours
    loop = build_embedded_loop(seed=0, intent="imitate", robot="wam4")
    sensor = loop.pixel_sensor
    assert sensor is not None
    camera, pipeline = sensor.camera, sensor._pipeline
    labels = []
    for _ in range(40):
        camera.set_gesture("None")  # type: ignore[attr-defined]
        packet = camera.read(2.0)
        assert packet is not None
        labels.append(pipeline.process(packet.image).label)
    assert labels[10:].count("None") >= 27, labels


def test_a_bare_arm_made_saturated_by_the_room_is_not_taken_for_the_band() -> None:
    # participant 12: bare brown forearm, purple band, grey-blue calibration room
    person = PersonAppearance.random(np.random.default_rng([12, 21]))
    timeline = Timeline.random(np.random.default_rng([12, 22]), 300, min_frames=30, max_frames=90)
    clip = SyntheticCamera(person, seed=12 * 7919 + 1, width=640, height=480, fps=30, timeline=timeline, n_frames=300)
    frames = [packet.image for index, packet in enumerate(clip) if index % 10 == 0]
    marker = find_marker_colour(frames, clip_gains(frames))
    assert abs(marker.hue - 148) < 12, marker  # the purple band (OpenCV hue), not the skin's (about 12)
