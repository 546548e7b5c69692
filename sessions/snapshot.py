"""Reading a session whose recording is still being written: a consistent snapshot.

A recording gets its footer when its session ends (sessions.session); until then ``rerun rrd
verify`` refuses it, but everything flushed so far can be read (the SDK's ``RrdReader`` reads
up to the last complete message). :func:`open_recording` gives the readers (``replay``,
``replay --check``, ``sessions export``) a complete file either way: the recording itself once
it is finished, or, while its session still runs, a snapshot.

A snapshot is cut at one session time T, the same for the database and the recording: T is
the last step (or, before the first step, the last transition) that both already hold, so
nothing before T is missing from either. Rows at or before T are kept; per-frame rows (which start at their time)
only before T, so a phase's frames are ``(T - start) * frame rate`` as the database implies.
The snapshot carries the review blueprint.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow.compute as pc
import rerun as rr

from sessions import entities as E
from sessions.liveness import is_live
from sessions.recovery import RecoveryError, has_footer, resumed_part, verify_recording
from sessions.storage import SessionRow, Store

if TYPE_CHECKING:
    from rerun.chunk import Chunk

FRAME_PREFIXES: tuple[str, ...] = (E.CAMERA, E.PERCEPTION, E.ROBOT_Q_COMMANDED, E.ROBOT_Q_MEASURED, E.WORLD)
"""Entities with one row per camera frame (or fewer): a frame's row carries the time the frame starts."""


def is_frame_entity(entity: str) -> bool:
    entity = entity.lstrip("/")
    return any(entity == prefix or entity.startswith(prefix + "/") for prefix in FRAME_PREFIXES)


@dataclass(frozen=True)
class OpenedRecording:
    """A complete recording to read for one session: the file itself, or a snapshot of it."""

    path: Path
    snapshot: bool  # True: the session's recording is still being written; this is a snapshot of it
    cut_s: float | None  # [s] session time the snapshot (and its database rows) are cut at; None: everything
    message: str  # what a command says about it

    def keeps(self, time_s: float, frame_row: bool = False) -> bool:
        """Whether a row of the database at ``time_s`` belongs to this view."""
        if self.cut_s is None:
            return True
        return time_s < self.cut_s - 1e-9 if frame_row else time_s <= self.cut_s + 1e-9


def _chunks(paths: list[Path]) -> list[Chunk]:
    """Every chunk of the recordings (possibly unfinished), in file order."""
    from rerun.chunk import RrdReader

    chunks: list[Chunk] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer"
        for path in paths:
            chunks.extend(RrdReader(str(path)).stream().to_chunks())
    return chunks


def _last_times(paths: list[Path]) -> tuple[float | None, float | None]:
    """[s] the last step time and the last transition time in (possibly unfinished) recordings."""
    last: dict[str, float] = {}
    for chunk in _chunks(paths):
        entity = str(chunk.entity_path).lstrip("/")
        if entity not in (E.LOOP_ACTION, E.PROTOCOL) or chunk.is_static:
            continue
        values = [v for v in chunk.to_record_batch().column(E.TIMELINE_TIME).cast("int64").to_pylist() if v is not None]
        if values:
            last[entity] = max(last.get(entity, -math.inf), max(values) / 1e9)
    return last.get(E.LOOP_ACTION), last.get(E.PROTOCOL)


def snapshot_cut(store: Store, row: SessionRow, paths: list[Path]) -> float:
    """[s] the session time up to which both the database and the recording (``paths``: the
    recording, and the part a resumed session is writing) hold everything."""
    steps_db = store.last_step_time(row.session_id)
    transitions = store.transitions(row.session_id)
    transitions_db = max((t["time_s"] for t in transitions), default=None)
    steps_rec, transitions_rec = _last_times(paths)
    if steps_db is not None and steps_rec is not None:
        return min(steps_db, steps_rec)
    candidates = [t for t in (transitions_db, transitions_rec) if t is not None]
    return min(candidates) if candidates else 0.0


