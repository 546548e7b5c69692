"""One Rerun recording (.rrd) per session, written through an explicit ``rr.RecordingStream``.

What is kept of the camera follows the consent tier (``sessions.protocol.CONSENT_TIERS``):
full-video keeps JPEG frames (at most ``video_fps``) and the overlay points, landmarks keeps
only the overlay points, no-video keeps neither (labels and probabilities are always kept).
Entity paths are in :mod:`sessions.entities`. The recording subscribes to the session's
event stream (:meth:`SessionRecording.on_event`). The stream is flushed to disk every
``flush_interval_s`` (0.2 s) so a killed process loses little (see sessions.recovery); each
flush starts new chunks, so a finished recording is compacted once (``rerun rrd optimize``,
sessions.recovery.optimize_recording) when the session closes.

The file is private (0600, sessions.files). When the disk fills, the SDK's file writer stops
for good: :class:`RecordingFullError` is raised once, the recording is ``broken`` from then
on (every later log call does nothing) and is left without its footer for recovery to repair.
"""

from __future__ import annotations

import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sessions import entities as E
from sessions.events import Alert, Event, SessionClosed, SurveySubmitted
from sessions.exceptions import SessionError
from sessions.files import PRIVATE_FILE_MODE, DiskFullError, disk_full_message, is_disk_full, make_private_dir
from sessions.protocol import CONSENT_TIERS, SurveyAnswers, Transition
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord

APP_ID = "shadowpsr"
LOW_SPACE_FOR_RECORDING = 16 << 20  # [bytes] a failed flush with less free than this is a full disk
DISCONNECT_TIMEOUT_S = 10.0  # [s] finishing the file; the SDK can wait for ever on a file writer that died
STUCK_STREAMS: list[rr.RecordingStream] = []
"""Streams whose file could not be finished in time (a dead file writer): kept referenced, and the
SDK's exit handler is unregistered, so the process can still exit (see ``needs_hard_exit``)."""


def needs_hard_exit() -> bool:
    """True when a recording stream got stuck: the command should end with ``os._exit`` after its
    files are closed, because the SDK would wait for ever at interpreter exit."""
    return bool(STUCK_STREAMS)


class RecordingError(SessionError):
    """A recording cannot be written or read as asked."""


class RecordingFullError(RecordingError, DiskFullError):
    """The disk filled while the recording was written: it keeps what was flushed before."""


