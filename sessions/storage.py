"""SQLite storage of the study (standard library, WAL mode): participants, sessions, phases,
protocol transitions, survey answers, notes and every step of the loop (paper III-B coding, IV-A).

The schema is versioned with ``PRAGMA user_version`` and brought up to date by the
ordered ``MIGRATIONS``; a database written by a newer shadowpsr is refused untouched
(its version is read from the file's header, or read-only, before anything is written).
Step rows are buffered in memory and written in one short transaction at least every
``commit_interval_s`` (0.25 s; the goal is 0.5 s) so a killed process loses little and
another process writing into the same data folder waits milliseconds, not a batch.
Every write is its own ``BEGIN IMMEDIATE`` transaction; a participant's ID and ordinal
are allocated inside one (two sessions started at once never share them).

A full disk is :class:`DiskFullError` (the transaction is rolled back, buffered steps are
kept for the next try); a damaged or unreadable database is one :class:`StorageError`.

A Store may be shared by threads (the console's loop thread writes steps while a browser's
callback registers the next participant): every public method holds the store's lock, and
the SQLite connection is used only under it.
"""

from __future__ import annotations

import functools
import json
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, TypeVar

from sessions.database import (
    BUSY_TIMEOUT_S, DB_NAME, DatabaseFullError, SessionRow, StorageError, UnknownSessionError, create_private_file,
    ensure_writable_dir, read_config, schema_version_of, storage_error,
)
from sessions.events import Note
from sessions.protocol import NEW_SIMULATED, SIMULATED_PREFIX, Participant, SurveyAnswers, Transition
from sessions.records import StepRecord

from sessions.schema import MIGRATIONS, SCHEMA_VERSION

SESSION_STATUSES = ("running", "completed", "aborted", "interrupted", "suspended")
"""suspended: stopped between phases (no terminal to answer the survey); `session resume` goes on."""

_STEP_COLUMNS = ("session_id, phase, step, time_s, robot_behaviour, person_behaviour, measured_robot_behaviour, action,"
                 " observation, origin, stage, exploration_probability, predicted_observation_json, naive_observation,"
                 " core_test_predictions_json, simulated, frame_labels_json, test")


P = ParamSpec("P")
R = TypeVar("R")


def _locked(method: Callable[Concatenate[Store, P], R]) -> Callable[Concatenate[Store, P], R]:
    """Run a Store method holding the store's lock (the connection's one owner at a time);
    a damaged, full or busy database file becomes one StorageError (other SQLite errors are bugs)."""

    @functools.wraps(method)
    def wrapper(self: Store, *args: P.args, **kwargs: P.kwargs) -> R:
        with self._lock:
            try:
                return method(self, *args, **kwargs)
            except sqlite3.Error as error:
                translated = storage_error(self.db_path, error)
                if translated is None:
                    raise
                raise translated from None

    return wrapper