def write_snapshot(sources: list[Path], target: Path, session_id: str, cut_s: float) -> None:
    """Everything ``sources`` hold up to ``cut_s`` (see the module docstring), as one complete recording."""
    from rerun.chunk import Chunk

    from sessions.recording import APP_ID, review_blueprint

    limit_ns = int(round(cut_s * 1e9))
    kept: list[Chunk] = []
    for chunk in _chunks(sources):
        entity = str(chunk.entity_path)
        if entity.startswith("/__"):
            continue  # the recording's own properties: the new stream writes its own
        if chunk.is_static or E.TIMELINE_TIME not in chunk.timeline_names:
            kept.append(chunk)
            continue
        batch = chunk.to_record_batch()
        times = batch.column(E.TIMELINE_TIME).cast("int64")
        keep = pc.less(times, limit_ns) if is_frame_entity(entity) else pc.less_equal(times, limit_ns)
        cut = batch.filter(keep)
        if cut.num_rows:
            kept.extend(Chunk.from_record_batch(cut))
    stream = rr.RecordingStream(APP_ID, recording_id=session_id)
    try:
        stream.save(target, default_blueprint=review_blueprint())
        rr.send_chunks(kept, recording=stream)
        stream.flush(timeout_sec=30.0)
    finally:
        stream.disconnect()


def open_recording(store: Store, session_id: str, workdir: Path | None = None) -> OpenedRecording:
    """The session's recording as a complete file: itself when closed, else (its process still
    writing it: the session's OS lock is held, sessions.liveness) a snapshot in ``workdir`` (a new
    temporary folder by default; the caller removes it). A resumed session still running writes
    its rest beside the recording (sessions.recovery.resumed_part): the snapshot holds both.

    RecoveryError when the file is missing, or unfinished although its session no longer runs."""
    row = store.session(session_id)
    path = Path(row.recording_path or "")
    rest = resumed_part(path)
    if not path.is_file() and not rest.is_file():
        raise RecoveryError(f"{path}: recording not found")
    if has_footer(path) and not rest.is_file():
        return OpenedRecording(path, False, None, f"{path}")
    if not is_live(store, session_id):
        ok, message = verify_recording(path if path.is_file() else rest)
        raise RecoveryError(f"{path}: rerun rrd verify failed ({message})")
    sources = [p for p in (path, rest) if p.is_file()]
    cut = snapshot_cut(store, row, sources)
    folder = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="shadowpsr-snapshot-"))
    target = folder / f"{session_id}.snapshot.rrd"
    write_snapshot(sources, target, session_id, cut)
    ok, message = verify_recording(target)
    if not ok:
        raise RecoveryError(f"{path}: the snapshot of the recording does not verify ({message})")
    return OpenedRecording(target, True, cut, f"session {session_id} is still running (process {row.pid} on "
                                              f"{row.hostname}): a snapshot up to session time {cut:.2f} s")


def late_notes_layer(store: Store, session_id: str, opened: OpenedRecording, target: Path) -> Path | None:
    """The notes written after the session ended (the recording was finished then: they are in the
    database only) as a small recording of the same session for the viewer to merge; None if none."""
    from sessions.recording import APP_ID
    from sessions.recovery import entity_row_counts

    in_recording = entity_row_counts(opened.path).get(E.NOTES, 0)
    late = [n for n in store.notes(session_id) if n["seq"] >= in_recording and opened.keeps(n["time_s"])]
    if not late:
        return None
    stream = rr.RecordingStream(APP_ID, recording_id=session_id)
    try:
        stream.save(target)
        stream.set_log_time_enabled(False)
        for note in late:
            stream.set_time(E.TIMELINE_TIME, duration=float(note["time_s"]))
            stream.log(E.NOTES, rr.TextLog(f"{note['kind']} by {note['author']} (after the end): {note['text']}",
                                           level="INFO"))
        stream.flush(timeout_sec=10.0)
    finally:
        stream.disconnect()
    return target
