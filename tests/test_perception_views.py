"""The two colour views: the camera's colours read first, the other view where they lose the hand."""

from __future__ import annotations

from dataclasses import replace

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline
from perception.hand import STATE_OK, MarkerColour
from perception.person import PersonAppearance
from perception.synthetic import SyntheticCamera
from perception.views import LEAD_AFTER, RECHECK_EVERY, ColourViews


def _calibrated() -> tuple[object, list]:
    timeline = calibration_timeline(2, 30)
    camera = SyntheticCamera(PersonAppearance(), seed=4242, timeline=timeline, n_frames=timeline.n_frames,
                             width=320, height=240)
    frames = [p.image for p in camera]
    return fit_calibration(frames, timeline.labels()), frames


def test_a_view_that_loses_the_hand_is_stood_in_for_then_leads_again_once_it_reads() -> None:
    calibration, frames = _calibrated()
    primary, alternative = calibration.segmentation, calibration.alternative  # type: ignore[attr-defined]
    assert primary.colours == "camera" and alternative is not None and alternative.colours == "normalised"
    band = primary.marker.hue
    blind = replace(primary, marker=MarkerColour(hue=(band + 90.0) % 180.0))  # matches nothing in view
    views = ColourViews()
    used = []
    for image in frames[:LEAD_AFTER + 5]:
        observation = views.locate(image, blind, alternative)
        used.append((views.used.colours, observation.state))  # type: ignore[union-attr]
    assert all(u == ("normalised", STATE_OK) for u in used[1:]), used
    # the primary reads again (its colour given back): it leads within RECHECK_EVERY frames
    back = []
    for image in frames[LEAD_AFTER + 5:LEAD_AFTER + 5 + RECHECK_EVERY + 2]:
        views.locate(image, primary, alternative)
        back.append(views.used.colours)  # type: ignore[union-attr]
    assert back[-1] == "camera" and back.count("camera") >= 2, back
    assert "normalised" in back[:2], back  # it did lead meanwhile


def test_without_an_alternative_only_the_primary_is_read() -> None:
    calibration, frames = _calibrated()
    primary = calibration.segmentation  # type: ignore[attr-defined]
    views = ColourViews()
    states = [views.locate(image, primary).state for image in frames[:10]]
    assert states.count(STATE_OK) >= 8 and views.used is primary
