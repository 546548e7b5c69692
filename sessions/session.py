"""A study session: the one typed boundary between a study and any user interface.

``Session`` is what ``shadowpsr session run`` and the console drive: the IV-B protocol
(:class:`~sessions.protocol.StudyProtocol`) around the interaction loop
(:class:`~sessions.loop.InteractionLoop`), stored (SQLite, :mod:`sessions.storage`) and
recorded (Rerun, :mod:`sessions.recording`). A screen calls its operations (calibrate,
start a phase, pause, survey, abort, emergency stop, install a calibration, preview the
camera, add a note) and reads its read models (:meth:`Session.status`, :meth:`Session.psr_snapshot`,
the robot model, the calibration); it never reaches into the loop.

Everything that happens is published once on :attr:`Session.events`
(:mod:`sessions.events`); the database and the recording are subscribers like any screen.
Time is the session's one clock (:class:`sessions.clock.SessionClock`, camera frames /
camera rate), so a headless run at ``speed="max"`` records the same times a live run would.
A phase ends by itself, on a step boundary, once its planned length has run (paused time
does not count).

Locks: every operation holds the session's lock (an ``RLock``), which guards the protocol,
the loop (camera, perception, learner, robot rig) and the recording; the store has its own
lock (sessions.storage), taken after this one, never before. ``emergency_stop`` stops the
robot before waiting for the lock. Across processes, the session's OS lock
(:mod:`sessions.liveness`) is held from before its row is written until :meth:`Session.close`
has finished the files: that is what tells recovery the session is alive.

A full disk ends the phase cleanly (:mod:`sessions.disk_space`): below ``low_space_bytes``
free the phase is ended and the session kept (marked aborted, the recording finished);
if a write fails outright, a reserve file is given back so the database can record the
end, and the message says how much space the rest would need.
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from perception.calibration import Calibration
from robot.model import RobotModel
from sessions.clock import Pacer, SessionClock, check_speed
from sessions.disk_space import LOW_SPACE_BYTES, RESERVE_BYTES, RESERVE_NAME, DiskWatch, SessionDiskFullError
from sessions.events import NOTE_KINDS, NOTE_MAX_CHARS, Alert, Event, EventStream, Note, SessionClosed, SurveySubmitted
from sessions.files import DiskFullError
from sessions.liveness import SessionLock
from sessions.loop import InteractionLoop
from sessions.protocol import (
    COMPLETED, PAUSED, READY, RUNNING, SURVEY, Participant, PhaseSpec, ProtocolError, StudyProtocol, SurveyAnswers,
    Transition,
)
from sessions.recording import RecordingError, SessionRecording
from sessions.rig import RobotHalted
from sessions.records import FrameRecord, StepRecord
from sessions.sensing import CameraLost
from sessions.storage import Store
from sessions.views import PsrSnapshot, SessionStatus, psr_snapshot

DURABILITY_INTERVAL_S = 0.25  # [s] buffered steps written and free space checked at least this often

__all__ = ["RESERVE_NAME", "Session", "SessionDiskFullError", "new_session_id", "next_simulated", "open_participant"]


def new_session_id(participant_id: str) -> str:
    """``<participant>-<UTC yyyymmddThhmmss>-<4 hex>``: sortable, unique, safe as a file name."""
    return f"{participant_id}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{secrets.token_hex(2)}"


class _StoreWriter:
    """The database's subscription: steps, transitions (and the phase marks they imply),
    surveys and the final status, written once each."""

    def __init__(self, store: Store, session_id: str) -> None:
        self.store = store
        self.session_id = session_id

    def __call__(self, event: Event) -> None:
        store, sid = self.store, self.session_id
        if isinstance(event, StepRecord):
            store.add_step(sid, event)
        elif isinstance(event, Transition):
            store.add_transition(sid, event)
            if event.event == "start_phase" and event.phase is not None:
                store.mark_phase(sid, event.phase, started_s=event.time_s)
            elif event.event == "stop_phase" and event.phase is not None:
                store.mark_phase(sid, event.phase, ended_s=event.time_s, end_reason=event.detail)
            elif event.event == "abort" and event.from_state in (RUNNING, PAUSED) and event.phase is not None:
                store.mark_phase(sid, event.phase, ended_s=event.time_s, end_reason="aborted")
        elif isinstance(event, SurveySubmitted):
            store.add_survey(sid, event.phase, event.answers)
        elif isinstance(event, Note):
            store.add_note(sid, event)
        elif isinstance(event, SessionClosed):
            store.set_status(sid, event.status)


class Session:
    """StudyProtocol + InteractionLoop + Store + SessionRecording for one participant."""

    def __init__(
        self,
        store: Store,
        protocol: StudyProtocol,
        loop: InteractionLoop,
        session_id: str | None = None,
        video_fps: float = 15.0,
        jpeg_quality: int = 75,
        extra_config: Mapping[str, object] | None = None,
        low_space_bytes: int = LOW_SPACE_BYTES,
        reserve_bytes: int = RESERVE_BYTES,
        resuming: bool = False,
    ) -> None:
        """``resuming``: go on with the stored session ``session_id`` whose protocol was rebuilt
        from its transitions (sessions.resume); nothing before is written again."""
        self.store = store
        self.protocol = protocol
        self._loop = loop
        self.participant: Participant = protocol.participant
        self.session_id = session_id or new_session_id(self.participant.participant_id)
        self.recording_path = store.data_dir / "recordings" / f"{self.session_id}.rrd"
        self.events = EventStream()
        self._lock = threading.RLock()
        self._last_durable = time.monotonic()
        self._camera_lost = False
        self._suggested: SurveyAnswers | None = None
        self._notes = 0  # notes stamped so far (their next seq)
        self._closed = False
        self._resumed_part: Path | None = None
        self.disk_full: str | None = None  # why a full disk ended the session
        self._os_lock = SessionLock(store.data_dir, self.session_id).acquire()  # SessionBusyError if held
        self._disk = DiskWatch(store.data_dir, self.session_id, low_space_bytes, reserve_bytes)
        try:
            self._disk.check_can_start()
            self._disk.make_reserve()
            if resuming:
                self._attach_resumed(video_fps, jpeg_quality)
            else:
                self._attach_new(video_fps, jpeg_quality, extra_config)
        except BaseException:
            self._disk.release_reserve()
            self._os_lock.release()
            raise
        self._status = self._make_status()

    def _attach_new(self, video_fps: float, jpeg_quality: int, extra_config: Mapping[str, object] | None) -> None:
        store, protocol, loop = self.store, self.protocol, self._loop
        config = {
            "participant": self.participant.participant_id, "consent": self.participant.consent,
            "ordinal": self.participant.ordinal, "simulated": self.participant.simulated,
            "phases": [{"name": p.name, "intent": p.intent, "seconds": p.seconds} for p in protocol.phase_order],
            "counterbalance": protocol.config.counterbalance, "phase_order_rule": protocol.config.order, "video_fps": video_fps, "jpeg_quality": jpeg_quality,
            "pid": os.getpid(), "frame_rate_hz": loop.config.frame_rate_hz, "step_rate_hz": loop.config.step_rate_hz,
            **(extra_config or {}),
        }
        self.recording = SessionRecording(self.recording_path, self.session_id, self.participant.consent,
                                          video_fps=video_fps, jpeg_quality=jpeg_quality)
        store.create_session(self.session_id, self.participant, config, str(self.recording_path))
        for ordinal, phase in enumerate(protocol.phase_order):
            store.add_phase(self.session_id, phase.name, ordinal, phase.intent, phase.seconds)
        self._log_model()
        self._subscribe_storage()
        for transition in protocol.transitions:  # anything that happened before the session
            self.events.publish(transition)

    def _attach_resumed(self, video_fps: float, jpeg_quality: int) -> None:
        """The rest of a stored session: its clock goes on from the last stored time, its steps
        from the stored count; the recording of the rest is merged into the session's at close."""
        from sessions.recovery import remove_leftovers

        store = self.store
        remove_leftovers(self.recording_path.parent, self.session_id)
        last = max([store.last_step_time(self.session_id) or 0.0] + [t["time_s"] for t in store.transitions(self.session_id)])
        self._loop.clock.resume_at(last)
        self._resumed_part = self.recording_path.with_name(f".{self.session_id}.resumed.rrd")
        self.recording = SessionRecording(self._resumed_part, self.session_id, self.participant.consent,
                                          video_fps=video_fps, jpeg_quality=jpeg_quality)
        self.recording.global_step = store.step_count(self.session_id)
        self._notes = len(store.notes(self.session_id))
        store.reopen_session(self.session_id)
        self._log_model()
        self._subscribe_storage()
        person = self._loop.person
        if self.protocol.state == SURVEY and person is not None:
            self._suggested = person.survey()
        self._emit(self.protocol.note("resumed", self.now_s, detail=f"by process {os.getpid()}"))

    def _log_model(self) -> None:
        model = self._loop.robot_model
        if model is not None:
            self.recording.log_robot(model)

    def _subscribe_storage(self) -> None:
        self.events.subscribe(_StoreWriter(self.store, self.session_id))
        self.events.subscribe(self.recording.on_event)

    # -- read models ------------------------------------------------------------------------
    @property
    def clock(self) -> SessionClock:
        """The session's one clock."""
        return self._loop.clock

    @property
    def now_s(self) -> float:
        """[s] the session clock."""
        return self._loop.clock.now_s

    @property
    def state(self) -> str:
        return self.protocol.state

    @property
    def phase_elapsed_s(self) -> float:
        return self._loop.clock.phase_elapsed_s

    @property
    def frame_rate_hz(self) -> float:
        return self._loop.config.frame_rate_hz

    @property
    def robot_model(self) -> RobotModel | None:
        """The arm's kinematic model (None for a behaviour-level rig). Read-only; its
        Pinocchio data is guarded by the model's own lock (robot.model)."""
        return self._loop.robot_model

    @property
    def robot_stopped(self) -> bool:
        """The emergency stop halted the robot (the loop refuses further frames)."""
        return self._loop.stopped

    @property
    def has_camera(self) -> bool:
        return self._loop.pixel_sensor is not None

    @property
    def calibration(self) -> Calibration | None:
        """The person's gesture calibration in use (None without a camera)."""
        with self._lock:
            return self._loop.calibration

    def allowed_events(self) -> tuple[str, ...]:
        """The protocol events valid now (what a screen may offer)."""
        with self._lock:
            return self.protocol.allowed_events()

    def status(self) -> SessionStatus:
        """The latest status snapshot; safe from any thread without waiting."""
        return self._status

    def psr_snapshot(self) -> PsrSnapshot:
        """The current phase's PSR: stage, alpha, core-test predictions, Table II."""
        with self._lock:
            return psr_snapshot(self._loop.controller)

    def _make_status(self) -> SessionStatus:
        phase = self.protocol.current_phase
        between_phases = self.protocol.state not in (RUNNING, PAUSED, SURVEY)  # no phase clock to show
        last = self.protocol.transitions[-1] if self.protocol.transitions else None
        return SessionStatus(
            session_id=self.session_id, participant_id=self.participant.participant_id,
            simulated=self._loop.simulated_participant, state=self.protocol.state,
            allowed_events=self.protocol.allowed_events(),
            phase_order=tuple(p.name for p in self.protocol.phase_order),
            current_phase=None if phase is None else phase.name,
            phase_length_s=None if phase is None else float(phase.seconds),
            phase_elapsed_s=0.0 if between_phases else self.phase_elapsed_s, now_s=self.now_s,
            steps_in_phase=0 if between_phases else self._loop.step_index,
            camera_lost=self._camera_lost, suggested_answers=self._suggested if self.state == SURVEY else None,
            end_detail=last.detail if last is not None and self.protocol.is_terminal else "",
            notes=self._notes,
        )

    def _changed(self) -> None:
        self._status = self._make_status()

    # -- the camera ---------------------------------------------------------------------------
    def camera_preview(self) -> FrameRecord | None:
        """One live frame through the pipeline (not recorded): what the camera sees before a phase
        runs. None without a camera or when no frame comes (then the camera counts as lost, with
        its alert, until a frame comes again)."""
        with self._lock:
            pixels = self._loop.pixel_sensor
            if pixels is None:
                return None
            try:
                packet = pixels.read()
            except CameraLost as error:
                if not self._camera_lost:
                    self._set_camera_lost(True, str(error))
                return None
            if self._camera_lost:
                self._set_camera_lost(False, "frames arrive again")
            model = self._loop.robot_model
            rest = np.zeros(0) if model is None else np.asarray(model.rest, dtype=float)
            return FrameRecord(frame_index=-1, time_s=self.now_s, step=0, image=packet.image,
                               perception=pixels.classify(packet.image), truth_label=packet.truth,
                               robot_q_commanded=rest, robot_q_measured=rest)

    def probe_camera(self) -> bool:
        """Camera health: does a frame arrive now? Publishes "camera back" when it returns."""
        with self._lock:
            healthy = self._loop.sensor.probe()
            if healthy and self._camera_lost:
                self._set_camera_lost(False, "frames arrive again")
            return healthy

    @property
    def camera_lost(self) -> bool:
        return self._camera_lost

    def capture_frames(self, n: int, gesture: str | None = None) -> list[np.ndarray]:
        """``n`` camera images (BGR) for a calibration; a simulated person shows ``gesture``.
        Empty without a camera; CameraLost when frames stop coming."""
        with self._lock:
            pixels = self._loop.pixel_sensor
            if pixels is None:
                return []
            return [pixels.read(gesture).image for _ in range(n)]

    def install_calibration(self, calibration: Calibration) -> None:
        """Classify the person with ``calibration`` from the next frame on (the calibration wizard)."""
        with self._lock:
            pixels = self._loop.pixel_sensor
            if pixels is None:
                raise ProtocolError("this session has no camera: there is no calibration to install")
            pixels.install_calibration(calibration)

    def _set_camera_lost(self, lost: bool, message: str) -> None:
        self._camera_lost = lost
        self._emit(Alert("camera lost" if lost else "camera back", message, self.now_s))
        self._changed()

    # -- protocol commands (thread-safe) -----------------------------------------------------
    def _publish(self, transition: Transition) -> None:
        self._emit(transition)
        self._changed()

    def begin_calibration(self) -> None:
        with self._lock:
            self._publish(self.protocol.begin_calibration(self.now_s))

    def finish_calibration(self) -> None:
        with self._lock:
            self._publish(self.protocol.finish_calibration(self.now_s))

    def calibrate(self, procedure: Callable[[], object] | None = None) -> None:
        """Calibration as a protocol stage; ``procedure`` (e.g. the perception calibration) runs inside."""
        with self._lock:
            self.begin_calibration()
            if procedure is not None:
                procedure()
            self.finish_calibration()

    def start_phase(self) -> None:
        """Start the next phase; :class:`~sessions.sensing.CameraLost` (and nothing started) when the
        camera delivers no frame now: a phase without frames would run no steps."""
        with self._lock:
            phase = self.protocol.phase_order[self.protocol.phase_index]
            if "start_phase" in self.protocol.allowed_events() and not self._loop.sensor.probe():
                if not self._camera_lost:
                    self._set_camera_lost(True, "no frame from the camera: the phase was not started")
                raise CameraLost("the camera delivers no frames: the phase cannot start until it does")
            if self._camera_lost:
                self._set_camera_lost(False, "frames arrive again")
            transition = self.protocol.start_phase(self.now_s)
            self._suggested = None
            self._loop.set_phase(phase.name)
            self._publish(transition)

    def pause(self) -> None:
        with self._lock:
            self._publish(self.protocol.pause(self.now_s))

    def resume(self) -> None:
        with self._lock:
            self._publish(self.protocol.resume(self.now_s))

    def stop_phase(self, reason: str = "stopped") -> None:
        """End the phase (``reason`` "elapsed" when its time is up) and open its survey."""
        with self._lock:
            if self.protocol.state in (RUNNING, PAUSED):  # stored before the state changes: whoever sees
                self._keep_final_learner(self.protocol.current_phase)  # the survey open finds it
            transition = self.protocol.stop_phase(self.now_s, reason=reason)
            person = self._loop.person
            if person is not None:  # asked once per phase: each answer draws its own noise
                self._suggested = person.survey()
            self._publish(transition)
            self.flush()

    def _keep_final_learner(self, spec: PhaseSpec | None) -> None:
        """Store Table II's inputs of the robot's own learner as the phase ends (IV-C: "the final
        representations learned by the robot"); a learner without a linear PSR keeps none."""
        from psr.exceptions import PSRError
        from psr.table2 import table2_inputs

        controller = self._loop.controller
        phase = None if spec is None else spec.name
        if phase is None or phase != self._loop.phase:
            return
        try:
            inputs = table2_inputs(controller.learner, controller.history_)
        except PSRError:
            return
        try:
            self.store.set_final_learner(self.session_id, phase, inputs.to_dict())
        except DiskFullError as error:
            if self.disk_full is None:
                self._end_for_disk(error)

    def simulated_answers(self) -> SurveyAnswers | None:
        """The simulated participant's own answers for the phase just run (None for a person)."""
        with self._lock:
            return self._suggested

    def submit_survey(self, answers: SurveyAnswers | Mapping[str, object]) -> None:
        """Validate and keep the answers of the phase just ended (out-of-range -> ProtocolError)."""
        with self._lock:
            validated = answers if isinstance(answers, SurveyAnswers) else SurveyAnswers.from_mapping(answers)
            phase = self.protocol.current_phase
            transition = self.protocol.submit_survey(validated, self.now_s)  # raises the clear ProtocolError
            assert phase is not None  # a survey is always of a phase
            self._emit(SurveySubmitted(phase.name, validated, self.now_s))
            self._publish(transition)
            if self.protocol.state == COMPLETED:
                self._finish("completed")

    def abort(self, reason: str = "aborted by the experimenter") -> None:
        """End the session early; everything so far is kept and the session is marked aborted.
        After the protocol has ended this does nothing (a completed session stays completed)."""
        with self._lock:
            if self.protocol.is_terminal:
                return
            if self.protocol.state in (RUNNING, PAUSED):
                self._keep_final_learner(self.protocol.current_phase)
            self._publish(self.protocol.abort(self.now_s, reason=reason))
            self._finish("aborted")

    def emergency_stop(self, by: str = "") -> None:
        """Stop the robot at once (before taking the lock: the loop may be mid-tick), then
        abort the session (kept, marked aborted; ``by`` says who pressed it)."""
        self._loop.emergency_stop()
        self.abort(reason="emergency stop" + (f" ({by})" if by else ""))

    def add_note(self, text: str, author: str = "experimenter", kind: str = "note") -> Note:
        """Stamp ``text`` on the session's timeline now (stored, recorded, flushed at once).

        Allowed until the session is closed, also after it ended (a note on why the emergency stop
        was pressed): such a note is stored, but the recording was finished at the end (``replay``
        shows it from the database). Empty or over-long text -> ProtocolError."""
        if kind not in NOTE_KINDS:
            raise ProtocolError(f"note kind {kind!r} unknown; use one of {', '.join(NOTE_KINDS)}")
        text = text.strip() if isinstance(text, str) else ""
        if not text:
            raise ProtocolError("a note needs some text")
        if len(text) > NOTE_MAX_CHARS:
            raise ProtocolError(f"a note has at most {NOTE_MAX_CHARS} characters, this one {len(text)}")
        with self._lock:
            if self._closed:
                raise ProtocolError(f"session {self.session_id} is closed: notes go to the next session")
            note = Note(self._notes, kind, author, text, self.now_s, time.time())
            self._notes += 1
            self.events.publish(note)
            self.flush()
            self._changed()
            return note

    # -- running -------------------------------------------------------------------------------
    def tick(self) -> bool:
        """One camera frame of the loop while a phase runs; True if a frame ran.

        A lost camera publishes an alert and raises :class:`~sessions.sensing.CameraLost`; the robot
        driver stopping the arm (:class:`~sessions.rig.RobotHalted`) publishes a "robot stopped"
        alert and is the session's emergency stop (aborted, kept; returns False); any other
        failure inside the loop publishes a "loop error" alert and propagates."""
        with self._lock:
            ran = False
            if self.protocol.state == RUNNING and not self._loop.stopped:  # stopped: the abort is on its way
                try:
                    frame, step = self._loop.tick()
                except CameraLost as error:
                    if not self._camera_lost:
                        self._set_camera_lost(True, str(error))
                    raise
                except RobotHalted as error:
                    self._emit(Alert("robot stopped", str(error), self.now_s))
                    self._loop.emergency_stop()
                    self.abort(reason=f"emergency stop (robot driver: {error.reason})")
                    self._keep_durable()
                    return False
                except Exception as error:
                    self._emit(Alert("loop error", f"{type(error).__name__}: {error}", self.now_s))
                    raise
                ran = True
                if self._camera_lost:
                    self._set_camera_lost(False, "frames arrive again")
                self._emit(frame)
                if step is not None:
                    self._emit(step)
                phase = self.protocol.current_phase
                if step is not None and phase is not None and self.phase_elapsed_s >= phase.seconds - 1e-9:
                    self.stop_phase(reason="elapsed")
                self._changed()
            self._keep_durable()
            return ran

    def _keep_durable(self) -> None:
        """Every DURABILITY_INTERVAL_S: buffered steps into the database; while a phase runs, a
        disk below its low-water mark ends it cleanly (see the module docstring)."""
        now = time.monotonic()
        if now - self._last_durable < DURABILITY_INTERVAL_S:
            return
        self._last_durable = now
        try:
            self.store.maybe_commit()
        except DiskFullError as error:
            self._end_for_disk(error)
        if self.protocol.state in (RUNNING, PAUSED) and self._disk.low():
            self._end_for_disk(None)

    def _emit(self, event: Event) -> None:
        """Publish; a full disk met by any subscriber ends the session (SessionDiskFullError)."""
        try:
            self.events.publish(event)
        except DiskFullError as error:
            if self.disk_full is not None:
                raise
            self._end_for_disk(error)

    def _seconds_left(self) -> float:
        """[s] planned phase time not run yet."""
        order, index, state = self.protocol.phase_order, self.protocol.phase_index, self.protocol.state
        if self.protocol.is_terminal:
            return 0.0
        left = sum(phase.seconds for phase in order[index + 1:])
        if state in (RUNNING, PAUSED):
            left += max(0.0, order[index].seconds - self.phase_elapsed_s)
        elif state != SURVEY:
            left += order[index].seconds
        return left

    def _end_for_disk(self, error: DiskFullError | None) -> None:
        """End the session for a full disk (``error`` None: below the low-water mark, nothing
        failed yet): the reserve is given back, the end recorded, then SessionDiskFullError."""
        del error  # what failed is in the recording's and the store's state
        self._disk.release_reserve()  # first: the room to record the end
        phase = self.protocol.current_phase
        where = f"phase {phase.name} ended at {self.now_s:.1f} s" if phase is not None else f"ended at {self.now_s:.1f} s"
        what = f"{where}, the session kept and marked aborted"
        if self.recording.broken:
            what += "; its recording is repaired by the next command once there is room"
        self.disk_full = self._disk.message(what, self.recording.path, self.now_s, self._seconds_left())
        try:
            self.events.publish(Alert("disk full", self.disk_full, self.now_s))
        except DiskFullError:
            pass
        if not self.protocol.is_terminal:
            try:
                self._publish(self.protocol.abort(self.now_s, reason="disk full"))
                self._finish("aborted")
            except DiskFullError:
                pass  # not even the reserve was enough: the next command's recovery marks it
        try:
            if self.recording.broken:
                self.store.mark_recording(self.session_id, needs_repair=True)
            self.store.commit()
        except DiskFullError:
            pass
        self._changed()
        raise SessionDiskFullError(self.disk_full)

    def run_phase(self, speed: str = "max") -> None:
        """Start the next phase and tick until it ends (``speed`` "realtime" paces to the camera rate)."""
        if speed not in ("max", "realtime"):
            raise ProtocolError(f"speed must be 'max' or 'realtime', got {speed!r}")
        check_speed(speed)
        self.start_phase()
        pacer = Pacer(self.clock.frame_period_s) if speed == "realtime" else None
        while self.protocol.state == RUNNING:
            self.tick()
            if pacer is not None:
                pacer.wait()

    def run_protocol(self, speed: str = "max", answer: Callable[[str], SurveyAnswers | Mapping[str, object]] | None = None,
                     calibration: Callable[[], object] | None = None) -> str:
        """The whole protocol headless: calibration, each phase, its survey (``answer(phase)`` or the
        simulated participant's own). Returns the final state. A resumed session goes on from
        where it stopped (a survey first, if that is where)."""
        if self.protocol.state == "created":
            self.calibrate(calibration)
        while not self.protocol.is_terminal:
            if self.protocol.state != SURVEY:
                self.run_phase(speed)
            if self.protocol.is_terminal:
                break
            phase = self.protocol.current_phase
            assert phase is not None
            answers = answer(phase.name) if answer is not None else self.simulated_answers()
            if answers is None:
                raise ProtocolError(f"phase {phase.name}: no survey answers (a real participant must answer)")
            self.submit_survey(answers)
        return self.protocol.state

    # -- durability and the end ------------------------------------------------------------------
    def flush(self) -> None:
        with self._lock:
            try:
                self.store.commit()
                self.recording.flush()
            except DiskFullError as error:
                if self.disk_full is None:
                    self._end_for_disk(error)

    def _finish(self, status: str) -> None:
        """The end: stored, and the recording finished at once (a complete file from now on, even if
        the process is killed before :meth:`close`); later notes go to the database only."""
        self.events.publish(SessionClosed(status, self.now_s))
        self.flush()
        try:
            self.recording.close()
        except DiskFullError as error:
            if self.disk_full is None:
                self._end_for_disk(error)
        except RecordingError:
            pass  # broken: kept as flushed, marked at close, repaired by the next command's recovery
        self._changed()

    def suspend(self, reason: str) -> None:
        """Stop between phases, kept for ``shadowpsr session resume`` (e.g. no terminal is left to
        answer the survey): recorded, marked ``suspended``, then closed without an abort."""
        with self._lock:
            if self.protocol.state not in (SURVEY, READY):
                raise ProtocolError(f"a session can be suspended only between phases, not while {self.protocol.state}")
            self._publish(self.protocol.note("suspended", self.now_s, detail=reason))
            self.store.set_status(self.session_id, "suspended")
            self.close(suspended=True)

    def close(self, compact: bool = True, suspended: bool = False) -> None:
        """Finish the files, then release the session's OS lock; a session closed before its end
        is kept and marked aborted (``suspended``: kept as it is, to be resumed).

        ``compact`` rewrites the recording once with ``rerun rrd optimize`` (merges the small
        chunks of the periodic flushes; about 1 s of CPU per 2 minutes of session) when there is
        room for the copy; if that fails the recording is kept as written. The recording of a
        resumed session's rest is merged into the session's recording here."""
        from sessions.recovery import RecoveryError, merge_resumed, optimize_recording

        with self._lock:
            if self._closed:
                return
            try:
                if not self.protocol.is_terminal and not suspended:
                    try:
                        self.abort(reason="closed before the end of the protocol")
                    except SessionDiskFullError:
                        pass
                try:
                    self.store.commit()
                except DiskFullError:
                    pass  # the lock is released below: the next command's recovery marks the session
                try:
                    self.recording.close()
                except (DiskFullError, RecordingError):
                    pass  # broken: kept as flushed, marked below, repaired by the next command's recovery
                if self.recording.broken:
                    try:
                        self.store.mark_recording(self.session_id, needs_repair=True)
                    except DiskFullError:
                        pass
                    return
                try:
                    if self._resumed_part is not None:
                        merge_resumed(self.recording_path)
                    elif compact:
                        optimize_recording(self.recording_path)
                except DiskFullError:
                    if self._resumed_part is not None:
                        self.store.mark_recording(self.session_id, needs_repair=True)
                except RecoveryError:
                    pass  # the uncompacted recording is complete and valid
            finally:
                self._closed = True
                self._disk.release_reserve()
                self._os_lock.release()


def open_participant(store: Store, participant_id: str, consent: str = "full-video",
                     simulated: bool | None = None) -> Participant:
    """A participant by ID ("simulated" makes a new ``sim-NNN``); ordinals are kept across sessions.
    Allocated and stored in one transaction (two sessions started at once never share an ID
    or an ordinal). ``simulated`` None: an ID starting ``sim-`` is a simulated participant."""
    return store.allocate_participant(participant_id, consent, simulated)


def next_simulated(store: Store) -> tuple[str, int]:
    """The ``sim-NNN`` and ordinal a new simulated participant would get now (a suggestion)."""
    return store.next_simulated_id()
