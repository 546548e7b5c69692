"""Frame sources: image folders, video files, devices, URLs and the synthetic camera."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.exceptions import SourceError, TimelineError
from perception.frames import FrameSource
from perception.person import PersonAppearance
from perception.scene import Nuisances
from perception.sources import ImageFolderSource, VideoCaptureSource, open_source
from perception.synthetic import SyntheticCamera
from perception.timeline import Segment, Timeline


def _write_frames(folder: Path, count: int) -> list[np.ndarray]:
    images = []
    for index in range(count):
        image = np.full((48, 64, 3), 20 * index, np.uint8)
        cv2.imwrite(str(folder / f"frame_{index:03d}.png"), image)
        images.append(image)
    return images


def test_image_folder_in_name_order(tmp_path: Path) -> None:
    images = _write_frames(tmp_path, 4)
    (tmp_path / "notes.txt").write_text("not an image")
    source = open_source(str(tmp_path))
    assert isinstance(source, ImageFolderSource)
    packets = list(source)
    assert [p.index for p in packets] == [0, 1, 2, 3]
    assert all(np.array_equal(p.image, im) for p, im in zip(packets, images))
    assert source.read() is None  # stays at the end
    source.reopen()
    assert source.read().index == 0
    source.close()
    with pytest.raises(SourceError, match="closed"):
        source.read()


def test_image_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no images"):
        open_source(str(tmp_path))
    (tmp_path / "broken.png").write_bytes(b"not a png")
    source = open_source(str(tmp_path))
    with pytest.raises(SourceError, match="broken.png"):
        source.read()


def test_video_file_written_by_videowriter(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for index in range(12):
        writer.write(np.full((48, 64, 3), 10 * index, np.uint8))
    writer.release()
    source = open_source(str(path))
    assert isinstance(source, VideoCaptureSource) and not source.live
    packets = list(source)
    assert len(packets) == 12
    assert [p.index for p in packets] == list(range(12))
    assert packets[1].timestamp_s == pytest.approx(1 / 30.0, abs=1e-6)
    assert abs(float(packets[5].image.mean()) - 50) < 4  # the frames in order
    source.reopen()
    assert source.read(timeout_s=2.0).index == 0
    source.close()


def test_missing_and_bad_sources_fail_fast(tmp_path: Path) -> None:
    started = time.monotonic()
    with pytest.raises(SourceError, match="camera 7"):
        open_source("7")
    with pytest.raises(SourceError, match="no such file"):
        open_source(str(tmp_path / "missing.mp4"))
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"\x00" * 100)
    with pytest.raises(SourceError, match="garbage.mp4"):
        open_source(str(garbage))
    with pytest.raises(SourceError, match="seed"):
        open_source("synthetic:abc")
    with pytest.raises(SourceError, match="empty"):
        open_source("  ")
    assert time.monotonic() - started < 5.0


def test_unreachable_url_fails_within_its_timeout() -> None:
    started = time.monotonic()
    with pytest.raises(SourceError, match="127.0.0.1"):
        open_source("http://127.0.0.1:9/none.mjpg", open_timeout_s=3.0)
    assert time.monotonic() - started < 8.0


def test_synthetic_camera_is_deterministic_and_labelled() -> None:
    timeline = Timeline([Segment(0, 10, "Nod"), Segment(10, 20, "Talk")])
    person = PersonAppearance.random(np.random.default_rng(3))
    first = SyntheticCamera(person, seed=11, timeline=timeline, n_frames=25)
    second = SyntheticCamera(person, seed=11, timeline=timeline, n_frames=25)
    packets = list(first)
    assert len(packets) == 25 and all(p.image.shape == (480, 640, 3) and p.image.dtype == np.uint8 for p in packets)
    assert [p.truth for p in packets] == ["Nod"] * 10 + ["Talk"] * 10 + ["None"] * 5
    assert all(np.array_equal(a.image, b.image) for a, b in zip(packets, second))
    other = SyntheticCamera(person, seed=12, timeline=timeline, n_frames=1).read()
    assert not np.array_equal(other.image, packets[0].image)
    first.reopen()
    assert np.array_equal(first.read().image, packets[0].image)
    assert isinstance(first, FrameSource)


def test_live_driving_and_per_person_variation() -> None:
    camera = SyntheticCamera(seed=5, nuisances=Nuisances.none())
    camera.set_gesture("Talk")
    mouths = []
    for _ in range(40):
        packet = camera.read()
        assert packet.truth == "Talk"
        pose = camera.last_pose
        mouths.append(np.hypot(*np.subtract(pose.fingertip1, pose.fingertip2)))
    assert max(mouths) - min(mouths) > 0.3 * camera.person.hand_size_px  # the mouth opens and closes
    camera.set_gesture("None")
    assert camera.read().truth == "None"
    with pytest.raises(SourceError, match="Wave"):
        camera.set_gesture("Wave")
    people = {PersonAppearance.random(np.random.default_rng(seed)) for seed in range(5)}
    assert len({p.hand_size_px for p in people}) == 5 and len({p.skin_bgr for p in people}) == 5
    with pytest.raises(ValueError, match="hand_size_px"):
        PersonAppearance(hand_size_px=1000.0)


def test_nod_pitches_the_hand() -> None:
    camera = SyntheticCamera(seed=5, nuisances=Nuisances.none())
    camera.set_gesture("Nod")
    angles = []
    for _ in range(40):
        camera.read()
        pose = camera.last_pose
        angles.append(np.arctan2(pose.hand_centre[1] - pose.wrist[1], pose.hand_centre[0] - pose.wrist[0]))
    assert max(angles) - min(angles) > camera.person.nod_amplitude_rad


def test_timeline_csv_errors(tmp_path: Path) -> None:
    cases = {
        "start,end,gesture\n0,10,Nod\n": "header",
        "start_frame,end_frame,gesture\n0,10,Wave\n": "line 2",
        "start_frame,end_frame,gesture\n0,x,Nod\n": "integers",
        "start_frame,end_frame,gesture\n0,10,Nod\n5,20,Talk\n": "overlapping",
        "start_frame,end_frame,gesture\n10,5,Nod\n": "start_frame < end_frame",
        "start_frame,end_frame,gesture\n": "no segments",
        "start_frame,end_frame,gesture\n0,10\n": "3 fields",
    }
    for number, (text, expected) in enumerate(cases.items()):
        path = tmp_path / f"t{number}.csv"
        path.write_text(text)
        with pytest.raises(TimelineError, match=expected) as caught:
            Timeline.read_csv(path)
        assert str(path) in str(caught.value)
    good = tmp_path / "good.csv"
    good.write_text("start_frame,end_frame,gesture\n5,8,Talk\n0,5,Nod\n")
    timeline = Timeline.read_csv(good)
    assert timeline.labels() == ["Nod"] * 5 + ["Talk"] * 3 and timeline.label_at(9) is None


def test_a_source_that_never_opens_does_not_hang(tmp_path: Path) -> None:
    import os

    pipe = tmp_path / "stalled.mp4"
    os.mkfifo(pipe)  # opening it for reading blocks until a writer comes
    started = time.monotonic()
    with pytest.raises(SourceError, match="did not open within 1 s"):
        open_source(str(pipe), open_timeout_s=1.0)
    assert time.monotonic() - started < 3.0
    with open(pipe, "wb"):  # release the worker thread
        pass
