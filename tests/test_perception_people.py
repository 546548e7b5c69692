"""Ordinary people at the sizes the sessions use, calibrated in one room and read in another.

The default ``PersonAppearance`` and participants drawn as the embedded sessions draw them
(``PersonAppearance.random(default_rng([seed, 21]))``, and the closed-loop test's person) at
320 x 240 and 640 x 480. The embedded loop calibrates a participant in one room and runs the
session in another, so every person here is also read in another room (other walls, clutter
and seat) than the one they were calibrated in: the room's colours must not move the hand's.
Frame accuracy scores every frame except the 7 from each gesture change on (unsure and
no-hand frames count as wrong).
"""

from __future__ import annotations

import numpy as np
import pytest

from perception.evaluation import evaluate_person
from perception.person import PersonAppearance

CLIP = dict(test_frames=150, calibration_repeats=2, frames_per_gesture=45, segment_frames=(35, 60))
CALIBRATION_ROOM, OTHER_ROOM = 8 * 7919 + 1, 8 * 7919 + 2  # sessions.embedded's rooms for seed 8
SIZES = {"320x240": (320, 240), "640x480": (640, 480)}
BOUND = {"320x240": 0.75, "640x480": 0.85}  # a 320 x 240 hand is a quarter of the pixels


def _person(name: str) -> PersonAppearance:
    if name == "default":
        return PersonAppearance()
    if name == "closed-loop person":
        return PersonAppearance.random(np.random.default_rng(8))  # tests/test_sessions_loop.py
    return PersonAppearance.random(np.random.default_rng([int(name.split()[-1]), 21]))


PEOPLE = ("default", "closed-loop person", "participant 2", "participant 4", "participant 5")


@pytest.mark.parametrize("size", sorted(SIZES))
@pytest.mark.parametrize("name", PEOPLE)
def test_ordinary_person_is_read_in_another_room(name: str, size: str) -> None:
    width, height = SIZES[size]
    result = evaluate_person(_person(name), CALIBRATION_ROOM, width=width, height=height, test_scene_seed=OTHER_ROOM, **CLIP)
    no_hand = sum(state in ("no hand", "no marker") for state in result.states) / len(result.states)
    assert no_hand < 0.1, (name, size, no_hand)  # the hand is found (the regression found it in almost no frame)
    assert result.frame_accuracy() >= BOUND[size], (name, size, result.frame_accuracy(), result.confusion())


@pytest.mark.parametrize("size", sorted(SIZES))
def test_default_person_is_read_in_the_calibration_room(size: str) -> None:
    width, height = SIZES[size]
    result = evaluate_person(PersonAppearance(), CALIBRATION_ROOM, width=width, height=height, **CLIP)
    assert result.frame_accuracy() >= BOUND[size], (size, result.frame_accuracy(), result.confusion())
