"""A study session: the IV-B protocol driving the interaction loop, stored and recorded.

``Session`` is what ``shadowpsr session run`` and the console drive. Every camera frame and
step of the loop goes to the recording (Rerun) and every step to the database (SQLite);
every protocol transition and survey to both. The session clock is the loop's clock
(``FrameRecord.time_s``), so a headless run at ``speed="max"`` records the same times a
live run would. A phase ends by itself, on a step boundary, once its planned length of
loop time has run (paused time does not count).
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sessions.protocol import (
    COMPLETED, RUNNING, SIMULATED_PREFIX, Participant, Protocol, ProtocolError,
    SurveyAnswers, Transition,
)
from sessions.recording import SessionRecording
from sessions.records import FrameRecord, StepRecord
from sessions.storage import Store

Listener = Callable[[str, Any], None]
"""``listener(kind, payload)``: kind "frame" (FrameRecord), "step" (StepRecord), "transition"
(Transition), "survey" ((phase, SurveyAnswers)), "closed" (final status)."""

HEARTBEAT_INTERVAL_S = 0.5


def new_session_id(participant_id: str) -> str:
    """``<participant>-<UTC yyyymmddThhmmss>-<4 hex>``: sortable, unique, safe as a file name."""
    return f"{participant_id}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{secrets.token_hex(2)}"


def robot_description(robot_model: Any) -> tuple[list[str], str | None, str]:
    """Joint names, URDF text and a name of a robot.RobotModel (or anything alike)."""
    if robot_model is None:
        return [], None, ""
    names = getattr(robot_model, "joint_names", None)
    if names is None:
        model = getattr(robot_model, "model", None)
        names = list(getattr(model, "names", []))[1:] if model is not None else []
    return list(names), getattr(robot_model, "urdf_xml", None), str(getattr(robot_model, "name", ""))


def find_robot_model(loop: Any) -> Any:
    """The robot.RobotModel behind a loop, where its rig exposes one (None for a behaviour rig)."""
    components = getattr(loop, "components", None)
    if isinstance(components, dict) and hasattr(components.get("robot_model"), "urdf_xml"):
        return components["robot_model"]
    for path in ("robot_model", "rig.model", "rig.player.model", "rig.driver.model"):
        value: Any = loop
        for part in path.split("."):
            value = getattr(value, part, None)
        if value is not None and hasattr(value, "urdf_xml"):
            return value
    return None


def answers_from(value: Any, simulated: bool = False) -> SurveyAnswers:
    """Validated answers from SurveyAnswers, a participant's own answers object, or a dict."""
    if isinstance(value, SurveyAnswers):
        return value
    if isinstance(value, dict):
        return SurveyAnswers(q1=value.get("q1"), q2=value.get("q2"), q3=value.get("q3", ""),
                             simulated=bool(value.get("simulated", simulated)))
    return SurveyAnswers(q1=value.q1, q2=value.q2, q3=value.q3, simulated=bool(getattr(value, "simulated", simulated)))


