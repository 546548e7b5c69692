"""One Rerun recording (.rrd) per session, written through an explicit ``rr.RecordingStream``.

What is kept of the camera follows the consent tier (``sessions.protocol.CONSENT_TIERS``):
full-video keeps JPEG frames (at most ``video_fps``) and the overlay points, landmarks keeps
only the overlay points, no-video keeps neither (labels and probabilities are always kept).
Entity paths are in :mod:`sessions.entities`; the arm in 3D and its shadow come from
:mod:`sessions.arm_scene`. The recording subscribes to the session's event stream
(:meth:`SessionRecording.on_event`).

Frames and steps are many and small: their rows wait in memory (:mod:`sessions.recording_rows`)
and go out as columns (``send_columns``) at each flush, which costs the loop thread a fraction of one ``log`` call
per row. The camera frames kept are JPEG-encoded on a thread of their own (the same bytes,
off the loop's thread) and waited for at the flush. Transitions, surveys, alerts and notes are logged at once and flushed. The stream is
flushed to disk every ``flush_interval_s`` (0.2 s) so a killed process loses little (see
sessions.recovery), and everything flushed can be read while the file is still being written
(sessions.snapshot). Each flush starts new chunks, so a finished recording is compacted once
(``rerun rrd optimize``, sessions.recovery.optimize_recording) when the session closes.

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
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr

from sessions import entities as E
from sessions.blueprint import review_blueprint
from sessions.events import Alert, Event, Note, SessionClosed, SurveySubmitted
from sessions.exceptions import SessionError
from sessions.files import PRIVATE_FILE_MODE, DiskFullError, disk_full_message, is_disk_full, make_private_dir
from sessions.protocol import CONSENT_TIERS, SurveyAnswers, Transition
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord
from sessions.recording_rows import PendingRows, encode_jpeg, overlay_point

if TYPE_CHECKING:
    from robot.model import RobotModel
    from sessions.arm_scene import ArmScene

APP_ID = "shadowpsr"
SHADOW_HZ = 2.0  # [Hz] shadow images recorded per second of running phase (drawing one costs a few ms)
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


class SessionRecording:
    """Writes a session's frames, steps, transitions, surveys, alerts and notes to ``path`` (.rrd)."""

    def __init__(
        self,
        path: str | Path,
        session_id: str,
        consent: str,
        video_fps: float = 15.0,
        jpeg_quality: int = 75,
        flush_interval_s: float = 0.2,
        clock: Callable[[], float] | None = None,
        shadow_hz: float = SHADOW_HZ,
    ) -> None:
        if consent not in CONSENT_TIERS:
            raise RecordingError(f"consent tier {consent!r} unknown; use one of {', '.join(CONSENT_TIERS)}")
        if not 0 < video_fps <= 240:
            raise RecordingError(f"video_fps must be in (0, 240], got {video_fps}")
        if not 1 <= jpeg_quality <= 100:
            raise RecordingError(f"jpeg_quality must be 1-100, got {jpeg_quality}")
        if not shadow_hz > 0:
            raise RecordingError(f"shadow_hz must be positive, got {shadow_hz}")
        self.path = Path(path)
        self.session_id = session_id
        self.consent = consent
        self.video_fps = float(video_fps)
        self.jpeg_quality = int(jpeg_quality)
        self.flush_interval_s = float(flush_interval_s)
        self.shadow_hz = float(shadow_hz)
        self._clock = clock or time.monotonic  # [s] when flushes are due (a benchmark passes session time)
        self.counts: Counter[str] = Counter()  # temporal rows logged per entity path
        self.static_counts: Counter[str] = Counter()  # static rows (the model) per entity path
        self.global_step = 0  # session-wide step counter (the `step` timeline)
        self._frame_index = 0  # the last camera frame's index (the `frame` timeline of the rows that follow)
        self._last_video_time = -np.inf
        self._last_shadow_time = -np.inf
        self._last_flush = self._clock()
        self._last_stage: str | None = None
        self._core_order: list[str] = []  # core tests in the order of the CORE_TESTS vector
        self._pending: dict[str, PendingRows] = {}
        self._arm_q: list[np.ndarray] = []  # measured joints of the frames waiting for the flush
        self._arm_index: list[tuple[int, float, int]] = []
        self.arm: ArmScene | None = None
        self._encoder: ThreadPoolExecutor | None = None  # JPEG encoding of the camera frames, started at the first
        self.closed = False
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
        """The session's event stream: every frame, step, transition, survey, alert and note (none once
        the recording is finished: a note after the session's end is in the database only)."""
        if self.closed:
            return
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
        elif isinstance(event, Note):
            self.log_note(event)
        elif isinstance(event, SessionClosed):
            self.flush()

    def log_model(self, joint_names: list[str], urdf_xml: str | None = None, name: str = "") -> None:
        """The robot model's description, once, as static data: its joint names and (if given) its URDF."""
        text = f"# robot {name}\n\njoints (order of the q series): {', '.join(joint_names)}\n"
        if urdf_xml:
            text += "\n```xml\n" + urdf_xml + "\n```\n"
        self.stream.log(E.ROBOT_MODEL, rr.TextDocument(text, media_type="text/markdown"), static=True)
        self.stream.log(E.ROBOT_Q_COMMANDED, rr.SeriesLines(names=list(joint_names)), static=True)
        self.stream.log(E.ROBOT_Q_MEASURED, rr.SeriesLines(names=list(joint_names)), static=True)
        self.static_counts[E.ROBOT_MODEL] += 1

    def log_robot(self, model: RobotModel) -> None:
        """The arm: its description, and its geometry for the 3D view (once); from now on each frame's
        measured joints pose it, and its shadow is drawn on the wall at ``shadow_hz``."""
        from sessions.arm_scene import ArmScene

        self.log_model(list(model.joint_names), model.urdf_xml, model.name)
        self.arm = ArmScene(model)
        self.arm.log_static(self.stream)

    def _row(self, path: str, kind: str, time_s: float, frame_index: int | None = None) -> PendingRows:
        """A new row of ``path`` at the session time (and frame) given; the caller adds its value."""
        pending = self._pending.get(path)
        if pending is None:
            pending = self._pending[path] = PendingRows(kind)
        pending.steps.append(self.global_step)
        pending.times.append(float(time_s))
        pending.frames.append(self._frame_index if frame_index is None else int(frame_index))
        self.counts[path] += 1
        return pending

    def _scalars(self, path: str, values: object, time_s: float, frame_index: int | None = None) -> None:
        self._row(path, "scalars", time_s, frame_index).numbers.append(np.asarray(values, dtype=float).reshape(-1))

    def _text(self, path: str, text: str, level: str, time_s: float, frame_index: int | None = None) -> None:
        row = self._row(path, "text", time_s, frame_index)
        row.texts.append(text)
        row.levels.append(level)

    def _state(self, path: str, state: str, time_s: float) -> None:
        self._row(path, "state", time_s).texts.append(state)

    def _time(self, time_s: float) -> None:
        """The stream's time cursor for a row logged at once (not through the pending columns)."""
        self.stream.set_time(E.TIMELINE_STEP, sequence=self.global_step)
        self.stream.set_time(E.TIMELINE_TIME, duration=float(time_s))
        self.stream.set_time(E.TIMELINE_FRAME, sequence=self._frame_index)

    def _log(self, path: str, value: rr.AsComponents) -> None:
        if self.broken:
            return
        self.stream.log(path, value)
        self.counts[path] += 1

    def log_frame(self, frame: FrameRecord) -> None:
        """One camera frame: perception output, robot joints, and what consent allows of the image."""
        t, index = frame.time_s, frame.frame_index
        self._frame_index = int(index)
        result = frame.perception
        video_due = t - self._last_video_time >= 1.0 / self.video_fps - 1e-6
        if self.consent == "full-video" and frame.image is not None and video_due:
            self._last_video_time = t
            if self._encoder is None:
                self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="recording-jpeg")
            # encoded on a thread (OpenCV lets go of the GIL), from a copy the caller cannot change
            encoding = self._encoder.submit(encode_jpeg, np.array(frame.image, copy=True), self.jpeg_quality)
            self._row(E.CAMERA_IMAGE, "jpeg", t, index).encoding.append(encoding)
        if result is not None and self.consent in ("full-video", "landmarks"):
            points = [("wrist", overlay_point(result.wrist)), ("hand_centre", overlay_point(result.hand_centre)),
                      ("fingertip1", overlay_point(result.fingertip1)), ("fingertip2", overlay_point(result.fingertip2))]
            found = [(n, p) for n, p in points if p is not None]
            if found:
                row = self._row(E.OVERLAY_POINTS, "points", t, index)
                row.points.append(np.asarray([p for _, p in found], dtype=float))
                row.labels.extend(n for n, _ in found)
        if result is not None:  # behaviour-level sensing has no perception result
            self._scalars(E.GESTURE_PROBABILITIES, result.probabilities, t, index)
            self._text(E.GESTURE_LABEL, "no hand" if result.label is None else str(result.label), "INFO", t, index)
        for path, q in ((E.ROBOT_Q_COMMANDED, frame.robot_q_commanded), (E.ROBOT_Q_MEASURED, frame.robot_q_measured)):
            joints = np.asarray(q, dtype=float).reshape(-1)  # (n_joints,) [rad]; empty for a behaviour-level rig
            if joints.size:
                self._scalars(path, joints, t, index)
        measured = np.asarray(frame.robot_q_measured, dtype=float).reshape(-1)
        if self.arm is not None and measured.shape == (self.arm.model.nq,):
            self._arm_q.append(measured)
            self._arm_index.append((self.global_step, float(t), int(index)))
            if t - self._last_shadow_time >= 1.0 / self.shadow_hz - 1e-6:
                self._last_shadow_time = t
                shadow = self.arm.shadow_jpeg(measured)
                if shadow is not None:
                    self._time(t)
                    self._log(E.SHADOW_IMAGE, rr.EncodedImage(contents=shadow, media_type="image/jpeg"))
        self.maybe_flush()

    def log_step(self, step: StepRecord) -> None:
        """One coded step: a/o pair, behaviours (also as the strip's lanes), controller stage and alpha,
        every prediction."""
        t = step.time_s
        index = {b: i for i, b in enumerate(BEHAVIOURS)}
        self._scalars(E.LOOP_ACTION, step.action, t)
        self._scalars(E.LOOP_OBSERVATION, step.observation, t)
        self._scalars(E.LOOP_BEHAVIOURS, [index.get(step.robot_behaviour, -1), index.get(step.person_behaviour, -1)], t)
        self._text(E.LOOP_STEP_LOG, f"{step.phase} step {step.step}: X={step.robot_behaviour} Y={step.person_behaviour} "
                   f"A={step.action} O={step.observation} {step.origin} {step.test}".rstrip(), "INFO", t)
        self._state(E.STRIP_PERSON, step.person_behaviour, t)
        self._state(E.STRIP_ROBOT, step.robot_behaviour, t)
        self._state(E.STRIP_PAIR, f"{step.action} {step.observation}", t)
        self._text(E.CONTROLLER_STAGE, step.stage, "WARN" if step.stage != self._last_stage else "DEBUG", t)
        self._last_stage = step.stage
        self._scalars(E.CONTROLLER_EXPLORATION, step.exploration_probability, t)
        self._scalars(E.PREDICTED_OBSERVATION, step.predicted_observation, t)
        self._scalars(E.PREDICTION_ERROR, step.prediction_error, t)
        self._add_core_tests(step.core_test_predictions, t)
        self.global_step += 1
        self.maybe_flush()

    def _add_core_tests(self, predictions: dict[str, float], time_s: float) -> None:
        """All core-test predictions as one vector (one row per step, not one per test); the order is
        fixed by the first step (the initial core set), NaN where a test was dropped."""
        new = [test for test in predictions if test not in self._core_order]
        if new and not self.broken:
            self._core_order.extend(new)
            self.stream.log(E.CORE_TESTS, rr.SeriesLines(names=list(self._core_order)), static=True)
        values = [float(predictions.get(test, np.nan)) for test in self._core_order]  # (n_tests,)
        if values:
            self._scalars(E.CORE_TESTS, values, time_s)

    def log_transition(self, transition: Transition, time_s: float | None = None) -> None:
        self._time(transition.time_s if time_s is None else time_s)
        text = f"{transition.event}: {transition.from_state} -> {transition.to_state}"
        if transition.phase:
            text += f" [{transition.phase}]"
        if transition.detail:
            text += f" ({transition.detail})"
        self._log(E.PROTOCOL, rr.TextLog(text, level="INFO"))
        self._log(E.PROTOCOL_STATE, rr.StateChange(state=transition.to_state))
        self.flush()  # at once, as the database does: a snapshot cut after it holds it (sessions.snapshot)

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

    def log_note(self, note: Note) -> None:
        """A note on the session's timeline (the experimenter's, or a role change)."""
        self._time(note.time_s)
        self._log(E.NOTES, rr.TextLog(f"{note.kind} by {note.author}: {note.text}", level="INFO" if note.kind == "note" else "WARN"))
        self.flush()

    # -- durability
    def maybe_flush(self) -> bool:
        """Flush when the last flush is older than ``flush_interval_s``; True if it did."""
        if self._clock() - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def _send_pending(self) -> None:
        """Every waiting row as columns: one ``send_columns`` per entity (and per moving link of the arm)."""
        for path, pending in self._pending.items():
            if pending.kind == "jpeg":
                self.counts[path] -= pending.finish_encoding()
            if not len(pending):
                continue
            indexes = [rr.TimeColumn(E.TIMELINE_STEP, sequence=pending.steps),
                       rr.TimeColumn(E.TIMELINE_TIME, duration=pending.times),
                       rr.TimeColumn(E.TIMELINE_FRAME, sequence=pending.frames)]
            self.stream.send_columns(path, indexes=indexes, columns=pending.columns())
            self._pending[path] = PendingRows(pending.kind)
        if self.arm is not None and self._arm_q:
            steps, times, frames = (list(column) for column in zip(*self._arm_index))
            indexes = [rr.TimeColumn(E.TIMELINE_STEP, sequence=steps), rr.TimeColumn(E.TIMELINE_TIME, duration=times),
                       rr.TimeColumn(E.TIMELINE_FRAME, sequence=frames)]
            for path, columns in self.arm.pose_columns(np.stack(self._arm_q)).items():
                self.stream.send_columns(path, indexes=indexes, columns=columns)
                self.counts[path] += len(self._arm_q)
            self._arm_q, self._arm_index = [], []

    def flush(self) -> None:
        """Send the waiting rows and write everything to the file; :class:`RecordingFullError` (once)
        if the disk is full, :class:`RecordingError` for any other write failure (the recording is
        broken then, and rows that come later are dropped)."""
        self._last_flush = self._clock()
        if self.closed:
            return
        if self.broken:
            self._pending.clear()
            self._arm_q, self._arm_index = [], []
            return
        try:
            self._send_pending()
            self.stream.flush(timeout_sec=5.0)
        except Exception as error:  # the SDK's RuntimeError: its file writer stopped or is stuck
            self.broken = True
            if is_disk_full(error, self.path.parent, below_bytes=LOW_SPACE_FOR_RECORDING):
                raise RecordingFullError(disk_full_message(self.path.parent, f"{self.path.name} could not be written")) from None
            raise RecordingError(f"{self.path}: the recording could not be written ({error})") from None

    def close(self) -> None:
        """Flush and finish the file (writes its footer; a broken recording is left as it is).
        Nothing is logged after this.

        The SDK's disconnect runs on a helper thread with a timeout: with a file writer that died
        on a full disk it can wait for ever; the stream is then kept in ``STUCK_STREAMS``."""
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self.closed = True
            done = threading.Event()

            def finish() -> None:
                self.stream.disconnect()
                done.set()

            if self._encoder is not None:
                self._encoder.shutdown(wait=True, cancel_futures=True)
            threading.Thread(target=finish, name="recording-close", daemon=True).start()
            if not done.wait(DISCONNECT_TIMEOUT_S if not self.broken else 2.0):
                self.broken = True
                STUCK_STREAMS.append(self.stream)
                rr.unregister_shutdown()
