"""Nothing lost: find sessions whose process died mid-run, repair their recording, mark them.

A running session has status ``running`` in the database with its PID, host and a heartbeat.
At the next start, a ``running`` session on this host whose PID is gone (or whose heartbeat
is older than ``STALE_HEARTBEAT_S``) was killed: its .rrd has no footer, so it is rewritten
with the SDK's ``rerun rrd optimize`` (which reads everything up to the last flush), checked
with ``rerun rrd verify``, and the session is marked ``interrupted``. The database already
holds everything committed up to the kill (commits at least every 0.5 s, WAL mode).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sessions.exceptions import SessionError
from sessions.storage import SessionRow, Store

STALE_HEARTBEAT_S = 120.0


class RecoveryError(SessionError):
    """A recording cannot be read, verified or repaired."""


def rerun_command() -> list[str]:
    """The rerun CLI shipped in the rerun-sdk wheel (on PATH, else ``python -m rerun``)."""
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun"]


def run_rerun(args: list[str], timeout_s: float = 120.0) -> subprocess.CompletedProcess[bytes]:
    env = dict(os.environ, RERUN_ANALYTICS="false")  # no first-run banner or telemetry from the CLI
    return subprocess.run(rerun_command() + args, capture_output=True, timeout=timeout_s, env=env, check=False)


def verify_recording(path: str | Path) -> tuple[bool, str]:
    """``rerun rrd verify``: (passed, the CLI's last line of output)."""
    path = Path(path)
    if not path.is_file():
        raise RecoveryError(f"{path}: recording not found")
    result = run_rerun(["rrd", "verify", str(path)])
    lines = (result.stdout + result.stderr).decode(errors="replace").strip().splitlines()
    message = lines[-1] if lines else ""
    return result.returncode == 0, message


def entity_row_counts(path: str | Path, static: bool = False) -> Counter[str]:
    """Rows per entity path (without the leading '/') read back with ``rerun.chunk.RrdReader``:
    the temporal rows, or with ``static=True`` the static ones (model, series names)."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise RecoveryError(f"{path}: recording not found")
    counts: Counter[str] = Counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" on a killed, not yet repaired file
            chunks = RrdReader(str(path)).stream().to_chunks()
        for chunk in chunks:
            if bool(chunk.is_static) == static:
                counts[str(chunk.entity_path).lstrip("/")] += int(chunk.num_rows)
    except Exception as error:  # the reader raises its own types on corrupt input
        raise RecoveryError(f"{path}: not a readable Rerun recording ({str(error).splitlines()[0][:200]})") from None
    return counts


def scalar_rows(path: str | Path, entity: str) -> list[np.ndarray]:
    """The rr.Scalars rows of one entity, in file order (each an array of that row's values)."""
    from rerun.chunk import RrdReader

    rows: list[np.ndarray] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = RrdReader(str(path)).stream().to_chunks()
    for chunk in chunks:
        if str(chunk.entity_path).lstrip("/") != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        name = next(n for n in batch.schema.names if n.endswith("Scalars:scalars"))
        rows += [np.asarray(v if v is not None else [], dtype=float) for v in batch.column(name).to_pylist()]
    return rows


def max_time_s(path: str | Path, timeline: str = "time") -> float | None:
    """The largest value of a duration timeline in the recording [s] (what survived a kill)."""
    from rerun.chunk import RrdReader

    latest: float | None = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = RrdReader(str(path)).stream().to_chunks()
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if timeline not in batch.schema.names:
            continue
        column = batch.column(timeline).cast("int64")  # duration [ns]
        values = [v for v in column.to_pylist() if v is not None]
        if values:
            latest = max(latest or 0.0, max(values) / 1e9)
    return latest


RRD_FOOTER_MAGIC = b"RRF2FOOT"  # a finished .rrd ends with its footer: this, then 4 bytes of version


def has_footer(path: str | Path) -> bool:
    """Whether the recording was finished (its writer closed it): a cheap look at its last bytes.
    Not a verification (``verify_recording`` is), just "closed or not"."""
    try:
        with open(path, "rb") as file:
            file.seek(0, os.SEEK_END)
            if file.tell() < 12:
                return False
            file.seek(-12, os.SEEK_END)
            return file.read(8) == RRD_FOOTER_MAGIC
    except OSError:
        return False


def optimize_recording(path: str | Path) -> Path:
    """Rewrite a recording with ``rerun rrd optimize`` (temp file, verified, then replace): repairs a
    footerless file of a killed process, and compacts the many small chunks of periodic flushes.

    The original is kept next to it as ``<name>.killed.rrd`` until the rewritten file verifies.
    """
    path = Path(path)
    if not path.is_file():
        raise RecoveryError(f"{path}: recording not found")
    repaired = path.with_name(path.stem + ".repairing.rrd")
    result = run_rerun(["rrd", "optimize", str(path), "-o", str(repaired)])
    if result.returncode != 0 or not repaired.is_file():
        repaired.unlink(missing_ok=True)
        tail = result.stderr.decode(errors="replace").strip().splitlines()
        raise RecoveryError(f"{path}: rerun rrd optimize failed ({tail[-1] if tail else result.returncode})")
    ok, message = verify_recording(repaired)
    if not ok:
        repaired.unlink(missing_ok=True)
        raise RecoveryError(f"{path}: the repaired recording does not verify ({message})")
    backup = path.with_name(path.stem + ".killed.rrd")
    os.replace(path, backup)
    os.replace(repaired, path)
    backup.unlink()
    return path


def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie (killed, not yet reaped) is dead for our purposes
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(") ")[-1][:1] != "Z"
    except OSError:
        return True


def is_dead(row: SessionRow, now: float | None = None) -> bool:
    """A 'running' session whose process is gone (this host) or whose heartbeat is stale."""
    now = time.time() if now is None else now
    if row.status != "running":
        return False
    if row.pid == os.getpid() and row.hostname == os.uname().nodename:
        return False
    if row.hostname == os.uname().nodename and not _pid_alive(row.pid):
        return True
    heartbeat = row.heartbeat_wall or row.started_wall
    return now - heartbeat > STALE_HEARTBEAT_S


def is_live(store: Store, session_id: str) -> bool:
    """The session is running in a process that is still alive (so its recording is still being
    written). On this host from the process itself (its PID); a session of another host is live
    while it is marked running."""
    row = store.session(session_id)
    if row.status != "running":
        return False
    return row.hostname != os.uname().nodename or _pid_alive(row.pid)


@dataclass(frozen=True)
class Recovered:
    """One interrupted session found and repaired at start-up."""

    session_id: str
    steps_kept: int
    last_step_time_s: float | None  # [s] session clock of the last stored step
    recording_repaired: bool
    recording_verified: bool
    message: str


def _record_interruption(store: Store, row: SessionRow) -> None:
    """A last transition "interrupted" at the last stored session time, for the record."""
    from sessions.protocol import Transition

    transitions = store.transitions(row.session_id)
    last = transitions[-1] if transitions else None
    store.add_transition(row.session_id, Transition(
        seq=len(transitions), event="interrupted", from_state=last["to_state"] if last else "created",
        to_state="interrupted", phase=last["phase"] if last else None,
        time_s=max(store.last_step_time(row.session_id) or 0.0, last["time_s"] if last else 0.0),
        wall_time=time.time(), detail=f"process {row.pid} on {row.hostname} ended without closing the session"))


def recover_interrupted(store: Store) -> list[Recovered]:
    """Find, repair and mark every killed session in ``store``; returns what was done."""
    recovered: list[Recovered] = []
    for row in store.sessions(status="running"):
        if not is_dead(row):
            continue
        repaired = verified = False
        message = "no recording"
        if row.recording_path and Path(row.recording_path).is_file():
            try:
                optimize_recording(row.recording_path)
                repaired = verified = True
                message = "recording repaired and verified"
            except RecoveryError as error:
                message = str(error)
        _record_interruption(store, row)
        store.set_status(row.session_id, "interrupted")
        recovered.append(Recovered(row.session_id, store.step_count(row.session_id),
                                   store.last_step_time(row.session_id), repaired, verified, message))
    return recovered
