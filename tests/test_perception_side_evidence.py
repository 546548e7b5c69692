"""The hand side when the loose first skin table also takes the sleeve (known answers from rendered clips).

The loose seed (perception.colours.seed_skin) may take a sleeve's colour for skin; the side
evidence must then still find the hand: the side that ends inside the frame when the other
nearly always runs to its edge, and, failing that, the side that reads the clip clearly better.
"""

from __future__ import annotations

import numpy as np

from perception import fitting
from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline
from perception.factors import factor_world, random_world
from perception.hand import SegmentationParams
from perception.synthetic import SyntheticCamera


def _render(world, seed: int, repeats: int):  # type: ignore[no-untyped-def]
    timeline = calibration_timeline(repeats=repeats, frames_per_gesture=60)
    camera = SyntheticCamera(world.person, seed=seed, timeline=timeline, nuisances=world.nuisances,
                             n_frames=timeline.n_frames, width=640, height=480)
    frames, poses = [], []
    for packet in camera:
        frames.append(packet.image)
        poses.append(camera.last_pose)
    truth = np.subtract(poses[0].hand_centre, poses[0].wrist)
    return frames, timeline.labels(), truth / np.linalg.norm(truth)


def _side_inputs(frames, labels):  # type: ignore[no-untyped-def]
    """What calibration hands the side evidence in the camera's colours: frames, labels, loose params, gains."""
    step = max(1, len(labels) // fitting.SIDE_FRAMES)
    side_frames, side_labels = frames[::step], labels[::step]
    sample = frames[:: max(1, len(labels) // fitting.SAMPLE_FRAMES)][: fitting.SAMPLE_FRAMES]
    gains, side_gains = fitting.clip_gains(sample, "camera"), fitting.clip_gains(side_frames, "camera")
    marker = fitting.find_marker_colour(sample, gains)
    loose = SegmentationParams(marker=marker, skin=fitting.seed_skin(sample, marker, gains), white_balance=True,
                               colours="camera")
    return side_frames, side_labels, loose, side_gains


def test_the_side_that_ends_inside_the_frame_is_the_hand_even_when_the_sleeve_swings_more() -> None:
    """A dark sleeve the loose seed takes for skin, swung by a nodding arm (tune seed 1001)."""
    frames, labels, truth = _render(factor_world("second hand passing", 1001), 1001, repeats=3)
    side_frames, side_labels, loose, side_gains = _side_inputs(frames, labels)
    hand, other = fitting.hand_side_directions(side_frames, side_labels, loose, side_gains)
    assert hand is not None and other is not None
    assert float(np.dot(hand, truth)) > 0.8 and float(np.dot(other, truth)) < 0.0
    # with the edge evidence left out, the sleeve's swing would have won: the rule is what decides here
    saved = fitting.EDGE_DECISIVE
    try:
        fitting.EDGE_DECISIVE = (2.0, -1.0)
        swung, _ = fitting.hand_side_directions(side_frames, side_labels, loose, side_gains)
    finally:
        fitting.EDGE_DECISIVE = saved
    assert swung is not None and float(np.dot(swung, truth)) < 0.0


def test_calibration_reads_the_hand_where_the_evidence_first_chose_the_sleeve() -> None:
    """A grey-green sleeve and a watch (tune seed 1504): the other side reads the clip, the sleeve does not."""
    frames, labels, truth = _render(random_world(1504), 1504, repeats=1)
    calibration = fit_calibration(frames, labels, min_examples=5)
    direction = calibration.segmentation.hand.direction
    assert direction is not None and float(np.dot(direction, truth)) > 0.8
    assert calibration.quality.hand_found_share > 0.8


def test_on_weak_side_evidence_the_labelled_clip_decides_against_a_strip_of_bare_wrist() -> None:
    """Bright light on a white wall (tune seed 1009): the hand is washed pale and its area swings less than
    that of the strip of bare wrist between the sleeve and the band, so the motion rule picks the strip;
    the strip cannot tell Talk from None in the person's own labelled clip, the hand can."""
    frames, labels, truth = _render(factor_world("light bright", 1009), 1009, repeats=3)
    side_frames, side_labels, loose, side_gains = _side_inputs(frames, labels)
    evidence, _, rule = fitting.hand_side_evidence(side_frames, side_labels, loose, side_gains)
    assert rule in fitting.WEAK_SIDE_RULES and evidence is not None
    assert float(np.dot(evidence, truth)) < 0.0  # the evidence alone chose the strip
    calibration = fit_calibration(frames, labels)
    direction = calibration.segmentation.hand.direction
    assert direction is not None and float(np.dot(direction, truth)) > 0.8
    assert calibration.quality.class_accuracy["Talk"] > 0.9  # the strip read Talk in 25 % of the clip
