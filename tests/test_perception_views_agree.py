"""Two colour views of one calibration clip must describe the same hand, or the second is not used.

Both views see the same frames, so a view whose hand points the other way from the band, or
reaches several hands' lengths, has taken a sleeve or a skin-coloured object for the hand. Asked
where the first view loses the hand (e.g. the hand cut by the frame edge), such a view reports
that object as a hand that is read "ok" (known answers on hand models, then a rendered person).
"""

from __future__ import annotations

import math

import numpy as np

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline, parse_codec
from perception.factors import random_world
from perception.fitting import same_hand
from perception.hand import STATE_OK, HandModel
from perception.pipeline import GesturePipeline
from perception.synthetic import SyntheticCamera
from perception.timeline import Timeline


def test_same_hand_known_answers() -> None:
    right = HandModel(direction=(1.0, 0.0), area_px=1500.0, reach_px=70.0)
    assert same_hand(right, HandModel(direction=(0.9, 0.2), area_px=1400.0, reach_px=80.0))
    assert not same_hand(right, HandModel(direction=(-1.0, 0.1), area_px=1400.0, reach_px=75.0))  # the other side
    assert not same_hand(right, HandModel(direction=(0.0, 1.0), area_px=1400.0, reach_px=75.0))  # at right angles
    assert not same_hand(right, HandModel(direction=(1.0, 0.0), area_px=1400.0, reach_px=290.0))  # four times the reach
    assert same_hand(right, HandModel())  # nothing known about the second: not held against it
    assert same_hand(HandModel(reach_px=70.0), HandModel(direction=(-1.0, 0.0), reach_px=100.0))


def test_a_view_that_took_another_object_for_the_hand_is_left_out() -> None:
    """Tune seed 1516 of the random group: a dark sleeve and skin-coloured discs on a warm wall.

    The normalised view learns a hand on the other side of the band reaching 4 hands' lengths;
    asked while the hand was cut by the frame edge, it read a disc far from the band as a still
    hand ("None" while the person nodded). It is now left out, saying so, and those frames are
    unsure instead.
    """
    world = random_world(1516)
    timeline = calibration_timeline(repeats=3, frames_per_gesture=60)
    camera = SyntheticCamera(world.person, seed=1516, timeline=timeline, nuisances=world.nuisances,
                             n_frames=timeline.n_frames, width=640, height=480)
    through = parse_codec(world.codec)  # this person's camera sends H.264
    assert through is not None
    calibration = fit_calibration(through(packet.image for packet in camera), timeline.labels())
    assert calibration.alternative is None
    assert any("is not used" in note for note in calibration.quality.notes)
    reach = calibration.segmentation.hand.reach_px
    assert reach is not None
    test = Timeline.random(np.random.default_rng([1516, 9]), 210, 30, 120)
    camera = SyntheticCamera(world.person, seed=1517, timeline=test, nuisances=world.nuisances, n_frames=210,
                             width=640, height=480, scene_seed=1516)
    cut = 0

    def rendered():  # type: ignore[no-untyped-def]
        nonlocal cut
        for packet in camera:
            cut += bool(camera.last_pose is not None and camera.last_pose.partly_out)
            yield packet.image

    pipeline = GesturePipeline(calibration)
    far = 0
    for image in through(rendered())():
        result = pipeline.process(image)
        if result.state == STATE_OK and result.wrist is not None and result.hand_centre is not None:
            far += math.dist(result.wrist, result.hand_centre) > 2.0 * reach  # an "ok" hand not attached to its band
    assert cut > 10  # the clip does cut the hand at the frame edge
    assert far == 0
