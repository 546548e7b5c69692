"""The synthetic camera rendered ahead in a second process gives the camera's own frames, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.exceptions import SourceError
from perception.person import PersonAppearance
from perception.scene import Nuisances
from perception.synthetic import SyntheticCamera
from perception.timeline import Timeline
from sessions.render_ahead import RenderAheadCamera

# every event of the renderer often (occlusions, whole and partial leaves, a second hand, motion blur)
BUSY = Nuisances(occlusions_per_min=40, leaves_per_min=12, partial_leaves_per_min=12, skin_objects=("second_hand",),
                 second_hand_per_min=30)


def _camera(seed: int, **options: object) -> SyntheticCamera:
    return SyntheticCamera(PersonAppearance.random(np.random.default_rng([seed, 21])), seed=seed, width=320, height=240,
                           nuisances=BUSY, **options)  # type: ignore[arg-type]


def _plan(seed: int, n: int = 50) -> list[tuple[str | None, int]]:
    """(gesture asked for or None for no call, frames read after it): changes every 1-12 frames, repeats too."""
    rng = np.random.default_rng(seed)
    return [(str(rng.choice(["Nod", "Talk", "None"])) if rng.random() < 0.75 else None, int(rng.integers(1, 13)))
            for _ in range(n)]


def _frames(camera: SyntheticCamera | RenderAheadCamera, plan: list[tuple[str | None, int]]) -> list[tuple]:
    out = []
    for gesture, reads in plan:
        if gesture is not None:
            camera.set_gesture(gesture)
        for _ in range(reads):
            packet = camera.read()
            assert packet is not None
            out.append((packet.index, packet.timestamp_s, packet.truth, packet.image.copy(), camera.last_pose))
    return out


def _assert_same(expected: list[tuple], got: list[tuple]) -> None:
    assert len(got) == len(expected)
    for want, have in zip(expected, got):
        assert have[:3] == want[:3]
        assert have[3].dtype == np.uint8 and np.array_equal(have[3], want[3]), f"frame {want[0]} differs"
        assert have[4] == want[4]


@pytest.mark.parametrize("seed", [3, 8])
def test_frames_are_the_cameras_own_for_any_gesture_sequence(seed: int) -> None:
    plan = _plan(seed)
    expected = _frames(_camera(seed), plan)
    ahead = RenderAheadCamera(_camera(seed), slots=3)
    try:
        _assert_same(expected, _frames(ahead, plan))
        assert ahead.frame_index == len(expected)
    finally:
        ahead.close()


def test_checkpoint_renders_the_same_frames_as_the_camera() -> None:
    camera = _camera(5)
    camera.set_gesture("Nod")
    for _ in range(7):
        camera.read()
    copy = camera.checkpoint()
    plan = [("Talk", 9), ("None", 4), ("Nod", 11)]
    _assert_same(_frames(camera, plan), _frames(copy, plan))


def test_a_timeline_camera_ends_where_the_camera_ends_and_reopens() -> None:
    timeline = Timeline.random(np.random.default_rng(4), 40, min_frames=5, max_frames=12)
    direct = [(p.index, p.truth, p.image) for p in _camera(4, timeline=timeline, n_frames=40)]
    ahead = RenderAheadCamera(_camera(4, timeline=timeline, n_frames=40))
    try:
        got = []
        while (packet := ahead.read()) is not None:
            got.append((packet.index, packet.truth, packet.image))
        assert ahead.read() is None
        assert [g[:2] for g in got] == [d[:2] for d in direct]
        assert all(np.array_equal(g[2], d[2]) for g, d in zip(got, direct))
        ahead.reopen()
        again = ahead.read()
        assert again is not None and again.index == 0 and np.array_equal(again.image, direct[0][2])
    finally:
        ahead.close()


def test_a_session_loop_with_render_ahead_stores_the_same_steps(tmp_path: Path) -> None:
    """The embedded loop (pixels, pipeline, simulated WAM) with and without rendering ahead: same steps,
    same frame labels (the pipeline's per-frame results), same measured arm. (The second loop reads
    the first one's calibration from the cache.)"""
    from sessions.embedded import build_embedded_loop

    def run(render_ahead: bool) -> list[tuple]:
        loop = build_embedded_loop(seed=2, calibration_seconds=9.0, render_ahead=render_ahead, calibration_cache=tmp_path)
        steps = loop.run_steps(6)
        camera = loop.pixel_sensor.camera if loop.pixel_sensor is not None else None
        if isinstance(camera, RenderAheadCamera):
            camera.close()
        return [(s.person_behaviour, s.robot_behaviour, s.measured_robot_behaviour, s.action, s.observation, s.frame_labels)
                for s in steps]

    assert run(True) == run(False)


def test_bad_gesture_and_closed_camera_fail_clearly() -> None:
    ahead = RenderAheadCamera(_camera(1))
    with pytest.raises(SourceError, match="Wave"):
        ahead.set_gesture("Wave")
    assert ahead.read() is not None
    ahead.close()
    with pytest.raises(SourceError, match="closed"):
        ahead.read()
    with pytest.raises(SourceError, match="SyntheticCamera"):
        RenderAheadCamera(object())  # type: ignore[arg-type]


def test_a_dead_rendering_process_is_a_source_error_not_a_hang() -> None:
    ahead = RenderAheadCamera(_camera(1))
    try:
        assert ahead.read() is not None
        assert ahead._child is not None
        ahead._child.kill()
        ahead._child.wait()
        with pytest.raises(SourceError, match="rendering process"):
            for _ in range(10):  # frames already in flight may still arrive
                ahead.read()
    finally:
        ahead.close()


def test_reopen_gives_the_same_frames_at_any_size() -> None:
    """The camera's own reopen starts again from the person as given (the hand is scaled to the frame once)."""
    camera = _camera(6)
    first = [camera.read().image for _ in range(3)]  # type: ignore[union-attr]
    camera.reopen()
    again = [camera.read().image for _ in range(3)]  # type: ignore[union-attr]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