class Store:
    """The study database in ``data_dir`` (created, and migrated, on first use).

    ``create=False`` (the read-only commands) refuses a folder without a database instead of
    making one, and creates nothing."""

    def __init__(self, data_dir: str | Path, commit_interval_s: float = 0.25, create: bool = True) -> None:
        self.data_dir = Path(data_dir).expanduser().resolve()
        self.db_path = self.data_dir / DB_NAME
        self.commit_interval_s = float(commit_interval_s)
        self._lock = threading.RLock()
        self._pending_steps: list[tuple[object, ...]] = []
        self._last_commit = time.monotonic()
        if self.db_path.exists():
            version = schema_version_of(self.db_path)
            if version > SCHEMA_VERSION:
                raise StorageError(
                    f"{self.db_path}: schema version {version} is newer than this shadowpsr's "
                    f"({SCHEMA_VERSION}); upgrade shadowpsr (the database was not changed)"
                )
        elif not create:
            where = "does not exist" if not self.data_dir.exists() else "has no study database"
            raise StorageError(f"data directory {self.data_dir} {where} (no sessions recorded there; check --data-dir)")
        ensure_writable_dir(self.data_dir)
        create_private_file(self.db_path)  # private from the start: SQLite gives -wal and -shm its mode
        try:
            self._db = sqlite3.connect(self.db_path, check_same_thread=False, isolation_level=None, timeout=BUSY_TIMEOUT_S)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._migrate()
        except sqlite3.Error as error:
            raise StorageError(f"{self.db_path}: cannot open the database ({error})") from None

    # -- schema
    def _migrate(self) -> None:
        version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
        for target in range(version + 1, SCHEMA_VERSION + 1):
            self._db.execute("BEGIN IMMEDIATE")
            try:
                if int(self._db.execute("PRAGMA user_version").fetchone()[0]) >= target:
                    self._db.execute("ROLLBACK")  # another process migrated meanwhile
                    continue
                for statement in MIGRATIONS[target - 1].split(";"):
                    if statement.strip():
                        self._db.execute(statement)
                self._db.execute(f"PRAGMA user_version = {target}")
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise

    @property
    def schema_version(self) -> int:
        return int(self._db.execute("PRAGMA user_version").fetchone()[0])

    # -- transactions: one short BEGIN IMMEDIATE each; buffered steps go first
    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction holding the buffered steps and whatever the caller writes."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            if self._pending_steps:
                self._db.executemany(f"INSERT OR REPLACE INTO steps ({_STEP_COLUMNS}) VALUES ({','.join('?' * 18)})",
                                     self._pending_steps)
            yield self._db
            self._db.execute("COMMIT")
        except BaseException:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise
        self._pending_steps.clear()
        self._last_commit = time.monotonic()

    def _write(self, sql: str, params: tuple[object, ...] = ()) -> None:
        with self._transaction() as db:
            db.execute(sql, params)

    @property
    def pending_steps(self) -> int:
        """Steps buffered and not yet in the database file."""
        return len(self._pending_steps)

    @_locked
    def maybe_commit(self) -> bool:
        """Write the buffered steps when the last commit is older than ``commit_interval_s``; True if it did."""
        if self._pending_steps and time.monotonic() - self._last_commit >= self.commit_interval_s:
            self.commit()
            return True
        return False

    @_locked
    def commit(self) -> None:
        """Write the buffered steps now."""
        if self._pending_steps:
            with self._transaction():
                pass
        self._last_commit = time.monotonic()

    @_locked
    def close(self) -> None:
        try:
            self.commit()
        finally:
            self._db.close()

    # -- participants and sessions
    @_locked
    def next_ordinal(self) -> int:
        """1 + the largest participant ordinal stored (what a new participant would get now)."""
        return int(self._db.execute("SELECT COALESCE(MAX(ordinal), 0) FROM participants").fetchone()[0]) + 1

    @_locked
    def participant_ordinal(self, participant_id: str) -> int | None:
        row = self._db.execute("SELECT ordinal FROM participants WHERE participant_id=?", (participant_id,)).fetchone()
        return None if row is None else int(row[0])

    @_locked
    def next_simulated_id(self) -> tuple[str, int]:
        """The ``sim-NNN`` and ordinal a new simulated participant would get now (a suggestion:
        :meth:`allocate_participant` decides)."""
        return self._free_simulated(self._db)

    def _free_simulated(self, db: sqlite3.Connection) -> tuple[str, int]:
        ordinal = int(db.execute("SELECT COALESCE(MAX(ordinal), 0) FROM participants").fetchone()[0]) + 1
        while db.execute("SELECT 1 FROM participants WHERE participant_id=?", (f"{SIMULATED_PREFIX}{ordinal:03d}",)).fetchone():
            ordinal += 1  # never reuse an ID
        return f"{SIMULATED_PREFIX}{ordinal:03d}", ordinal

    @_locked
    def allocate_participant(self, participant_id: str, consent: str = "full-video", simulated: bool | None = None) -> Participant:
        """The participant to run now, stored in one transaction: ``"simulated"`` makes a new
        ``sim-NNN``; a known ID keeps its ordinal (its consent is updated); a new ID gets the
        next ordinal. Two processes allocating at once get different IDs and ordinals.
        ``simulated`` None: an ID starting ``sim-`` is a simulated participant."""
        with self._transaction() as db:
            if participant_id == NEW_SIMULATED:
                participant_id, ordinal = self._free_simulated(db)
                simulated = True
            else:
                row = db.execute("SELECT ordinal FROM participants WHERE participant_id=?", (participant_id,)).fetchone()
                ordinal = int(row[0]) if row else int(db.execute("SELECT COALESCE(MAX(ordinal), 0) FROM participants").fetchone()[0]) + 1
            if simulated is None:
                simulated = participant_id.startswith(SIMULATED_PREFIX)
            participant = Participant(participant_id, consent, ordinal, simulated=simulated)
            self._upsert_participant(db, participant)
        return participant

    def _upsert_participant(self, db: sqlite3.Connection, participant: Participant) -> None:
        db.execute(
            "INSERT INTO participants VALUES (?,?,?,?,?) ON CONFLICT(participant_id) DO UPDATE SET "
            "consent=excluded.consent, simulated=excluded.simulated",
            (participant.participant_id, participant.ordinal, participant.consent, int(participant.simulated), time.time()),
        )

    @_locked
    def add_participant(self, participant: Participant) -> None:
        """Insert or update a participant (consent may change between sessions)."""
        with self._transaction() as db:
            self._upsert_participant(db, participant)

    @_locked
    def create_session(self, session_id: str, participant: Participant, config: dict[str, Any], recording_path: str | None) -> None:
        """A new ``running`` session (its process holds the session's lock: sessions.liveness).
        A recording inside the data folder is stored by its path there."""
        with self._transaction() as db:
            self._upsert_participant(db, participant)
            db.execute(
                "INSERT INTO sessions (session_id, participant_id, status, started_wall, pid, hostname, config_json,"
                " recording_path) VALUES (?,?,?,?,?,?,?,?)",
                (session_id, participant.participant_id, "running", time.time(), os.getpid(), os.uname().nodename,
                 json.dumps(config, sort_keys=True), self._stored_path(recording_path)),
            )

    def _stored_path(self, path: str | Path | None) -> str | None:
        if path is None:
            return None
        absolute = Path(path).expanduser().resolve()
        return absolute.relative_to(self.data_dir).as_posix() if absolute.is_relative_to(self.data_dir) else str(absolute)

    @_locked
    def set_status(self, session_id: str, status: str) -> None:
        if status not in SESSION_STATUSES:
            raise StorageError(f"session status {status!r} unknown")
        ended = None if status in ("running", "suspended") else time.time()
        self._write("UPDATE sessions SET status=?, ended_wall=? WHERE session_id=?", (status, ended, session_id))

    @_locked
    def mark_recording(self, session_id: str, needs_repair: bool) -> None:
        """Whether the session's recording still lacks its footer (repaired by sessions.recovery)."""
        self._write("UPDATE sessions SET recording_needs_repair=? WHERE session_id=?", (int(needs_repair), session_id))

    @_locked
    def reopen_session(self, session_id: str) -> None:
        """A suspended (or interrupted) session runs again in this process (``session resume``)."""
        self._write("UPDATE sessions SET status='running', ended_wall=NULL, pid=?, hostname=? WHERE session_id=?",
                    (os.getpid(), os.uname().nodename, session_id))

    @_locked
    def session(self, session_id: str) -> SessionRow:
        """The session's row; :class:`UnknownSessionError` names the ID when there is none."""
        rows = self._sessions("WHERE s.session_id=?", (session_id,))
        if not rows:
            raise UnknownSessionError(f"unknown session ID {session_id!r} in {self.db_path} (see `shadowpsr sessions list`)")
        return rows[0]

    @_locked
    def sessions(self, status: str | None = None) -> list[SessionRow]:
        if status is None:
            return self._sessions("", ())
        return self._sessions("WHERE s.status=?", (status,))

    def _sessions(self, where: str, params: tuple[object, ...]) -> list[SessionRow]:
        rows = self._db.execute(
            "SELECT s.session_id, s.participant_id, s.status, s.started_wall, s.ended_wall, s.pid, s.hostname,"
            " s.config_json, s.recording_path, s.heartbeat_wall, p.consent, p.ordinal, p.simulated, s.recording_needs_repair"
            f" FROM sessions s JOIN participants p USING (participant_id) {where} ORDER BY s.started_wall",
            params,
        ).fetchall()
        return [self._row(r) for r in rows]

    def _row(self, r: tuple[Any, ...]) -> SessionRow:
        config, error = read_config(r[7])
        recording = None if r[8] is None else str(self.data_dir / r[8]) if not Path(r[8]).is_absolute() else r[8]
        return SessionRow(r[0], r[1], r[2], r[3], r[4], r[5], r[6], config, recording, r[9], r[10], r[11], bool(r[12]), error,
                          bool(r[13]))

    # -- phases, transitions, surveys
    @_locked
    def add_phase(self, session_id: str, name: str, ordinal: int, intent: str, planned_seconds: float) -> None:
        self._write("INSERT OR IGNORE INTO phases (session_id, name, ordinal, intent, planned_seconds) VALUES (?,?,?,?,?)",
                    (session_id, name, ordinal, intent, planned_seconds))

    @_locked
    def mark_phase(self, session_id: str, name: str, started_s: float | None = None, ended_s: float | None = None,
                   end_reason: str | None = None) -> None:
        with self._transaction() as db:
            if started_s is not None:
                db.execute("UPDATE phases SET started_s=? WHERE session_id=? AND name=?", (started_s, session_id, name))
            if ended_s is not None:
                db.execute("UPDATE phases SET ended_s=?, end_reason=? WHERE session_id=? AND name=?",
                           (ended_s, end_reason, session_id, name))

    @_locked
    def phases(self, session_id: str) -> list[dict[str, Any]]:
        return self._dicts("SELECT * FROM phases WHERE session_id=? ORDER BY ordinal", (session_id,))

    @_locked
    def set_final_learner(self, session_id: str, phase: str, inputs: dict[str, Any]) -> None:
        """Keep what Table II needs of the robot's learner at the end of ``phase`` (IV-C; a JSON-able
        record, psr.table2.Table2Inputs.to_dict), with the phase's buffered steps."""
        self._write("UPDATE phases SET final_learner_json=? WHERE session_id=? AND name=?",
                    (json.dumps(inputs, sort_keys=True), session_id, phase))

    @_locked
    def final_learners(self, session_id: str) -> dict[str, dict[str, Any] | str]:
        """Phase -> the stored final learner record; a string saying why for one that cannot be
        read; phases without one (recorded before schema 7, or never ended) are left out."""
        rows = self._db.execute("SELECT name, final_learner_json FROM phases WHERE session_id=? AND final_learner_json IS NOT NULL"
                                " ORDER BY ordinal", (session_id,)).fetchall()
        kept: dict[str, dict[str, Any] | str] = {}
        for name, text in rows:
            value, error = read_config(text)
            kept[name] = value if error is None else error.replace("config_json", "final_learner_json")
        return kept

    @_locked
    def add_transition(self, session_id: str, transition: Transition) -> None:
        self._write(
            "INSERT INTO transitions VALUES (?,?,?,?,?,?,?,?,?)",
            (session_id, transition.seq, transition.event, transition.from_state, transition.to_state,
             transition.phase, transition.time_s, transition.wall_time, transition.detail),
        )

    @_locked
    def transitions(self, session_id: str) -> list[dict[str, Any]]:
        return self._dicts("SELECT * FROM transitions WHERE session_id=? ORDER BY seq", (session_id,))

    @_locked
    def add_survey(self, session_id: str, phase: str, answers: SurveyAnswers) -> None:
        self._write("INSERT OR REPLACE INTO survey_answers VALUES (?,?,?,?,?,?)",
                    (session_id, phase, answers.q1, answers.q2, answers.q3, int(answers.simulated)))

    @_locked
    def surveys(self, session_id: str | None = None) -> list[dict[str, Any]]:
        """Survey answers with the participant's ID and whether they were simulated."""
        sql = ("SELECT a.*, s.participant_id FROM survey_answers a JOIN sessions s USING (session_id)"
               + (" WHERE a.session_id=?" if session_id else "") + " ORDER BY s.started_wall, a.phase")
        return self._dicts(sql, (session_id,) if session_id else ())

    # -- notes
    @_locked
    def add_note(self, session_id: str, note: Note) -> None:
        """Store one note (with any buffered steps, in one transaction: a note is never ahead of its steps)."""
        self._write("INSERT INTO notes VALUES (?,?,?,?,?,?,?)",
                    (session_id, note.seq, note.time_s, note.wall_time, note.kind, note.author, note.text))

    @_locked
    def notes(self, session_id: str) -> list[dict[str, Any]]:
        return self._dicts("SELECT * FROM notes WHERE session_id=? ORDER BY seq", (session_id,))

    # -- steps
    @_locked
    def add_step(self, session_id: str, record: StepRecord) -> None:
        """Buffer one step; written with the next commit (at most ``commit_interval_s`` later)."""
        self._pending_steps.append((
            session_id, record.phase, record.step, record.time_s, record.robot_behaviour, record.person_behaviour,
            record.measured_robot_behaviour, record.action, record.observation, record.origin, record.stage,
            record.exploration_probability, json.dumps([float(p) for p in record.predicted_observation]),
            record.naive_observation, json.dumps({k: float(v) for k, v in record.core_test_predictions.items()}),
            int(record.simulated_participant), json.dumps(list(record.frame_labels)), record.test,
        ))
        self.maybe_commit()

    @_locked
    def steps(self, session_id: str, phase: str | None = None) -> list[StepRecord]:
        """The stored steps as :class:`StepRecord` (in phase then step order)."""
        self.commit()
        sql = ("SELECT s.step, s.time_s, s.phase, s.robot_behaviour, s.person_behaviour, s.measured_robot_behaviour,"
               " s.action, s.observation, s.origin, s.stage, s.exploration_probability, s.predicted_observation_json,"
               " s.naive_observation, s.core_test_predictions_json, s.frame_labels_json, s.simulated, s.test"
               " FROM steps s LEFT JOIN phases p ON p.session_id=s.session_id AND p.name=s.phase"
               " WHERE s.session_id=?" + (" AND s.phase=?" if phase else "") + " ORDER BY p.ordinal, s.step")
        rows = self._db.execute(sql, (session_id, phase) if phase else (session_id,)).fetchall()
        return [
            StepRecord(step=r[0], time_s=r[1], phase=r[2], robot_behaviour=r[3], person_behaviour=r[4],
                       measured_robot_behaviour=r[5], action=r[6], observation=r[7], origin=r[8], stage=r[9],
                       exploration_probability=r[10], predicted_observation=tuple(json.loads(r[11])),
                       naive_observation=r[12], core_test_predictions=json.loads(r[13]),
                       frame_labels=tuple(json.loads(r[14])), simulated_participant=bool(r[15]), test=r[16])
            for r in rows
        ]

    @_locked
    def step_count(self, session_id: str) -> int:
        self.commit()
        return int(self._db.execute("SELECT COUNT(*) FROM steps WHERE session_id=?", (session_id,)).fetchone()[0])

    @_locked
    def last_step_time(self, session_id: str) -> float | None:
        self.commit()
        row = self._db.execute("SELECT MAX(time_s) FROM steps WHERE session_id=?", (session_id,)).fetchone()
        return None if row[0] is None else float(row[0])

    @_locked
    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``: "ok" or SQLite's first complaint."""
        return str(self._db.execute("PRAGMA integrity_check").fetchone()[0])

    def _dicts(self, sql: str, params: tuple[object, ...]) -> list[dict[str, Any]]:
        cursor = self._db.execute(sql, params)
        names = [d[0] for d in cursor.description]
        return [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]


__all__ = ["DB_NAME", "MIGRATIONS", "SCHEMA_VERSION", "SESSION_STATUSES", "DatabaseFullError", "SessionRow", "StorageError",
           "Store", "UnknownSessionError", "ensure_writable_dir"]
