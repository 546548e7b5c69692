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

The session's parts, one concept each, take no lock of their own (the session calls them
under its lock): :mod:`sessions.session_files` (the OS lock, the disk reserve, the recording,
durability, closing; a full disk ends the phase cleanly, the session kept and marked aborted),
:mod:`sessions.session_camera` (frames outside the loop, camera lost / back) and
:mod:`sessions.store_writer` (the database's subscription). :mod:`sessions.headless` runs
phases and the protocol through the session's own operations.
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from collections.abc import Callable, Mapping

import numpy as np

from perception.calibration import Calibration
from robot.model import RobotModel
from sessions import headless
from sessions.clock import SessionClock
from sessions.disk_space import LOW_SPACE_BYTES, RESERVE_BYTES, RESERVE_NAME, SessionDiskFullError
from sessions.events import Alert, EventStream, Note, SurveySubmitted, note_text
from sessions.loop import InteractionLoop
from sessions.protocol import (
    COMPLETED, PAUSED, READY, RUNNING, SURVEY, Participant, PhaseSpec, ProtocolError, StudyProtocol, SurveyAnswers,
)
from sessions.records import FrameRecord
from sessions.rig import RobotHalted
from sessions.sensing import CameraLost
from sessions.session_camera import SessionCamera
from sessions.session_files import DURABILITY_INTERVAL_S, SessionFiles
from sessions.storage import Store
from sessions.views import PsrSnapshot, SessionStatus, psr_snapshot, session_status

__all__ = ["DURABILITY_INTERVAL_S", "RESERVE_NAME", "Session", "SessionDiskFullError", "new_session_id", "next_simulated", "open_participant"]


def new_session_id(participant_id: str) -> str:
    """``<participant>-<UTC yyyymmddThhmmss>-<4 hex>``: sortable, unique, safe as a file name."""
    return f"{participant_id}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{secrets.token_hex(2)}"


class Session:
    """StudyProtocol + InteractionLoop + Store + SessionRecording for one participant."""

    def __init__(self, store: Store, protocol: StudyProtocol, loop: InteractionLoop, session_id: str | None = None,
                 video_fps: float = 15.0, jpeg_quality: int = 75, extra_config: Mapping[str, object] | None = None,
                 low_space_bytes: int = LOW_SPACE_BYTES, reserve_bytes: int = RESERVE_BYTES, resuming: bool = False) -> None:
        """``resuming``: go on with the stored session ``session_id`` whose protocol was rebuilt
        from its transitions (sessions.resume); nothing before is written again."""
        self.store = store
        self.protocol = protocol
        self._loop = loop
        self.participant: Participant = protocol.participant
        self.session_id = session_id or new_session_id(self.participant.participant_id)
        self.events = EventStream()
        self._lock = threading.RLock()
        self._camera = SessionCamera(loop, self._camera_alert)
        self._suggested: SurveyAnswers | None = None
        self._notes = 0  # notes stamped so far (their next seq)
        self._files = SessionFiles(store, self.session_id, protocol, self.events, loop.clock, self._changed,
                                   low_space_bytes, reserve_bytes)  # the OS lock taken
        self.recording_path = self._files.recording_path
        try:
            if resuming:
                self._attach_resumed(video_fps, jpeg_quality)
            else:
                self._attach_new(video_fps, jpeg_quality, extra_config)
        except BaseException:
            self._files.release()
            raise
        self._changed()

    def _attach_new(self, video_fps: float, jpeg_quality: int, extra_config: Mapping[str, object] | None) -> None:
        self.recording = self._files.open_new(self._loop, video_fps, jpeg_quality, extra_config)
        for transition in self.protocol.transitions:  # anything that happened before the session
            self.events.publish(transition)

    def _attach_resumed(self, video_fps: float, jpeg_quality: int) -> None:
        """The rest of a stored session: its clock goes on from the last stored time, its steps
        from the stored count; the recording of the rest is merged into the session's at close."""
        self._notes = self._files.open_resumed(self._loop, video_fps, jpeg_quality)
        self.recording = self._files.recording
        person = self._loop.person
        if self.protocol.state == SURVEY and person is not None:
            self._suggested = person.survey()
        self._files.emit(self.protocol.note("resumed", self.now_s, detail=f"by process {os.getpid()}"))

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
    def disk_full(self) -> str | None:
        """Why a full disk ended the session (None while it did not)."""
        return self._files.disk_full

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

    def _changed(self) -> None:
        self._status = session_status(self.session_id, self.protocol, self._loop, self._camera.lost, self._suggested, self._notes)

    # -- the camera ---------------------------------------------------------------------------
    def camera_preview(self) -> FrameRecord | None:
        """One live frame through the pipeline (not recorded): what the camera sees before a phase
        runs. None without a camera or when no frame comes (then the camera counts as lost, with
        its alert, until a frame comes again)."""
        with self._lock:
            return self._camera.preview(self.now_s)

    def probe_camera(self) -> bool:
        """Camera health: does a frame arrive now? Publishes "camera back" when it returns."""
        with self._lock:
            return self._camera.probe()

    @property
    def camera_lost(self) -> bool:
        return self._camera.lost

    def capture_frames(self, n: int, gesture: str | None = None) -> list[np.ndarray]:
        """``n`` camera images (BGR) for a calibration; a simulated person shows ``gesture``.
        Empty without a camera; CameraLost when frames stop coming."""
        with self._lock:
            return self._camera.capture(n, gesture)

    def install_calibration(self, calibration: Calibration) -> None:
        """Classify the person with ``calibration`` from the next frame on (the calibration wizard)."""
        with self._lock:
            self._camera.install(calibration)

    def _camera_alert(self, lost: bool, message: str) -> None:
        self._files.emit(Alert("camera lost" if lost else "camera back", message, self.now_s))
        self._changed()

    # -- protocol commands (thread-safe) -----------------------------------------------------
    # Events go out through SessionFiles.emit / publish (a full disk met by any subscriber ends the
    # session); SessionFiles.finish stores the end and finishes the recording at once.
    def begin_calibration(self) -> None:
        with self._lock:
            self._files.publish(self.protocol.begin_calibration(self.now_s))

    def finish_calibration(self) -> None:
        with self._lock:
            self._files.publish(self.protocol.finish_calibration(self.now_s))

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
                self._camera.set_lost(True, "no frame from the camera: the phase was not started")
                raise CameraLost("the camera delivers no frames: the phase cannot start until it does")
            self._camera.set_lost(False, "frames arrive again")
            transition = self.protocol.start_phase(self.now_s)
            self._suggested = None
            self._loop.set_phase(phase.name)
            self._files.publish(transition)

    def pause(self) -> None:
        with self._lock:
            self._files.publish(self.protocol.pause(self.now_s))

    def resume(self) -> None:
        with self._lock:
            self._files.publish(self.protocol.resume(self.now_s))

    def stop_phase(self, reason: str = "stopped") -> None:
        """End the phase (``reason`` "elapsed" when its time is up) and open its survey."""
        with self._lock:
            if self.protocol.state in (RUNNING, PAUSED):  # stored before the state changes: whoever sees
                self._keep_final_learner(self.protocol.current_phase)  # the survey open finds it
            transition = self.protocol.stop_phase(self.now_s, reason=reason)
            person = self._loop.person
            if person is not None:  # asked once per phase: each answer draws its own noise
                self._suggested = person.survey()
            self._files.publish(transition)
            self.flush()

    def _keep_final_learner(self, spec: PhaseSpec | None) -> None:
        """Store Table II's inputs of the robot's own learner as the phase ends (IV-C: "the final
        representations learned by the robot"); a learner without a linear PSR keeps none."""
        if spec is not None and spec.name == self._loop.phase:
            self._files.keep_final_learner(spec.name, self._loop.controller)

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
            self._files.emit(SurveySubmitted(phase.name, validated, self.now_s))
            self._files.publish(transition)
            if self.protocol.state == COMPLETED:
                self._files.finish("completed")

    def abort(self, reason: str = "aborted by the experimenter") -> None:
        """End the session early; everything so far is kept and the session is marked aborted.
        After the protocol has ended this does nothing (a completed session stays completed)."""
        with self._lock:
            if self.protocol.is_terminal:
                return
            if self.protocol.state in (RUNNING, PAUSED):
                self._keep_final_learner(self.protocol.current_phase)
            self._files.publish(self.protocol.abort(self.now_s, reason=reason))
            self._files.finish("aborted")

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
        text = note_text(text, kind)
        with self._lock:
            if self._files.closed:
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
                    self._camera.set_lost(True, str(error))
                    raise
                except RobotHalted as error:
                    self._files.emit(Alert("robot stopped", str(error), self.now_s))
                    self._loop.emergency_stop()
                    self.abort(reason=f"emergency stop (robot driver: {error.reason})")
                    self._files.keep_durable()
                    return False
                except Exception as error:
                    self._files.emit(Alert("loop error", f"{type(error).__name__}: {error}", self.now_s))
                    raise
                ran = True
                self._camera.set_lost(False, "frames arrive again")
                self._files.emit(frame)
                if step is not None:
                    self._files.emit(step)
                phase = self.protocol.current_phase
                if step is not None and phase is not None and self.phase_elapsed_s >= phase.seconds - 1e-9:
                    self.stop_phase(reason="elapsed")
                self._changed()
            self._files.keep_durable()
            return ran

    def run_phase(self, speed: str = "max") -> None:
        """Start the next phase and tick until it ends (``speed`` "realtime" paces to the camera rate)."""
        headless.run_phase(self, speed)

    def run_protocol(self, speed: str = "max", answer: headless.SurveyAnswerer | None = None,
                     calibration: Callable[[], object] | None = None) -> str:
        """The whole protocol headless (sessions.headless.run_protocol): calibration, each phase, its
        survey (``answer(phase)`` or the simulated participant's own). Returns the final state."""
        return headless.run_protocol(self, speed, answer, calibration)

    # -- durability and the end ------------------------------------------------------------------
    def flush(self) -> None:
        """Buffered steps into the database and rows into the recording now."""
        with self._lock:
            self._files.flush()

    def suspend(self, reason: str) -> None:
        """Stop between phases, kept for ``shadowpsr session resume`` (e.g. no terminal is left to
        answer the survey): recorded, marked ``suspended``, then closed without an abort."""
        with self._lock:
            if self.protocol.state not in (SURVEY, READY):
                raise ProtocolError(f"a session can be suspended only between phases, not while {self.protocol.state}")
            self._files.publish(self.protocol.note("suspended", self.now_s, detail=reason))
            self.store.set_status(self.session_id, "suspended")
            self.close(suspended=True)

    def close(self, compact: bool = True, suspended: bool = False) -> None:
        """Finish the files, then release the session's OS lock; a session closed before its end
        is kept and marked aborted (``suspended``: kept as it is, to be resumed).

        ``compact`` rewrites the recording once with ``rerun rrd optimize`` (merges the small
        chunks of the periodic flushes; about 1 s of CPU per 2 minutes of session) when there is
        room for the copy; if that fails the recording is kept as written. The recording of a
        resumed session's rest is merged into the session's recording here."""
        with self._lock:
            if self._files.closed:
                return
            try:
                if not self.protocol.is_terminal and not suspended:
                    try:
                        self.abort(reason="closed before the end of the protocol")
                    except SessionDiskFullError:
                        pass
            except BaseException:
                self._files.release()
                raise
            self._files.close(compact)


def open_participant(store: Store, participant_id: str, consent: str = "full-video",
                     simulated: bool | None = None) -> Participant:
    """A participant by ID ("simulated" makes a new ``sim-NNN``); ordinals are kept across sessions.
    Allocated and stored in one transaction (two sessions started at once never share an ID
    or an ordinal). ``simulated`` None: an ID starting ``sim-`` is a simulated participant."""
    return store.allocate_participant(participant_id, consent, simulated)


def next_simulated(store: Store) -> tuple[str, int]:
    """The ``sim-NNN`` and ordinal a new simulated participant would get now (a suggestion)."""
    return store.next_simulated_id()
