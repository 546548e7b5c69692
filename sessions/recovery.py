"""Nothing lost: find sessions whose process died mid-run, repair their recording, mark them.

A running session's process holds the session's OS lock (sessions.liveness): a ``running``
row whose lock nobody holds was killed (its process is gone, whatever the clock says; a
session waiting in a survey for an hour is live). Recovery takes that lock itself, so it
never touches a live session and two commands starting at once never repair the same
file. The killed session's .rrd has no footer, so it is rewritten with the SDK's
``rerun rrd optimize`` (which reads everything up to the last flush), checked with
``rerun rrd verify``, and the session is marked ``interrupted``. The database already
holds everything committed up to the kill (commits at least every 0.5 s, WAL mode).
A recording that cannot be repaired now (the disk is full) is marked and repaired by a
later command, which says how much space it needs meanwhile.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sessions.exceptions import SessionError
from sessions.files import PRIVATE_FILE_MODE, DiskFullError, free_bytes, megabytes
from sessions.liveness import SessionBusyError, SessionLock, is_live, row_is_live
from sessions.storage import SessionRow, Store

__all__ = ["Recovered", "RecoveryError", "entity_row_counts", "has_footer", "is_live", "max_time_s",
           "merge_resumed", "optimize_recording", "recover_interrupted", "remove_leftovers", "rerun_command", "run_rerun",
           "scalar_rows", "verify_recording"]

REPAIR_HEADROOM_BYTES = 8 << 20  # [bytes] kept free beyond the repaired copy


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


def repair_space_needed(*paths: str | Path) -> int:
    """[bytes] free space a rewrite of ``paths`` needs: a full copy of the files, plus headroom."""
    return sum(Path(p).stat().st_size for p in paths if Path(p).is_file()) + REPAIR_HEADROOM_BYTES


def _rewrite(command: str, sources: list[Path], target: Path) -> Path:
    """``rerun rrd optimize|merge sources -o`` a private temporary beside ``target``, verified,
    then renamed over ``target`` at once. The temporary (``.<name>.<pid>.repairing.rrd``) is
    removed on any failure or interruption; one left by a killed process is removed by
    :func:`remove_leftovers`. Not enough free space for the copy is :class:`DiskFullError`,
    before anything is written."""
    needed = repair_space_needed(*sources)
    if free_bytes(target.parent) < needed:
        raise DiskFullError(f"disk full under {target.parent}: repairing {target.name} needs {megabytes(needed)} free "
                            f"({megabytes(free_bytes(target.parent))} free)")
    descriptor, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.{os.getpid()}.", suffix=".repairing.rrd")
    os.close(descriptor)
    repaired = Path(name)
    try:
        result = run_rerun(["rrd", command, *map(str, sources), "-o", str(repaired)])
        if result.returncode != 0 or not repaired.is_file() or repaired.stat().st_size == 0:
            tail = result.stderr.decode(errors="replace").strip().splitlines()
            raise RecoveryError(f"{target}: rerun rrd {command} failed ({tail[-1] if tail else result.returncode})")
        ok, message = verify_recording(repaired)
        if not ok:
            raise RecoveryError(f"{target}: the repaired recording does not verify ({message})")
        os.chmod(repaired, PRIVATE_FILE_MODE)
        os.replace(repaired, target)  # atomic: the original stays until the verified copy replaces it
    finally:
        repaired.unlink(missing_ok=True)
    return target


def optimize_recording(path: str | Path) -> Path:
    """Rewrite a recording with ``rerun rrd optimize`` (see :func:`_rewrite`): repairs a
    footerless file of a killed process, and compacts the many small chunks of periodic flushes."""
    path = Path(path)
    if not path.is_file():
        raise RecoveryError(f"{path}: recording not found")
    return _rewrite("optimize", [path], path)


def resumed_part(recording: str | Path) -> Path:
    """Where a resumed session records the rest before it is merged into ``recording``."""
    recording = Path(recording)
    return recording.with_name(f".{recording.stem}.resumed.rrd")


def merge_resumed(recording: str | Path) -> bool:
    """Merge a resumed session's rest (:func:`resumed_part`, with or without its footer) into
    its recording (``rerun rrd merge``, one recording ID); False when there is no rest."""
    recording = Path(recording)
    part = resumed_part(recording)
    if not part.is_file():
        return False
    _rewrite("merge", [recording, part] if recording.is_file() else [part], recording)
    part.unlink()
    return True


def remove_leftovers(recordings: Path, session_id: str) -> list[Path]:
    """Temporary files of a dead session's repairs (``.ID.*.repairing.rrd``, older names too);
    an original an older version moved aside (``ID.killed.rrd``) is put back. Call holding
    the session's lock. Returns what was removed."""
    removed = []
    for candidate in list(recordings.glob(f".{session_id}.*.repairing.rrd")) + [recordings / f"{session_id}.repairing.rrd"]:
        if candidate.is_file():
            candidate.unlink()
            removed.append(candidate)
    backup, main = recordings / f"{session_id}.killed.rrd", recordings / f"{session_id}.rrd"
    if backup.is_file():
        if main.is_file():
            backup.unlink()
            removed.append(backup)
        else:
            os.replace(backup, main)
    return removed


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
    """Find, repair and mark every killed session in ``store`` (and repair recordings a full disk
    left without a footer); a live session is never touched. Returns what was done; what must
    wait for free space is returned too, with ``recording_verified`` False and the reason."""
    recovered: list[Recovered] = []
    for row in store.sessions():
        if row.status != "running" and not row.recording_needs_repair:
            continue
        if row_is_live(store.data_dir, row):
            continue
        try:
            lock = SessionLock(store.data_dir, row.session_id).acquire()
        except SessionBusyError:
            continue  # it came alive (resumed) or another command is recovering it
        except OSError as error:
            recovered.append(Recovered(row.session_id, store.step_count(row.session_id), None, False, False,
                                       f"not recovered: its lock cannot be taken ({error.strerror})"))
            continue
        try:
            recovered.append(_recover(store, store.session(row.session_id)))
        except DiskFullError as error:
            recovered.append(Recovered(row.session_id, store.step_count(row.session_id), None, False, False,
                                       f"not recovered yet: {error}"))
        finally:
            lock.release()
    return recovered


def _recover(store: Store, row: SessionRow) -> Recovered:
    """One dead session, its lock held: leftovers removed, recording repaired, row marked."""
    from sessions.session import RESERVE_NAME

    recording = Path(row.recording_path) if row.recording_path else None
    if recording is not None:
        remove_leftovers(recording.parent, row.session_id)
    (store.data_dir / RESERVE_NAME.format(session_id=row.session_id)).unlink(missing_ok=True)
    repaired = verified = False
    message = "no recording"
    if recording is not None and (recording.is_file() or resumed_part(recording).is_file()):
        try:
            if not merge_resumed(recording):
                optimize_recording(recording)
            repaired = verified = True
            message = "recording repaired and verified"
        except DiskFullError as error:
            message = f"recording not repaired yet: {error}"
        except RecoveryError as error:
            message = str(error)
    if row.status == "running":
        _record_interruption(store, row)
        store.set_status(row.session_id, "interrupted")
    waiting_for_space = message.startswith("recording not repaired yet")
    store.mark_recording(row.session_id, needs_repair=waiting_for_space)
    return Recovered(row.session_id, store.step_count(row.session_id), store.last_step_time(row.session_id),
                     repaired, verified, message)