def review_blueprint() -> rrb.Blueprint:
    """The layout for reviewing a session: camera and logs left, time series right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin=E.CAMERA, name="camera"),
                rrb.TextLogView(origin=E.LOOP_STEP_LOG, name="steps"),
                rrb.TextLogView(origin="survey", contents=["/survey/**", f"/{E.PROTOCOL}", f"/{E.ALERTS}"],
                                name="protocol, survey, alerts"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=E.PERCEPTION, name="gesture probabilities"),
                rrb.TimeSeriesView(origin=E.LOOP, name="a/o stream"),
                rrb.TimeSeriesView(origin=E.CONTROLLER, name="controller"),
                rrb.TimeSeriesView(origin=E.PSR, name="predictions"),
                rrb.TimeSeriesView(origin=E.ROBOT, name="robot joints [rad]"),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def _point(value: object) -> list[float] | None:
    if value is None:
        return None
    array = np.asarray(value, dtype=float).reshape(-1)
    return [float(array[0]), float(array[1])] if array.size >= 2 and np.all(np.isfinite(array[:2])) else None


class SessionRecording:
    """Writes a session's frames, steps, transitions and surveys to ``path`` (.rrd)."""

    def __init__(
        self,
        path: str | Path,
        session_id: str,
        consent: str,
        video_fps: float = 15.0,
        jpeg_quality: int = 75,
        flush_interval_s: float = 0.2,
        clock: Callable[[], float] | None = None,
    ) -> None:
        if consent not in CONSENT_TIERS:
            raise RecordingError(f"consent tier {consent!r} unknown; use one of {', '.join(CONSENT_TIERS)}")
        if not 0 < video_fps <= 240:
            raise RecordingError(f"video_fps must be in (0, 240], got {video_fps}")
        if not 1 <= jpeg_quality <= 100:
            raise RecordingError(f"jpeg_quality must be 1-100, got {jpeg_quality}")
        self.path = Path(path)
        self.consent = consent
        self.video_fps = float(video_fps)
        self.jpeg_quality = int(jpeg_quality)
        self.flush_interval_s = float(flush_interval_s)
        self._clock = clock or time.monotonic  # [s] when flushes are due (a benchmark passes session time)
        self.counts: Counter[str] = Counter()  # temporal rows logged per entity path
        self.static_counts: Counter[str] = Counter()  # static rows (the model) per entity path
        self.global_step = 0  # session-wide step counter (the `step` timeline)
        self._last_video_time = -np.inf
        self._last_flush = self._clock()
        self._last_stage: str | None = None
        self._core_order: list[str] = []  # core tests in the order of the CORE_TESTS vector
        batcher = rr.ChunkBatcherConfig(flush_tick=self.flush_interval_s)
        self.stream = rr.RecordingStream(APP_ID, recording_id=session_id, batcher_config=batcher)
        self.stream.set_log_time_enabled(False)  # the `time` timeline is the session clock; wall time is in the DB
        self.broken = False  # the disk filled: nothing more is written (see the module docstring)
        try:
            make_private_dir(self.path.parent)
            os.close(os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, PRIVATE_FILE_MODE))  # the SDK keeps the mode
            self.stream.save(self.path, default_blueprint=review_blueprint())
        except Exception as error:  # the SDK raises its own types for sink failures
            if is_disk_full(error, self.path.parent):
                raise RecordingFullError(disk_full_message(self.path.parent, f"{self.path.name} cannot be written")) from None
            raise RecordingError(f"{self.path}: cannot write the recording ({error})") from None
        self.stream.log(E.GESTURE_PROBABILITIES, rr.SeriesLines(names=list(BEHAVIOURS)), static=True)
        self.stream.log(E.LOOP_BEHAVIOURS, rr.SeriesLines(names=["robot X_t", "person Y_t"]), static=True)
        self.stream.log(E.PREDICTED_OBSERVATION, rr.SeriesLines(names=["Pr(O=0)", "Pr(O=1)"]), static=True)
        self.stream.log(E.SURVEY_RATINGS, rr.SeriesLines(names=["q1", "q2"]), static=True)

    # -- what is logged
    def on_event(self, event: Event) -> None:
        """The session's event stream: every frame, step, transition, survey and alert."""
        if isinstance(event, FrameRecord):
            self.log_frame(event)
        elif isinstance(event, StepRecord):
            self.log_step(event)
        elif isinstance(event, Transition):
            self.log_transition(event)
        elif isinstance(event, SurveySubmitted):
            self.log_survey(event.phase, event.answers, event.time_s)
        elif isinstance(event, Alert):
            self.log_alert(event)
        elif isinstance(event, SessionClosed):
            self.flush()

    def log_model(self, joint_names: list[str], urdf_xml: str | None = None, name: str = "") -> None:
        """The robot model, once, as static data: its joint names and (if given) its URDF."""
        text = f"# robot {name}\n\njoints (order of the q series): {', '.join(joint_names)}\n"
        if urdf_xml:
            text += "\n```xml\n" + urdf_xml + "\n```\n"
        self.stream.log(E.ROBOT_MODEL, rr.TextDocument(text, media_type="text/markdown"), static=True)
        self.stream.log(E.ROBOT_Q_COMMANDED, rr.SeriesLines(names=list(joint_names)), static=True)
        self.stream.log(E.ROBOT_Q_MEASURED, rr.SeriesLines(names=list(joint_names)), static=True)
        self.static_counts[E.ROBOT_MODEL] += 1

    def _time(self, time_s: float, frame_index: int | None = None) -> None:
        self.stream.set_time(E.TIMELINE_STEP, sequence=self.global_step)
        self.stream.set_time(E.TIMELINE_TIME, duration=float(time_s))
        if frame_index is not None:
            self.stream.set_time(E.TIMELINE_FRAME, sequence=int(frame_index))

    def _log(self, path: str, value: rr.AsComponents) -> None:
        if self.broken:
            return
        self.stream.log(path, value)
        self.counts[path] += 1

    def log_frame(self, frame: FrameRecord) -> None:
        """One camera frame: perception output, robot joints, and what consent allows of the image."""
        self._time(frame.time_s, frame.frame_index)
        result = frame.perception
        video_due = frame.time_s - self._last_video_time >= 1.0 / self.video_fps - 1e-6
        if self.consent == "full-video" and frame.image is not None and video_due:
            self._last_video_time = frame.time_s
            ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if ok:
                self._log(E.CAMERA_IMAGE, rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
        if result is not None and self.consent in ("full-video", "landmarks"):
            points = [("wrist", _point(result.wrist)), ("hand_centre", _point(result.hand_centre)),
                      ("fingertip1", _point(result.fingertip1)), ("fingertip2", _point(result.fingertip2))]
            found = [(n, p) for n, p in points if p is not None]
            if found:
                self._log(E.OVERLAY_POINTS, rr.Points2D([p for _, p in found], labels=[n for n, _ in found], radii=4.0))
        if result is not None:  # behaviour-level sensing has no perception result
            self._log(E.GESTURE_PROBABILITIES, rr.Scalars(np.asarray(result.probabilities, dtype=float).reshape(-1)))
            self._log(E.GESTURE_LABEL, rr.TextLog(str(result.label), level="INFO"))
        for path, q in ((E.ROBOT_Q_COMMANDED, frame.robot_q_commanded), (E.ROBOT_Q_MEASURED, frame.robot_q_measured)):
            joints = np.asarray(q, dtype=float).reshape(-1)  # (n_joints,) [rad]; empty for a behaviour-level rig
            if joints.size:
                self._log(path, rr.Scalars(joints))
        self.maybe_flush()

    def log_step(self, step: StepRecord) -> None:
        """One coded step: a/o pair, behaviours, controller stage and alpha, every prediction."""
        self._time(step.time_s)
        index = {b: i for i, b in enumerate(BEHAVIOURS)}
        self._log(E.LOOP_ACTION, rr.Scalars(float(step.action)))
        self._log(E.LOOP_OBSERVATION, rr.Scalars(float(step.observation)))
        self._log(E.LOOP_BEHAVIOURS, rr.Scalars([float(index.get(step.robot_behaviour, -1)),
                                                 float(index.get(step.person_behaviour, -1))]))
        self._log(E.LOOP_STEP_LOG, rr.TextLog(
            f"{step.phase} step {step.step}: X={step.robot_behaviour} Y={step.person_behaviour} "
            f"A={step.action} O={step.observation} {step.origin} {step.test}".rstrip(), level="INFO"))
        self._log(E.CONTROLLER_STAGE, rr.TextLog(step.stage, level="WARN" if step.stage != self._last_stage else "DEBUG"))
        self._last_stage = step.stage
        self._log(E.CONTROLLER_EXPLORATION, rr.Scalars(float(step.exploration_probability)))
        self._log(E.PREDICTED_OBSERVATION, rr.Scalars([float(p) for p in step.predicted_observation]))
        self._log(E.PREDICTION_ERROR, rr.Scalars(float(step.prediction_error)))
        self._log_core_tests(step.core_test_predictions)
        self.global_step += 1
        self.maybe_flush()

    def _log_core_tests(self, predictions: dict[str, float]) -> None:
        """All core-test predictions as one vector (one chunk per flush, not one per test); the
        order is fixed by the first step (the initial core set), NaN where a test was dropped."""
        new = [test for test in predictions if test not in self._core_order]
        if new and not self.broken:
            self._core_order.extend(new)
            self.stream.log(E.CORE_TESTS, rr.SeriesLines(names=list(self._core_order)), static=True)
        values = [float(predictions.get(test, np.nan)) for test in self._core_order]  # (n_tests,)
        if values:
            self._log(E.CORE_TESTS, rr.Scalars(values))

    def log_transition(self, transition: Transition, time_s: float | None = None) -> None:
        self._time(transition.time_s if time_s is None else time_s)
        text = f"{transition.event}: {transition.from_state} -> {transition.to_state}"
        if transition.phase:
            text += f" [{transition.phase}]"
        if transition.detail:
            text += f" ({transition.detail})"
        self._log(E.PROTOCOL, rr.TextLog(text, level="INFO"))
        self.maybe_flush()

    def log_alert(self, alert: Alert) -> None:
        self._time(alert.time_s)
        self._log(E.ALERTS, rr.TextLog(f"{alert.kind}: {alert.message}", level="ERROR" if alert.kind == "loop error" else "WARN"))
        self.flush()

    def log_survey(self, phase: str, answers: SurveyAnswers, time_s: float) -> None:
        self._time(time_s)
        marker = " (simulated participant)" if answers.simulated else ""
        self._log(E.SURVEY, rr.TextLog(f"{phase}{marker}: q1={answers.q1} q2={answers.q2} q3={answers.q3!r}", level="INFO"))
        self._log(E.SURVEY_RATINGS, rr.Scalars([float(answers.q1), float(answers.q2)]))
        self.flush()

    # -- durability
    def maybe_flush(self) -> bool:
        """Flush when the last flush is older than ``flush_interval_s``; True if it did."""
        if self._clock() - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Everything logged so far to the file; :class:`RecordingFullError` (once) if the disk is
        full, :class:`RecordingError` for any other write failure (the recording is broken then)."""
        self._last_flush = self._clock()
        if self.broken:
            return
        try:
            self.stream.flush(timeout_sec=5.0)
        except Exception as error:  # the SDK's RuntimeError: its file writer stopped or is stuck
            self.broken = True
            if is_disk_full(error, self.path.parent, below_bytes=LOW_SPACE_FOR_RECORDING):
                raise RecordingFullError(disk_full_message(self.path.parent, f"{self.path.name} could not be written")) from None
            raise RecordingError(f"{self.path}: the recording could not be written ({error})") from None

    def close(self) -> None:
        """Flush and finish the file (writes its footer; a broken recording is left as it is).

        The SDK's disconnect runs on a helper thread with a timeout: with a file writer that died
        on a full disk it can wait for ever; the stream is then kept in ``STUCK_STREAMS``."""
        try:
            self.flush()
        finally:
            done = threading.Event()

            def finish() -> None:
                self.stream.disconnect()
                done.set()

            threading.Thread(target=finish, name="recording-close", daemon=True).start()
            if not done.wait(DISCONNECT_TIMEOUT_S if not self.broken else 2.0):
                self.broken = True
                STUCK_STREAMS.append(self.stream)
                rr.unregister_shutdown()
