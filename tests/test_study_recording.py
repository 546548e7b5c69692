"""A real .rrd written through SessionRecording and read back with rerun.chunk.RrdReader."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sessions import entities as E
from sessions.events import SurveySubmitted
from sessions.protocol import Participant, StudyProtocol, SurveyAnswers
from sessions.records import FrameRecord, StepRecord
from sessions.recording import RecordingError, SessionRecording
from sessions.recovery import RecoveryError, entity_row_counts, max_time_s, scalar_rows, verify_recording

FRAMES_PER_STEP = 4  # 30 fps camera, 7.5 Hz steps


@dataclass(frozen=True)
class _Hand:
    """The fields of perception.PerceptionResult that the recording reads."""

    wrist: tuple[float, float] | None
    hand_centre: tuple[float, float] | None
    fingertip1: tuple[float, float] | None
    fingertip2: tuple[float, float] | None
    probabilities: np.ndarray
    label: str


def _records(n_frames: int, hand_every: int = 3) -> list[tuple[FrameRecord, StepRecord | None]]:
    rng = np.random.default_rng(0)
    image = np.zeros((120, 160, 3), np.uint8)
    image[40:80, 60:100] = (40, 80, 200)
    out = []
    for i in range(n_frames):
        found = i % hand_every != 0
        hand = _Hand((10.0 + i, 20.0), (30.0, 40.0), (50.0, 60.0) if found else None, None,
                     np.array([0.2, 0.3, 0.5]), "None") if found else _Hand(None, None, None, None, np.ones(3) / 3, "None")
        frame = FrameRecord(i, i / 30.0, i // FRAMES_PER_STEP, image, hand, "None", rng.normal(size=4), rng.normal(size=4))
        step = None
        if i % FRAMES_PER_STEP == FRAMES_PER_STEP - 1:
            k = i // FRAMES_PER_STEP
            tests = {"[0 0]": 0.5, "[1 1]": 0.4} if k < 5 else {"[0 0]": 0.6}  # fewer core tests after discovery
            step = StepRecord(k, i / 30.0, "imitate", "Nod", "Talk", "Nod", 1, 1, "exploration",
                              "exploration" if k < 5 else "exploitation", 0.9 ** k, (0.3, 0.7), 1, tests)
        out.append((frame, step))
    return out


@pytest.mark.parametrize("consent", ["full-video", "landmarks", "no-video"])
def test_every_stream_is_read_back_with_its_count(tmp_path: Path, consent: str) -> None:
    path = tmp_path / "session.rrd"
    recording = SessionRecording(path, "S-test", consent, video_fps=15.0)
    recording.log_model(["j1", "j2", "j3", "j4"], "<robot name='wam4'/>", "wam4")
    protocol = StudyProtocol(Participant("P1", consent))
    for event in (protocol.begin_calibration, protocol.finish_calibration, protocol.start_phase):
        recording.on_event(event(0.0))
    n_frames = 60
    for frame, step in _records(n_frames):
        recording.on_event(frame)
        if step is not None:
            recording.on_event(step)
    recording.on_event(protocol.stop_phase(2.0))
    recording.on_event(SurveySubmitted("imitate", SurveyAnswers(5, 4, "led"), 2.0))
    recording.close()

    counts = entity_row_counts(path)
    n_steps = n_frames // FRAMES_PER_STEP
    n_hands = sum(1 for i in range(n_frames) if i % 3 != 0)
    for entity in E.FRAME_ENTITIES:
        assert counts[entity] == n_frames, entity
    for entity in E.STEP_ENTITIES:
        assert counts[entity] == n_steps, entity
    core = scalar_rows(path, E.CORE_TESTS)  # one vector per step; [1 1] dropped after step 5
    assert len(core) == n_steps and [int(np.isnan(v).sum()) for v in core] == [0] * 5 + [1] * (n_steps - 5)
    assert core[0].tolist() == [0.5, 0.4] and core[-1][0] == 0.6
    assert counts[E.CAMERA_IMAGE] == (n_frames // 2 if consent == "full-video" else 0)
    assert counts[E.OVERLAY_POINTS] == (0 if consent == "no-video" else n_hands)
    assert counts[E.PROTOCOL] == 4 and counts[E.SURVEY] == 1 and counts[E.SURVEY_RATINGS] == 1
    assert entity_row_counts(path, static=True)[E.ROBOT_MODEL] == 1
    assert {k: v for k, v in counts.items() if not k.startswith("__")} == dict(recording.counts)
    assert max_time_s(path) == pytest.approx(2.0)
    from rerun.chunk import RrdReader

    assert len(RrdReader(str(path)).blueprints()) == 1  # the review layout travels with the file
    assert verify_recording(path)[0]


def test_a_bad_consent_tier_or_unreadable_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="consent tier"):
        SessionRecording(tmp_path / "x.rrd", "S", "all")
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"\x00not a recording" * 64)
    with pytest.raises(RecoveryError, match="not a readable Rerun recording"):
        entity_row_counts(junk)
    assert verify_recording(junk)[0] is False



def _camera_jpegs(path: Path) -> list[tuple[int, bytes]]:
    """(frame index, JPEG bytes) of every camera image in the file, in frame order."""
    import warnings

    from rerun.chunk import RrdReader

    rows: list[tuple[int, bytes]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = RrdReader(str(path)).stream().to_chunks()
    for chunk in chunks:
        if str(chunk.entity_path).lstrip("/") != E.CAMERA_IMAGE or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        blob = next(n for n in batch.schema.names if n.endswith("EncodedImage:blob"))
        frames = batch.column(E.TIMELINE_FRAME).cast("int64").to_pylist()
        rows += [(int(f), bytes(b[0])) for f, b in zip(frames, batch.column(blob).to_pylist())]
    return sorted(rows)


def test_camera_frames_are_kept_as_the_jpeg_of_the_frame_as_it_was_logged(tmp_path: Path) -> None:
    """Frames are encoded off the loop's thread: the file holds, in order, the JPEG of each frame as it
    was when logged (a caller that reuses its buffer afterwards changes nothing)."""
    import cv2

    path = tmp_path / "session.rrd"
    recording = SessionRecording(path, "S-jpeg", "full-video", video_fps=30.0, jpeg_quality=80)
    rng = np.random.default_rng(1)
    buffer = np.zeros((96, 128, 3), np.uint8)
    expected = []
    for i in range(40):
        buffer[:] = rng.integers(0, 256, size=buffer.shape, dtype=np.uint8)
        expected.append((i, cv2.imencode(".jpg", buffer, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()))
        recording.on_event(FrameRecord(i, i / 30.0, 0, buffer, None, "None", np.zeros(0), np.zeros(0)))
        buffer[:] = 0  # the caller's buffer is reused at once
    recording.close()
    assert _camera_jpegs(path) == expected
    assert recording.counts[E.CAMERA_IMAGE] == 40