class Session:
    """Protocol + InteractionLoop + Store + SessionRecording for one participant."""

    def __init__(
        self,
        store: Store,
        protocol: Protocol,
        loop: Any,
        session_id: str | None = None,
        robot_model: Any = None,
        video_fps: float = 15.0,
        jpeg_quality: int = 75,
        extra_config: dict[str, Any] | None = None,
    ) -> None:
        self.store = store
        self.protocol = protocol
        self.loop = loop
        self.participant: Participant = protocol.participant
        self.session_id = session_id or new_session_id(self.participant.participant_id)
        self.recording_path = store.data_dir / "recordings" / f"{self.session_id}.rrd"
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self.now_s = 0.0  # [s] session clock: time of the last frame seen
        self._phase_elapsed_s = 0.0  # [s] loop time run in the current phase
        self._last_frame_time: float | None = None
        self._last_dt = 0.0
        self._last_heartbeat = 0.0
        rate = getattr(getattr(loop, "config", None), "frame_rate_hz", None)
        self._frame_period_s: float | None = 1.0 / float(rate) if rate else None  # [s]
        config = {
            "participant": self.participant.participant_id, "consent": self.participant.consent,
            "ordinal": self.participant.ordinal, "simulated": self.participant.simulated,
            "phases": [{"name": p.name, "intent": p.intent, "seconds": p.seconds} for p in protocol.phase_order],
            "counterbalance": protocol.config.counterbalance, "video_fps": video_fps, "pid": os.getpid(),
            "frame_rate_hz": getattr(getattr(loop, "config", None), "frame_rate_hz", None),
            "step_rate_hz": getattr(getattr(loop, "config", None), "step_rate_hz", None),
            **(extra_config or {}),
        }
        self.recording = SessionRecording(self.recording_path, self.session_id, self.participant.consent,
                                          video_fps=video_fps, jpeg_quality=jpeg_quality)
        store.create_session(self.session_id, self.participant, config, str(self.recording_path))
        for ordinal, phase in enumerate(protocol.phase_order):
            store.add_phase(self.session_id, phase.name, ordinal, phase.intent, phase.seconds)
        names, urdf, name = robot_description(robot_model if robot_model is not None else find_robot_model(loop))
        if names or urdf:
            self.recording.log_model(names, urdf, name)
        protocol.set_clock(lambda: self.now_s)  # transitions carry the loop's session time
        protocol.add_listener(self._on_transition)
        for transition in protocol.transitions:  # anything that happened before the session
            self._on_transition(transition)

    # -- observers
    def add_listener(self, listener: Listener) -> None:
        """Call ``listener(kind, payload)`` for every frame, step, transition, survey and on close."""
        self._listeners.append(listener)

    def _emit(self, kind: str, payload: Any) -> None:
        for listener in list(self._listeners):
            listener(kind, payload)

    def _on_transition(self, transition: Transition) -> None:
        self.store.add_transition(self.session_id, transition)
        self.recording.log_transition(transition, self.now_s)
        self._emit("transition", transition)

    # -- state
    @property
    def state(self) -> str:
        return self.protocol.state

    @property
    def phase_elapsed_s(self) -> float:
        return self._phase_elapsed_s

    @property
    def phase_remaining_s(self) -> float | None:
        phase = self.protocol.current_phase
        return None if phase is None else max(0.0, phase.seconds - self._phase_elapsed_s)

    # -- protocol commands (thread-safe; the console calls them from its callbacks)
    def calibrate(self, procedure: Callable[[], Any] | None = None) -> None:
        """Calibration as a protocol stage; ``procedure`` (e.g. the perception calibration) runs inside."""
        with self._lock:
            self.protocol.begin_calibration()
            if procedure is not None:
                procedure()
            self.protocol.finish_calibration()

    def start_phase(self) -> None:
        with self._lock:
            phase = self.protocol.phase_order[self.protocol.phase_index]
            self.protocol.start_phase()
            self._phase_elapsed_s = 0.0
            self._last_frame_time = None
            if hasattr(self.loop, "set_phase"):
                self.loop.set_phase(phase.name)
            self.store.mark_phase(self.session_id, phase.name, started_s=self.now_s)

    def pause(self) -> None:
        with self._lock:
            self.protocol.pause()
            self._last_frame_time = None  # paused time does not count

    def resume(self) -> None:
        with self._lock:
            self.protocol.resume()

    def stop_phase(self, reason: str = "stopped") -> None:
        with self._lock:
            phase = self.protocol.current_phase
            self.protocol.stop_phase(reason=reason)
            self.store.mark_phase(self.session_id, phase.name, ended_s=self.now_s, end_reason=reason)
            self.flush()

    def simulated_answers(self) -> SurveyAnswers | None:
        """The simulated participant's own answers for the phase just run (None for a person)."""
        participant = getattr(self.loop, "participant", None)
        if participant is None or not getattr(participant, "simulated", False) or not hasattr(participant, "survey"):
            return None
        return answers_from(participant.survey(), simulated=True)

    def submit_survey(self, answers: SurveyAnswers | dict[str, Any] | Any) -> None:
        """Validate and keep the answers of the phase just ended (out-of-range -> ProtocolError)."""
        with self._lock:
            validated = answers_from(answers)
            phase = self.protocol.current_phase
            if phase is None or self.protocol.state != "survey":
                self.protocol.submit_survey(validated)  # raises the clear ProtocolError
            self.store.add_survey(self.session_id, phase.name, validated)
            self.recording.log_survey(phase.name, validated, self.now_s)
            self.protocol.submit_survey(validated)
            self._emit("survey", (phase.name, validated))
            if self.protocol.state == COMPLETED:
                self._finish("completed")

    def abort(self, reason: str = "aborted by the experimenter") -> None:
        """End the session early; everything so far is kept and the session is marked aborted.
        After the protocol has ended this does nothing (a completed session stays completed)."""
        with self._lock:
            if self.protocol.is_terminal:
                return
            phase = self.protocol.current_phase
            if self.protocol.state in (RUNNING, "paused") and phase is not None:
                self.store.mark_phase(self.session_id, phase.name, ended_s=self.now_s, end_reason="aborted")
            self.protocol.abort(reason=reason)
            self._finish("aborted")

    def emergency_stop(self) -> None:
        """Stop the robot at once, then abort the session (kept, marked aborted)."""
        if hasattr(self.loop, "emergency_stop"):
            self.loop.emergency_stop()
        self.abort(reason="emergency stop")

    # -- running
    def tick(self) -> tuple[FrameRecord, StepRecord | None] | None:
        """One camera frame of the loop while a phase runs (None otherwise; keeps the heartbeat)."""
        with self._lock:
            result = None
            if self.protocol.state == RUNNING:
                frame, step = self.loop.tick()
                self._record(frame, step)
                result = (frame, step)
                phase = self.protocol.current_phase
                if step is not None and phase is not None and self._phase_elapsed_s >= phase.seconds - 1e-9:
                    self.stop_phase(reason="elapsed")
            self._heartbeat()
            return result

    def _record(self, frame: FrameRecord, step: StepRecord | None) -> None:
        # each frame counts one camera period of phase time; paused time never reaches here
        if self._frame_period_s is not None:
            dt = self._frame_period_s
        elif self._last_frame_time is None:
            dt = self._last_dt
        else:
            dt = frame.time_s - self._last_frame_time
        self._last_dt = max(dt, 0.0)
        self._phase_elapsed_s += self._last_dt
        self._last_frame_time = frame.time_s
        self.now_s = frame.time_s
        self.recording.log_frame(frame)
        self._emit("frame", frame)
        if step is not None:
            self.store.add_step(self.session_id, step)
            self.recording.log_step(step)
            self._emit("step", step)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat >= HEARTBEAT_INTERVAL_S:
            self._last_heartbeat = now
            self.store.heartbeat(self.session_id)
            self.store.commit()

    def run_phase(self, speed: str = "max") -> None:
        """Start the next phase and tick until it ends (``speed`` "realtime" paces to the loop clock)."""
        if speed not in ("max", "realtime"):
            raise ProtocolError(f"speed must be 'max' or 'realtime', got {speed!r}")
        self.start_phase()
        wall_start, loop_start = time.monotonic(), self.now_s
        while self.protocol.state == RUNNING:
            self.tick()
            if speed == "realtime":
                ahead = (self.now_s - loop_start) - (time.monotonic() - wall_start)
                if ahead > 0:
                    time.sleep(ahead)

    def run_protocol(self, speed: str = "max", answer: Callable[[str], Any] | None = None,
                     calibration: Callable[[], Any] | None = None) -> str:
        """The whole protocol headless: calibration, each phase, its survey (``answer(phase)`` or the
        simulated participant's own). Returns the final state."""
        if self.protocol.state == "created":
            self.calibrate(calibration)
        while not self.protocol.is_terminal:
            self.run_phase(speed)
            if self.protocol.is_terminal:
                break
            phase = self.protocol.current_phase
            answers = answer(phase.name) if answer is not None else self.simulated_answers()
            if answers is None:
                raise ProtocolError(f"phase {phase.name}: no survey answers (a real participant must answer)")
            self.submit_survey(answers)
        return self.protocol.state

    # -- durability and the end
    def flush(self) -> None:
        self.store.commit()
        self.recording.flush()

    def _finish(self, status: str) -> None:
        self.store.set_status(self.session_id, status)
        self.flush()
        self._emit("closed", status)

    def close(self, compact: bool = True) -> None:
        """Finish the files; a session closed before its end is kept and marked aborted.

        ``compact`` rewrites the recording once with ``rerun rrd optimize`` (merges the small
        chunks of the periodic flushes; about 1 s of CPU per 2 minutes of session); if that
        fails the recording is kept as written."""
        with self._lock:
            if not self.protocol.is_terminal:
                self.abort(reason="closed before the end of the protocol")
            self.store.commit()
            self.recording.close()
            if compact:
                from sessions.recovery import RecoveryError, optimize_recording

                try:
                    optimize_recording(self.recording_path)
                except RecoveryError:
                    pass  # the uncompacted recording is complete and valid


def open_participant(store: Store, participant_id: str, consent: str = "full-video") -> Participant:
    """A participant by ID ("simulated" makes a new ``sim-NNN``); ordinals are kept across sessions."""
    if participant_id == "simulated":
        ordinal = store.next_ordinal()
        participant_id = f"{SIMULATED_PREFIX}{ordinal:03d}"
        while store.participant_ordinal(participant_id) is not None:  # never reuse an ID
            ordinal += 1
            participant_id = f"{SIMULATED_PREFIX}{ordinal:03d}"
        return Participant(participant_id, consent, ordinal, simulated=True)
    existing = store.participant_ordinal(participant_id)
    ordinal = existing if existing is not None else store.next_ordinal()
    return Participant(participant_id, consent, ordinal, simulated=participant_id.startswith(SIMULATED_PREFIX))


def data_dir_from(value: str | Path | None) -> Path:
    """``--data-dir``, else $SHADOWPSR_DATA, else ~/.local/share/shadowpsr."""
    if value:
        return Path(value).expanduser()
    env = os.environ.get("SHADOWPSR_DATA")
    return Path(env).expanduser() if env else Path.home() / ".local" / "share" / "shadowpsr"


