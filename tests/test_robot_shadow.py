"""The shadow: a silhouette on the wall that is not empty and moves with the gesture."""

from __future__ import annotations

import numpy as np
import pytest

from robot.exceptions import RobotConfigError
from robot.gesture_library import gestures_for
from robot.model import RobotModel
from robot.shadow import DEFAULT_LIGHT, SHADOW_GREY, WALL_GREY, Wall, project_to_wall, render_shadow


def test_projection_known_answer() -> None:
    # Light 2 m in front of the wall, point halfway: its shadow is twice as far from the axis.
    wall = Wall(centre=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), width_m=2.0)
    light = np.array([2.0, 0.0, 0.0])
    uv = project_to_wall(np.array([[1.0, 0.1, 0.2], [3.0, 0.0, 0.0]]), light, wall)
    np.testing.assert_allclose(uv[0], [0.2, 0.4])  # right = +y for a viewer at +x
    assert np.all(np.isnan(uv[1]))  # behind the light: no shadow


@pytest.mark.parametrize("name", ["wam4", "wam7", "panda", "ur5"])
def test_shadow_is_not_empty_and_moves_with_the_gesture(name: str) -> None:
    model = RobotModel.load(name)
    gestures = gestures_for(model)
    rest = render_shadow(model, model.rest, size=(320, 240))
    assert rest.shape == (240, 320) and rest.dtype == np.uint8
    dark = rest < (SHADOW_GREY + WALL_GREY) / 2
    assert 0.01 < dark.mean() < 0.5
    images = {g: render_shadow(model, model.rest + gestures[g].offset(np.pi / 2), size=(320, 240)) for g in ("Nod", "Talk")}
    for image in images.values():
        assert np.count_nonzero(image != rest) > 100
    assert np.count_nonzero(images["Nod"] != images["Talk"]) > 100


def test_nod_shadow_moves_up_and_down_talk_shadow_sideways() -> None:
    model = RobotModel.load("wam4")
    gestures = gestures_for(model)
    rest_cols = np.nonzero(render_shadow(model, model.rest, size=(400, 300)) < 128)[1]
    head_from = np.percentile(rest_cols, 70)  # the head end of the silhouette

    def head_centroid(q: np.ndarray) -> np.ndarray:
        rows, cols = np.nonzero(render_shadow(model, q, size=(400, 300)) < 128)
        keep = cols > head_from
        return np.array([cols[keep].mean(), rows[keep].mean()])  # (x right, y down) [px]

    for name, vertical in (("Nod", True), ("Talk", False)):
        first = head_centroid(model.rest + gestures[name].offset(np.pi / 2))
        second = head_centroid(model.rest + gestures[name].offset(3 * np.pi / 2))
        dx, dy = np.abs(second - first)
        assert max(dx, dy) > 3  # pixels
        assert (dy > dx) == vertical
    bgr = render_shadow(model, model.rest, bgr=True)
    assert bgr.shape == (240, 320, 3)


def test_bad_scene_is_refused() -> None:
    model = RobotModel.load("wam4")
    with pytest.raises(RobotConfigError, match="light"):
        render_shadow(model, model.rest, light=(-3.0, 0.0, 1.0))
    with pytest.raises(RobotConfigError, match="too small"):
        render_shadow(model, model.rest, size=(4, 4))
    assert DEFAULT_LIGHT[0] > 0
