"""Export one session as tables (CSV or Parquet via pyarrow) plus its recording.

The output folder gets steps, phases, transitions and surveys tables, session.json, and a
copy of the .rrd; with ``no_video`` the copy has the camera frames removed
(``rerun rrd filter --drop-entity``), for sharing under a landmarks-only agreement.
Everything is written into a temporary folder next to the target and moved into place
at the end; an existing target is never overwritten.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from sessions import entities as E
from sessions.files import PRIVATE_FILE_MODE, DiskFullError, check_output_folder, disk_full_message, is_disk_full
from sessions.recovery import RecoveryError, run_rerun
from sessions.storage import StorageError, Store, ensure_writable_dir

FORMATS = ("csv", "parquet")


def _step_rows(store: Store, session_id: str) -> list[dict[str, Any]]:
    rows = []
    for step in store.steps(session_id):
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


def export_session(store: Store, session_id: str, out_dir: Path, fmt: str = "csv", no_video: bool = False) -> list[Path]:
    """Write the session's tables and recording to ``out_dir`` (must not exist); returns the files."""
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
        tables = {
            "steps": _step_rows(store, session_id),
            "phases": store.phases(session_id),
            "transitions": store.transitions(session_id),
            "surveys": store.surveys(session_id),
        }
        for name, rows in tables.items():
            _write_table(rows, staging / f"{name}.{fmt}", fmt)
        meta = asdict(row) | {"exported_without_video": no_video}
        (staging / "session.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
        if row.recording_path and Path(row.recording_path).is_file():
            target = staging / "recording.rrd"
            if no_video:
                result = run_rerun(["rrd", "filter", "--drop-entity", f"/{E.CAMERA_IMAGE}", row.recording_path,
                                     "-o", str(target)])
                if result.returncode != 0:
                    raise RecoveryError(f"{row.recording_path}: rerun rrd filter failed")
            else:
                shutil.copyfile(row.recording_path, target)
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
    return sorted(out_dir.iterdir())
