"""The study database's schema: the ordered migrations that build it, one per version.

``MIGRATIONS[k]`` brings a database from version k to k + 1 (``PRAGMA user_version``);
``SCHEMA_VERSION`` is the version this shadowpsr writes. A migration is never edited once
released: a change of schema is a new entry at the end (sessions.storage applies them).
"""

from __future__ import annotations

_NOTES_TABLE = """
    CREATE TABLE IF NOT EXISTS notes (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        seq INTEGER NOT NULL,
        time_s REAL NOT NULL,
        wall_time REAL NOT NULL,
        kind TEXT NOT NULL,
        author TEXT NOT NULL,
        text TEXT NOT NULL,
        PRIMARY KEY (session_id, seq)
    );
    """

MIGRATIONS: tuple[str, ...] = (
    # 1: the study's tables
    """
    CREATE TABLE participants (
        participant_id TEXT PRIMARY KEY,
        ordinal INTEGER NOT NULL,
        consent TEXT NOT NULL,
        simulated INTEGER NOT NULL,
        created_wall REAL NOT NULL
    );
    CREATE TABLE sessions (
        session_id TEXT PRIMARY KEY,
        participant_id TEXT NOT NULL REFERENCES participants(participant_id),
        status TEXT NOT NULL,
        started_wall REAL NOT NULL,
        ended_wall REAL,
        pid INTEGER,
        hostname TEXT,
        config_json TEXT NOT NULL,
        recording_path TEXT
    );
    CREATE TABLE phases (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        name TEXT NOT NULL,
        ordinal INTEGER NOT NULL,
        intent TEXT NOT NULL,
        planned_seconds REAL NOT NULL,
        started_s REAL,
        ended_s REAL,
        end_reason TEXT,
        PRIMARY KEY (session_id, name)
    );
    CREATE TABLE transitions (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        seq INTEGER NOT NULL,
        event TEXT NOT NULL,
        from_state TEXT NOT NULL,
        to_state TEXT NOT NULL,
        phase TEXT,
        time_s REAL NOT NULL,
        wall_time REAL NOT NULL,
        detail TEXT NOT NULL DEFAULT '',
        PRIMARY KEY (session_id, seq)
    );
    CREATE TABLE survey_answers (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        phase TEXT NOT NULL,
        q1 INTEGER NOT NULL CHECK (q1 BETWEEN 1 AND 6),
        q2 INTEGER NOT NULL CHECK (q2 BETWEEN 1 AND 6),
        q3 TEXT NOT NULL,
        simulated INTEGER NOT NULL,
        PRIMARY KEY (session_id, phase)
    );
    CREATE TABLE steps (
        session_id TEXT NOT NULL REFERENCES sessions(session_id),
        phase TEXT NOT NULL,
        step INTEGER NOT NULL,
        time_s REAL NOT NULL,
        robot_behaviour TEXT NOT NULL,
        person_behaviour TEXT NOT NULL,
        measured_robot_behaviour TEXT,
        action INTEGER NOT NULL,
        observation INTEGER NOT NULL,
        origin TEXT NOT NULL,
        stage TEXT NOT NULL,
        exploration_probability REAL NOT NULL,
        predicted_observation_json TEXT NOT NULL,
        naive_observation INTEGER,
        core_test_predictions_json TEXT NOT NULL,
        simulated INTEGER NOT NULL,
        PRIMARY KEY (session_id, phase, step)
    );
    """,
    # 2: keep the frame labels a step was taken from; a liveness heartbeat for recovery
    """
    ALTER TABLE steps ADD COLUMN frame_labels_json TEXT NOT NULL DEFAULT '[]';
    ALTER TABLE sessions ADD COLUMN heartbeat_wall REAL;
    CREATE INDEX steps_by_session ON steps(session_id, phase, step);
    """,
    # 3: the test (paper notation) the controller was executing at each step
    """
    ALTER TABLE steps ADD COLUMN test TEXT NOT NULL DEFAULT '';
    """,
    # 4: notes on a session's timeline (the experimenter's, and role changes: sessions.events.Note)
    _NOTES_TABLE,
    # 5: recordings by their path inside the data folder (a copied data folder is self-contained);
    #    a recording left without its footer (a full disk) is marked until it is repaired
    """
    ALTER TABLE sessions ADD COLUMN recording_needs_repair INTEGER NOT NULL DEFAULT 0;
    UPDATE sessions SET recording_path = 'recordings/' || session_id || '.rrd'
    WHERE substr(recording_path, -length('/recordings/' || session_id || '.rrd')) = '/recordings/' || session_id || '.rrd';
    """,
    # 6: the notes table for a database that passed version 4 while that slot was reserved (an
    #    empty step then); nothing for one that has it already
    _NOTES_TABLE,
    # 7: the robot's final learner of each phase, as Table II needs it (psr.table2.Table2Inputs
    #    as JSON; NULL for phases recorded before, whose Table II is a refit)
    """
    ALTER TABLE phases ADD COLUMN final_learner_json TEXT;
    """,
)
SCHEMA_VERSION = len(MIGRATIONS)
