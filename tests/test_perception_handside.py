"""Which side of the band the hand is on, on frames whose answer is known, and the unsure state."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline
from perception.fitting import learn_hand_direction
from perception.hand import STATE_NO_HAND, STATE_OK, STATE_UNSURE, HandModel, SegmentationParams, locate_hand
from perception.overlay import draw_overlay
from perception.person import PersonAppearance
from perception.pipeline import GesturePipeline
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera
from perception.timeline import Timeline


def _person(seed: int, **changes: object) -> PersonAppearance:
    base = PersonAppearance.random(np.random.default_rng(seed))
    return replace(base, **{"sleeve": "bare", "accessory": "none", "tilt_rad": 0.0, **changes})


def _clip(person: PersonAppearance, seed: int, timeline: Timeline, size: tuple[int, int] = (320, 240)):
    camera = SyntheticCamera(person, seed=seed, timeline=timeline, nuisances=Nuisances.none(), n_frames=timeline.n_frames,
                             width=size[0], height=size[1])
    frames, poses = [], []
    for packet in camera:
        frames.append(packet.image)
        poses.append(camera.last_pose)
    return frames, poses


@pytest.mark.parametrize("direction", [0.0, math.pi / 2, -math.pi / 2, math.pi, 2.4])
def test_learned_hand_side_points_from_the_band_to_the_hand(direction: float) -> None:
    """A bare forearm on the other side of the band: calibration learns the side the hand is on."""
    person = _person(31, arm_direction_rad=direction, hand_size_px=44.0)
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, poses = _clip(person, 5, timeline)
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)
    learned = calibration.segmentation.hand.direction
    assert learned is not None
    truth = np.subtract(poses[0].hand_centre, poses[0].wrist)
    cosine = float(np.dot(learned, truth / np.linalg.norm(truth)))
    assert cosine > 0.8, (direction, learned)


def test_located_points_are_on_the_hand_side_not_on_the_forearm() -> None:
    person = _person(32, arm_direction_rad=-math.pi / 2, hand_size_px=44.0)  # the arm from below
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, poses = _clip(person, 6, timeline)
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)
    size = 44.0 * 240 / 480
    for image, pose in zip(frames[::6], poses[::6]):
        observation = locate_hand(image, calibration.segmentation, None)
        assert observation.state == STATE_OK, observation.reason
        assert math.dist(observation.hand_centre, pose.hand_centre) < 0.5 * size
        assert observation.hand_centre[1] < observation.wrist[1]  # above the band: the hand, not the forearm


def test_a_wrong_side_gives_no_hand_and_a_sideways_one_unsure() -> None:
    """Known answers: a sleeve to the band, so the hand is the only skin there; looked for backwards, it is not found."""
    person = _person(33, arm_direction_rad=0.0, hand_size_px=44.0, sleeve="dark", sleeve_bgr=(60, 50, 50))
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, _ = _clip(person, 7, timeline)
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)
    params = calibration.segmentation
    direction = params.hand.direction
    image = frames[40]
    gains = None
    backwards = replace(params, hand=replace(params.hand, direction=(-direction[0], -direction[1])))
    sideways = replace(params, hand=replace(params.hand, direction=(-direction[1], direction[0])))
    assert locate_hand(image, params, gains).state == STATE_OK
    assert locate_hand(image, backwards, gains).state == STATE_NO_HAND
    result = locate_hand(image, sideways, gains)
    assert result.state == STATE_UNSURE and result.reason == "hand side unclear" and result.wrist is not None


def test_side_learning_uses_the_gestures_when_no_edge_tells() -> None:
    """A sleeve pushed up: the forearm strip ends inside the frame; the hand is the side that moves."""
    person = _person(34, sleeve="partly_bare", sleeve_start=1.5, arm_direction_rad=math.pi, hand_size_px=44.0)
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, poses = _clip(person, 8, timeline)
    labels = timeline.labels()
    params = SegmentationParams(marker=fit_calibration(frames, labels, min_examples=5).segmentation.marker,
                                skin=fit_calibration(frames, labels, min_examples=5).segmentation.skin, white_balance=True)
    direction = learn_hand_direction(frames, labels, params, [None] * len(frames))
    truth = np.subtract(poses[0].hand_centre, poses[0].wrist)
    assert direction is not None and float(np.dot(direction, truth / np.linalg.norm(truth))) > 0.8


def test_unsure_frames_have_no_label_a_guess_and_show_in_the_overlay() -> None:
    person = _person(35, arm_direction_rad=0.3, hand_size_px=44.0)
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, _ = _clip(person, 9, timeline)
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)

    def sideways(params: SegmentationParams) -> SegmentationParams:  # the learned hand side turned by 90 degrees
        return replace(params, hand=HandModel((-params.hand.direction[1], params.hand.direction[0]),
                                              params.hand.area_px, params.hand.reach_px))

    pipeline = GesturePipeline(calibration)
    results = [pipeline.process(image) for image in frames[:20]]
    assert results[-1].state == STATE_OK and results[-1].label is not None
    alternative = calibration.alternative
    pipeline.calibration = replace(calibration, segmentation=sideways(calibration.segmentation),
                                   alternative=sideways(alternative) if alternative is not None else None)
    unsure = pipeline.process(frames[20])
    assert unsure.state == STATE_UNSURE and unsure.label is None
    assert unsure.guess in ("Nod", "Talk", "None") and unsure.reason == "hand side unclear"
    drawn = draw_overlay(frames[20], unsure)
    plain = draw_overlay(frames[20], results[-1])
    amber = (np.abs(drawn[8:40, 8:100].astype(int) - (0, 170, 255)).sum(axis=2) < 60).sum()
    assert amber > 30 and (np.abs(plain[8:40, 8:100].astype(int) - (0, 170, 255)).sum(axis=2) < 60).sum() < amber
    # the window survives the unsure frame: the next good frame is labelled at once
    pipeline.calibration = calibration
    assert pipeline.process(frames[21]).label is not None


def test_hand_cut_by_the_frame_edge_is_unsure_not_a_reading() -> None:
    person = _person(36, arm_direction_rad=0.0, hand_size_px=44.0, sleeve="dark", sleeve_bgr=(60, 50, 50))
    timeline = calibration_timeline(repeats=1, frames_per_gesture=30)
    frames, poses = _clip(person, 10, timeline)
    calibration = fit_calibration(frames, timeline.labels(), min_examples=5)
    image = frames[45]
    wrist_x = int(poses[45].wrist[0])
    shifted = np.ascontiguousarray(image[:, : wrist_x + 30])  # the hand runs out of the frame
    observation = locate_hand(shifted, calibration.segmentation, None)
    assert observation.state in (STATE_UNSURE, STATE_NO_HAND), observation
