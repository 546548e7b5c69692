"""Export one session as tables (CSV or Parquet via pyarrow) plus its recording.

The output folder gets steps, phases, transitions, surveys and notes tables, session.json,
and a copy of the .rrd; with ``no_video`` the copy has the camera frames removed
(``rerun rrd filter --drop-entity``), for sharing under a landmarks-only agreement. A session
that is still running is exported as a consistent snapshot (sessions.snapshot): the recording
and every table cut at the same session time, which session.json records.
Everything is written into a temporary folder next to the target and moved into place
at the end; an existing target is never overwritten.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from sessions import entities as E
from sessions.files import PRIVATE_FILE_MODE, DiskFullError, check_output_folder, disk_full_message, is_disk_full
from sessions.recovery import RecoveryError, run_rerun
from sessions.snapshot import OpenedRecording, open_recording
from sessions.storage import StorageError, Store, ensure_writable_dir

FORMATS = ("csv", "parquet")


@dataclass(frozen=True)
class Exported:
    """What an export wrote, and whether it is a snapshot of a running session."""

    files: list[Path]
    snapshot_s: float | None  # [s] session time a running session was cut at; None: the whole session
    message: str  # "" for a whole session, else what the snapshot holds


def _step_rows(store: Store, session_id: str, opened: OpenedRecording | None) -> list[dict[str, Any]]:
    rows = []
    for step in store.steps(session_id):
        if opened is not None and not opened.keeps(step.time_s):
            continue
        row = asdict(step)
        row["predicted_observation"] = json.dumps(list(row["predicted_observation"]))
        row["core_test_predictions"] = json.dumps(row["core_test_predictions"], sort_keys=True)
        row["frame_labels"] = json.dumps(list(row["frame_labels"]))
        row["prediction_error"] = step.prediction_error
        rows.append(row)
    return rows


def _write_table(rows: list[dict[str, Any]], path: Path, fmt: str) -> None:
    table = pa.Table.from_pylist(rows) if rows else pa.table({})
    if fmt == "csv":
        pa_csv.write_csv(table, path)
    else:
        pq.write_table(table, path)


def export_session(store: Store, session_id: str, out_dir: Path, fmt: str = "csv", no_video: bool = False) -> Exported:
    """Write the session's tables and recording to ``out_dir`` (must not exist)."""
    if fmt not in FORMATS:
        raise StorageError(f"export format {fmt!r} unknown; use {', '.join(FORMATS)}")
    row = store.session(session_id)
    out_dir = Path(out_dir)
    if out_dir.exists():
        raise StorageError(f"export folder {out_dir} already exists; choose another with -o")
    check_output_folder(out_dir, "-o")
    ensure_writable_dir(out_dir.parent)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        opened = None
        if row.recording_path and Path(row.recording_path).is_file():
            opened = open_recording(store, session_id, workdir=staging)
        cut = opened if opened is not None and opened.snapshot else None
        tables = {
            "steps": _step_rows(store, session_id, cut),
            "phases": store.phases(session_id),
            "transitions": [t for t in store.transitions(session_id) if cut is None or cut.keeps(t["time_s"])],
            "surveys": store.surveys(session_id),
            "notes": [n for n in store.notes(session_id) if cut is None or cut.keeps(n["time_s"])],
        }
        for name, rows in tables.items():
            _write_table(rows, staging / f"{name}.{fmt}", fmt)
        snapshot_s = None if cut is None else cut.cut_s
        meta = asdict(row) | {"exported_without_video": no_video, "snapshot_of_running_session": cut is not None,
                              "snapshot_time_s": snapshot_s}
        (staging / "session.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
        if opened is not None:
            target = staging / "recording.rrd"
            if no_video:
                result = run_rerun(["rrd", "filter", "--drop-entity", f"/{E.CAMERA_IMAGE}", str(opened.path),
                                    "-o", str(target)])
                if result.returncode != 0:
                    raise RecoveryError(f"{row.recording_path}: rerun rrd filter failed")
            elif opened.snapshot:
                os.replace(opened.path, target)
            else:
                shutil.copyfile(opened.path, target)
            if opened.snapshot and opened.path.exists():
                opened.path.unlink()
        for written in staging.iterdir():  # participant data: private (sessions.files)
            os.chmod(written, PRIVATE_FILE_MODE)
        os.replace(staging, out_dir)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        if is_disk_full(error, out_dir.parent):
            raise DiskFullError(disk_full_message(out_dir.parent, f"the export to {out_dir} was not written")) from None
        raise StorageError(f"export to {out_dir}: {error.strerror or error}") from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    message = "" if cut is None else f"{cut.message}; the tables are cut at the same time"
    return Exported(sorted(out_dir.iterdir()), snapshot_s, message)
