"""``shadowpsr replay --check``: the recording holds what the database says happened.

The database is the account of the session: its steps, transitions, surveys and notes, and
for each phase when it started and ended (by its time, Stop phase, Abort or the emergency
stop). From that the check derives what the recording must hold, row for row: one row per
step on every step stream, one per transition, survey and note, and one per camera frame on
every frame stream, where a phase's frames are (end - start) x frame rate (the session clock
counts frames, and stops while paused), plus the JPEG frames the consent tier and
``video_fps`` keep. A session still running is checked on a snapshot (sessions.snapshot) cut
at the time both hold; a session killed mid-run (interrupted) only reports what each kept.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from sessions import entities as E
from sessions.recovery import RecoveryError, entity_row_counts, scalar_rows, verify_recording
from sessions.snapshot import OpenedRecording, open_recording
from sessions.storage import SessionRow, Store

ADDED_LATER: frozenset[str] = frozenset({E.STRIP_PERSON, E.STRIP_ROBOT, E.STRIP_PAIR, E.PROTOCOL_STATE})
"""Streams older recordings do not have: absent altogether is reported, not a failure."""


def check_session_recording(store: Store, session_id: str, workdir: Path | None = None) -> list[str]:
    """Verify the recording (or a snapshot of a running session's) and compare it with the
    database; RecoveryError names the first mismatch. Returns the report lines."""
    row = store.session(session_id)
    opened = open_recording(store, session_id, workdir)
    ok, message = verify_recording(opened.path)
    if not ok:
        raise RecoveryError(f"{opened.path}: rerun rrd verify failed ({message})")
    lenient = row.status == "interrupted"
    counts = entity_row_counts(opened.path)
    lines = [opened.message if opened.snapshot else f"{opened.path}: {message}"]
    steps = [s for s in store.steps(session_id) if opened.keeps(s.time_s)]
    expected = {entity: len(steps) for entity in E.STEP_ENTITIES}
    transitions = [t for t in store.transitions(session_id) if opened.keeps(t["time_s"])]
    expected[E.PROTOCOL] = expected[E.PROTOCOL_STATE] = len(transitions)
    expected[E.SURVEY] = expected[E.SURVEY_RATINGS] = len(store.surveys(session_id))
    notes = [n for n in store.notes(session_id) if opened.keeps(n["time_s"])]
    recorded_notes = counts.get(E.NOTES, 0)
    for entity, n in expected.items():
        got = counts.get(entity, 0)
        if got == 0 and n and entity in ADDED_LATER:
            lines.append(f"  {entity:40} {got:7d} rows (not in recordings of this age)")
            continue
        if got != n and not lenient:
            raise RecoveryError(f"{opened.path}: {entity} has {got} rows, the database {n}")
        same = "= database" if got == n else f"database {n}: killed mid-run, each kept what it had flushed"
        lines.append(f"  {entity:40} {got:7d} rows ({same})")
    if recorded_notes > len(notes) and not lenient:
        raise RecoveryError(f"{opened.path}: {E.NOTES} has {recorded_notes} rows, the database {len(notes)}")
    late = len(notes) - recorded_notes
    lines.append(f"  {E.NOTES:40} {recorded_notes:7d} rows (database {len(notes)}"
                 + (f"; {late} written after the session ended, in the database only)" if late else ")"))
    frame_lines = _check_frames(row, store, counts, opened)
    lines += frame_lines
    recorded = int(sum(np.count_nonzero(~np.isnan(v)) for v in scalar_rows(opened.path, E.CORE_TESTS)))
    stored = sum(len(step.core_test_predictions) for step in steps)
    if recorded != stored and not lenient:
        raise RecoveryError(f"{opened.path}: {recorded} core-test predictions recorded, the database has {stored}")
    lines.append(f"  {E.CORE_TESTS + ' (values)':40} {recorded:7d} predictions ({'=' if recorded == stored else '!='} database {stored})")
    reported = set(expected) | {E.NOTES} | {line.split()[0] for line in frame_lines}
    for entity in sorted(set(counts) - reported):
        if not entity.startswith("__"):
            lines.append(f"  {entity:40} {counts[entity]:7d} rows")
    static = entity_row_counts(opened.path, static=True)
    lines.append(f"  {E.ROBOT_MODEL:40} {static.get(E.ROBOT_MODEL, 0):7d} static (model logged once)")
    return lines


def phase_frames(row: SessionRow, store: Store, opened: OpenedRecording) -> list[tuple[int, int]]:
    """(first frame, number of frames) of each phase that ran, from its start and end in the database."""
    frame_rate = float(row.config["frame_rate_hz"])
    spans = []
    for phase in store.phases(row.session_id):
        start = phase["started_s"]
        if start is None or not opened.keeps(start, frame_row=True):
            continue
        end = phase["ended_s"]
        if end is None or (opened.cut_s is not None and end > opened.cut_s):
            end = opened.cut_s if opened.cut_s is not None else start
        spans.append((round(start * frame_rate), max(0, round((end - start) * frame_rate))))
    return spans


def expected_images(spans: list[tuple[int, int]], frame_rate: float, video_fps: float) -> int:
    """JPEG frames the recording keeps of these frames: the writer's own rule (sessions.recording),
    a frame when at least 1 / video_fps has passed since the last one kept, across phases."""
    last, kept = -math.inf, 0
    for first, n in spans:
        for frame in range(first, first + n):
            t = frame / frame_rate
            if t - last >= 1.0 / video_fps - 1e-6:
                last, kept = t, kept + 1
    return kept


def _check_frames(row: SessionRow, store: Store, counts: Counter[str], opened: OpenedRecording) -> list[str]:
    """Per-frame streams: one row per camera frame of every phase; JPEG frames as the consent tier
    and video_fps keep them; every pose stream of the arm."""
    frame_rate, step_rate = row.config.get("frame_rate_hz"), row.config.get("step_rate_hz")
    if not frame_rate or not step_rate or row.status == "interrupted":
        return []
    spans = phase_frames(row, store, opened)
    frames = sum(n for _, n in spans)
    per_frame = [e for e in (*E.FRAME_ENTITIES, *sorted(c for c in counts if c.startswith(E.ARM + "/"))) if e in counts]
    lines = []
    for entity in per_frame:
        if counts[entity] != frames:
            raise RecoveryError(f"{opened.path}: {entity} has {counts[entity]} rows, the database's phases ran {frames} frames")
        lines.append(f"  {entity:40} {counts[entity]:7d} rows (= frames the phases ran)")
    video_fps = float(row.config.get("video_fps", 15.0))
    images = expected_images(spans, float(frame_rate), video_fps) if row.consent == "full-video" else 0
    got = counts.get(E.CAMERA_IMAGE, 0)
    if got != images and (row.consent != "full-video" or got):  # full-video without pixels keeps none
        raise RecoveryError(f"{opened.path}: {E.CAMERA_IMAGE} has {got} rows, expected {images} ({row.consent})")
    lines.append(f"  {E.CAMERA_IMAGE:40} {got:7d} rows (expected {images}: {row.consent})")
    return lines
