"""A session's files: its OS lock, the disk reserve, its recording, kept durable until it ends.

What a :class:`sessions.session.Session` owns on disk besides its database rows: the OS lock
(:mod:`sessions.liveness`), held from before the session's row is written until
:meth:`SessionFiles.close` has finished the files, which is what tells recovery the session
is alive; the full-disk watch and its reserve file (:mod:`sessions.disk_space`); the Rerun
recording (the session's own, or for a resumed session the rest, merged into it at close);
the pace of the database's commits; and the end: every event goes out through
:meth:`SessionFiles.emit`, so a full disk met by any subscriber ends the session the same way.
A full disk ends the phase cleanly: below ``low_space_bytes`` free the phase is ended and the
session kept (marked aborted, the recording finished); if a write fails outright, the reserve
is given back first so the database can record the end, the message says how much space the
rest would need, and a recording left without its footer is marked for repair. It takes no
lock: the session calls it under its own.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from psr.controller import Algorithm1Controller
from psr.exceptions import PSRError
from psr.table2 import table2_inputs
from robot.model import RobotModel
from sessions.clock import SessionClock
from sessions.disk_space import LOW_SPACE_BYTES, RESERVE_BYTES, DiskWatch, SessionDiskFullError
from sessions.events import Alert, Event, EventStream, SessionClosed
from sessions.files import DiskFullError
from sessions.liveness import SessionLock
from sessions.loop import InteractionLoop
from sessions.protocol import PAUSED, RUNNING, SURVEY, StudyProtocol, Transition
from sessions.recording import RecordingError, SessionRecording
from sessions.storage import Store
from sessions.store_writer import StoreWriter

DURABILITY_INTERVAL_S = 0.25  # [s] buffered steps written and free space checked at least this often


def seconds_left(protocol: StudyProtocol, phase_elapsed_s: float) -> float:
    """[s] planned phase time not run yet."""
    order, index, state = protocol.phase_order, protocol.phase_index, protocol.state
    if protocol.is_terminal:
        return 0.0
    left = sum(phase.seconds for phase in order[index + 1:])
    if state in (RUNNING, PAUSED):
        left += max(0.0, order[index].seconds - phase_elapsed_s)
    elif state != SURVEY:
        left += order[index].seconds
    return left


class SessionFiles:
    """The OS lock, disk reserve, recording and end of one session (see the module docstring).

    Made before anything of the session is written: takes the OS lock (SessionBusyError if
    another process holds it) and refuses to start on a disk without room (DiskFullError).
    ``changed()`` tells the session to replace its status snapshot."""

    recording: SessionRecording  # set by open_new or open_resumed

    def __init__(self, store: Store, session_id: str, protocol: StudyProtocol, events: EventStream,
                 clock: SessionClock, changed: Callable[[], None], low_space_bytes: int = LOW_SPACE_BYTES,
                 reserve_bytes: int = RESERVE_BYTES) -> None:
        self.store = store
        self.session_id = session_id
        self.protocol = protocol
        self.events = events
        self._clock = clock
        self._changed = changed
        self.disk_full: str | None = None  # why a full disk ended the session
        self.recording_path = store.data_dir / "recordings" / f"{session_id}.rrd"
        self.resumed_part: Path | None = None  # the recording of a resumed session's rest
        self.closed = False
        self._last_durable = time.monotonic()
        self._os_lock = SessionLock(store.data_dir, session_id).acquire()  # SessionBusyError if held
        self.disk = DiskWatch(store.data_dir, session_id, low_space_bytes, reserve_bytes)
        try:
            self.disk.check_can_start()
            self.disk.make_reserve()
        except BaseException:
            self.release()
            raise

    def open_new(self, loop: InteractionLoop, video_fps: float, jpeg_quality: int,
                 extra_config: Mapping[str, object] | None) -> SessionRecording:
        """A new session's recording, its row (with its configuration) and its phases' rows; the
        database and the recording subscribed to the events."""
        protocol, participant = self.protocol, self.protocol.participant
        config = {
            "participant": participant.participant_id, "consent": participant.consent,
            "ordinal": participant.ordinal, "simulated": participant.simulated,
            "phases": [{"name": p.name, "intent": p.intent, "seconds": p.seconds} for p in protocol.phase_order],
            "counterbalance": protocol.config.counterbalance, "phase_order_rule": protocol.config.order, "video_fps": video_fps, "jpeg_quality": jpeg_quality,
            "pid": os.getpid(), "frame_rate_hz": loop.config.frame_rate_hz, "step_rate_hz": loop.config.step_rate_hz,
            **(extra_config or {}),
        }
        self.recording = SessionRecording(self.recording_path, self.session_id, participant.consent,
                                          video_fps=video_fps, jpeg_quality=jpeg_quality)
        self.store.create_session(self.session_id, participant, config, str(self.recording_path))
        for ordinal, phase in enumerate(protocol.phase_order):
            self.store.add_phase(self.session_id, phase.name, ordinal, phase.intent, phase.seconds)
        self.subscribe(loop.robot_model)
        return self.recording

    def open_resumed(self, loop: InteractionLoop, video_fps: float, jpeg_quality: int) -> int:
        """Go on with a stored session: the clock from its last stored time, the recording of the
        rest (its steps counted on from the stored ones), the row running again, the database
        and the recording subscribed. Returns how many notes the session has."""
        from sessions.recovery import remove_leftovers

        store = self.store
        remove_leftovers(self.recording_path.parent, self.session_id)
        last = max([store.last_step_time(self.session_id) or 0.0] + [t["time_s"] for t in store.transitions(self.session_id)])
        loop.clock.resume_at(last)
        self.resumed_part = self.recording_path.with_name(f".{self.session_id}.resumed.rrd")
        self.recording = SessionRecording(self.resumed_part, self.session_id, self.protocol.participant.consent,
                                          video_fps=video_fps, jpeg_quality=jpeg_quality)
        self.recording.global_step = store.step_count(self.session_id)
        notes = len(store.notes(self.session_id))
        store.reopen_session(self.session_id)
        self.subscribe(loop.robot_model)
        return notes

    def subscribe(self, robot_model: RobotModel | None) -> None:
        """The arm's model into the recording (static); the database and the recording subscribed."""
        if robot_model is not None:
            self.recording.log_robot(robot_model)
        self.events.subscribe(StoreWriter(self.store, self.session_id))
        self.events.subscribe(self.recording.on_event)

    # -- publishing and durability ------------------------------------------------------------
    def emit(self, event: Event) -> None:
        """Publish; a full disk met by any subscriber ends the session (SessionDiskFullError)."""
        try:
            self.events.publish(event)
        except DiskFullError as error:
            if self.disk_full is not None:
                raise
            self.end_for_disk(error)

    def publish(self, transition: Transition) -> None:
        """A protocol transition published, then the session's status replaced."""
        self.emit(transition)
        self._changed()

    def keep_durable(self) -> None:
        """Every DURABILITY_INTERVAL_S: buffered steps into the database; while a phase runs, a
        disk below its low-water mark ends it cleanly (see the module docstring)."""
        now = time.monotonic()
        if now - self._last_durable < DURABILITY_INTERVAL_S:
            return
        self._last_durable = now
        try:
            self.store.maybe_commit()
        except DiskFullError as error:
            self.end_for_disk(error)
        if self.protocol.state in (RUNNING, PAUSED) and self.disk.low():
            self.end_for_disk(None)

    def flush(self) -> None:
        """Buffered steps into the database, buffered rows into the recording."""
        try:
            self.store.commit()
            self.recording.flush()
        except DiskFullError as error:
            if self.disk_full is None:
                self.end_for_disk(error)

    def end_for_disk(self, error: DiskFullError | None) -> None:
        """End the session for a full disk (``error`` None: below the low-water mark, nothing
        failed yet): the reserve is given back, the end recorded, then SessionDiskFullError."""
        del error  # what failed is in the recording's and the store's state
        self.disk.release_reserve()  # first: the room to record the end
        protocol, now_s = self.protocol, self._clock.now_s
        phase = protocol.current_phase
        where = f"phase {phase.name} ended at {now_s:.1f} s" if phase is not None else f"ended at {now_s:.1f} s"
        what = f"{where}, the session kept and marked aborted"
        if self.recording.broken:
            what += "; its recording is repaired by the next command once there is room"
        self.disk_full = self.disk.message(what, self.recording.path, now_s,
                                           seconds_left(protocol, self._clock.phase_elapsed_s))
        try:
            self.events.publish(Alert("disk full", self.disk_full, now_s))
        except DiskFullError:
            pass
        if not protocol.is_terminal:
            try:
                self.publish(protocol.abort(now_s, reason="disk full"))
                self.finish("aborted")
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

    # -- the end -------------------------------------------------------------------------------
    def keep_final_learner(self, phase: str, controller: Algorithm1Controller) -> None:
        """Store Table II's inputs of the robot's own learner as ``phase`` ends (IV-C: "the final
        representations learned by the robot"); a learner without a linear PSR keeps none."""
        try:
            inputs = table2_inputs(controller.learner, controller.history_)
        except PSRError:
            return
        try:
            self.store.set_final_learner(self.session_id, phase, inputs.to_dict())
        except DiskFullError as error:
            if self.disk_full is None:
                self.end_for_disk(error)

    def finish(self, status: str) -> None:
        """The end: stored, and the recording finished at once (a complete file from now on, even if
        the process is killed before :meth:`close`); later notes go to the database only."""
        self.events.publish(SessionClosed(status, self._clock.now_s))
        self.flush()
        try:
            self.recording.close()
        except DiskFullError as error:
            if self.disk_full is None:
                self.end_for_disk(error)
        except RecordingError:
            pass  # broken: kept as flushed, marked at close, repaired by the next command's recovery
        self._changed()

    def close(self, compact: bool = True) -> None:
        """Finish the files, then release the reserve and the OS lock (see Session.close)."""
        from sessions.recovery import RecoveryError, merge_resumed, optimize_recording

        try:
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
                if self.resumed_part is not None:
                    merge_resumed(self.recording_path)
                elif compact:
                    optimize_recording(self.recording_path)
            except DiskFullError:
                if self.resumed_part is not None:
                    self.store.mark_recording(self.session_id, needs_repair=True)
            except RecoveryError:
                pass  # the uncompacted recording is complete and valid
        finally:
            self.release()

    def release(self) -> None:
        """Closed: the reserve given back and the OS lock released (recovery may now take it)."""
        self.closed = True
        self.disk.release_reserve()
        self._os_lock.release()
