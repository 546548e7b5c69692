"""Run one bad-input case against a prepared workspace and judge it.

A case passes when the command exits with status 2, writes exactly one line to stderr (no
traceback, no native-library lines), changes nothing in the workspace (files' bytes and the
database's content; a new file anywhere counts) and ends within the timeout. The workspace
holds a data folder with one completed session and good input files of every kind, so that
each case is wrong in one way only.

``run_in_process`` calls ``app.cli.main`` on a worker thread (fast: the suite's way);
``run_in_subprocess`` starts ``python -m app.cli`` (what a user sees: the benchmark's way).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import threading
import time
import urllib.parse
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DB_NAME = "shadowpsr.sqlite"
TIMEOUT_S = 60.0

MODEL_POMDP = """\
# Two states that repeat [0 0] or [1 1] (the shape of the paper's Fig. 2)
discount: 0.95
values: reward
states: same differ
actions: copy other
observations: match mismatch
start: 0.5 0.5
T: copy
0.9 0.1
0.6 0.4
T: other
0.3 0.7
0.1 0.9
O: * : same : match 0.9
O: * : same : mismatch 0.1
O: * : differ : match 0.2
O: * : differ : mismatch 0.8
"""


@dataclass(frozen=True)
class Outcome:
    """What one case did."""

    status: int | None  # None: it did not end within the timeout
    stderr: str
    changed: list[str]
    seconds: float

    @property
    def stderr_lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]

    def problems(self) -> list[str]:
        """Why the case is not handled (empty: handled)."""
        found = []
        if self.status is None:
            found.append(f"no exit within {TIMEOUT_S:.0f} s")
        elif self.status != 2:
            found.append(f"exit {self.status}")
        if "Traceback" in self.stderr:
            found.append("traceback")
        if len(self.stderr_lines) != 1:
            found.append(f"{len(self.stderr_lines)} lines on stderr")
        if self.changed:
            found.append("changed " + ", ".join(self.changed[:3]))
        return found


# ---- the workspace ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Workspace:
    root: Path
    session_id: str
    busy_port: int

    def fields(self) -> dict[str, str]:
        r = self.root
        return {"ws": str(r), "data": str(r / "data"), "sid": self.session_id, "model": str(r / "model.POMDP"),
                "seq": str(r / "seq.csv"), "pairs": str(r / "pairs.csv"), "labels": str(r / "labels.csv"),
                "calib": str(r / "calib.json"), "clip": str(r / "clip.avi"), "busy_port": str(self.busy_port)}


def _write_bad_files(root: Path) -> None:
    """Files that are wrong in one way each (the cases name them)."""
    (root / "empty.txt").write_bytes(b"")
    (root / "garbage.bin").write_bytes(bytes(range(256)) * 64)
    (root / "afile").write_text("a regular file, not a folder\n")
    (root / "folder").mkdir()
    (root / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (root / "notjson.json").write_text("{ this is not json")
    (root / "wrongformat.json").write_text('{"format": "something-else", "version": 1}')
    (root / "bigfield.csv").write_text("x,y\n" + "N" * 200_000 + ",Nod\n")
    (root / "nul.csv").write_bytes(b"x,y\nNod,\x00Talk\n")
    (root / "badheader.csv").write_text("a,b\nNod,Talk\n")
    (root / "badbehaviour.csv").write_text("x,y\nNod,Dance\n")
    (root / "threefields.csv").write_text("x,y\nNod,Talk,None\n")
    (root / "headeronly.csv").write_text("x,y\n")
    (root / "latin1.csv").write_bytes("x,y\nNod,Talk\u00e9\n".encode("latin-1"))
    (root / "seq-header.csv").write_text("act,obs\ncopy,match\n")
    (root / "seq-unknown.csv").write_text("action,observation\ncopy,match\nfly,match\n")
    (root / "seq-fields.csv").write_text("action,observation\ncopy\n")
    (root / "seq-empty.csv").write_text("action,observation\n")
    (root / "bigfield-seq.csv").write_text("action,observation\n" + "c" * 200_000 + ",match\n")
    (root / "states-bomb.POMDP").write_text(MODEL_POMDP.replace("states: same differ", "states: 100000"))
    (root / "states-huge.POMDP").write_text(MODEL_POMDP.replace("states: same differ", "states: 99999999999999999999"))
    (root / "rows.POMDP").write_text(MODEL_POMDP.replace("0.9 0.1\n0.6 0.4", "0.9 0.3\n0.6 0.4"))
    (root / "truncated.POMDP").write_text(MODEL_POMDP[:120])
    (root / "labels-bad.csv").write_text("start_frame,end_frame,gesture\n0,30,Dance\n")
    (root / "labels-huge.csv").write_text("start_frame,end_frame,gesture\n0,1000000000000,Nod\n")
    (root / "labels-overlap.csv").write_text("start_frame,end_frame,gesture\n0,30,Nod\n10,40,Talk\n")
    (root / "labels-backwards.csv").write_text("start_frame,end_frame,gesture\n30,0,Nod\n")
    (root / "labels-header.csv").write_text("from,to,what\n0,30,Nod\n")
    (root / "bad.urdf").write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
                                   '<child link="b"/></joint></robot>')
    (root / "notxml.urdf").write_text("not xml at all")
    clip = (root / "clip.avi").read_bytes() if (root / "clip.avi").exists() else b""
    (root / "truncated.avi").write_bytes(clip[: len(clip) // 3])
    (root / "fake.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(2000))


def _labels(path: Path) -> None:
    path.write_text("start_frame,end_frame,gesture\n0,30,Nod\n30,60,Talk\n60,90,None\n")


def _quiet_main(args: list[str]) -> int:
    from app.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status = main(args)
    if status != 0:
        raise RuntimeError(f"preparing the workspace: {' '.join(args)} exited {status}")
    return status


def build_workspace(root: Path) -> Workspace:
    """Good inputs of every kind (made with shadowpsr itself), then the bad files."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "model.POMDP").write_text(MODEL_POMDP)
    _quiet_main(["psr", "sample", str(root / "model.POMDP"), "--steps", "300", "--seed", "1", "-o", str(root / "seq.csv")])
    (root / "pairs.csv").write_text("x,y\n" + "".join(f"{('Nod', 'Talk', 'None')[i % 3]},{('Nod', 'Talk', 'None')[(i // 4) % 3]}\n"
                                                      for i in range(120)))
    _labels(root / "labels.csv")
    _quiet_main(["render", "--seed", "4", "--timeline", str(root / "labels.csv"), "-o", str(root / "clip.avi"),
                 "--truth", str(root / "truth.csv"), "--width", "320", "--height", "240"])
    _quiet_main(["calibrate", "synthetic:4", "--labels", str(root / "labels.csv"), "-o", str(root / "calib.json")])
    _quiet_main(["session", "run", "--headless", "--phase-seconds", "2", "--sensing", "behaviour", "--consent", "no-video",
                 "--data-dir", str(root / "data")])
    with sqlite3.connect(root / "data" / DB_NAME) as db:
        session_id = str(db.execute("SELECT session_id FROM sessions").fetchone()[0])
    _write_bad_files(root)
    _write_bad_data_folders(root, session_id)
    return Workspace(root, session_id, 0)


def _write_bad_data_folders(root: Path, session_id: str) -> None:
    """Data folders that are wrong in one way each."""
    data = root / "data"
    (root / "junk-db").mkdir()
    (root / "junk-db" / DB_NAME).write_bytes(b"not a database at all " * 200)
    for name in ("newer-db", "odd#dir", "odd?dir"):
        shutil.copytree(data, root / name)
        with contextlib.closing(sqlite3.connect(root / name / DB_NAME)) as db:
            db.execute("PRAGMA user_version = 999")
            db.commit()
    recording = Path("recordings") / f"{session_id}.rrd"
    for name in ("norec-data", "cutrec-data", "junkrec-data", "live-data"):
        shutil.copytree(data, root / name)
    (root / "norec-data" / recording).unlink()
    cut = root / "cutrec-data" / recording
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    (root / "junkrec-data" / recording).write_bytes(b"RRF2 but not really" * 100)
    with contextlib.closing(sqlite3.connect(root / "live-data" / DB_NAME)) as db:
        db.execute("UPDATE sessions SET status='running', ended_wall=NULL")
        db.commit()


@contextlib.contextmanager
def live_session(workspace: Workspace) -> Iterator[None]:
    """Hold the OS lock of the session in ``live-data`` (marked running): it is live."""
    from sessions.liveness import SessionLock

    with SessionLock(workspace.root / "live-data", workspace.session_id):
        yield


@contextlib.contextmanager
def busy_port() -> Iterator[int]:
    """A loopback port some other program listens on."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        yield int(listener.getsockname()[1])


def copy_workspace(prepared: Workspace, root: Path, port: int) -> Workspace:
    shutil.copytree(prepared.root, root, symlinks=True)
    return Workspace(root, prepared.session_id, port)


_HASHES: dict[tuple[str, int, int, int], str] = {}


def _file_hash(path: Path) -> str:
    """A file's SHA-256, remembered by (path, inode, size, mtime) so unchanged files are read once."""
    info = path.stat()
    key = (str(path), info.st_ino, info.st_size, info.st_mtime_ns)
    if key not in _HASHES:
        _HASHES[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _HASHES[key]


def digest(root: Path) -> dict[str, str]:
    """Every file's bytes (the database by its content; -wal/-shm, which SQLite makes and
    removes, are left out), and every folder (an empty new one counts)."""
    found: dict[str, str] = {}
    for path in sorted(root.rglob("*")):
        name = str(path.relative_to(root))
        if path.name.endswith(("-wal", "-shm")):
            continue
        if path.is_dir():
            found[name] = "folder"
        elif path.name == DB_NAME:
            try:
                uri = "file:" + urllib.parse.quote(str(path)) + "?mode=ro"
                with contextlib.closing(sqlite3.connect(uri, uri=True)) as db:
                    dump = "\n".join(db.iterdump()) + str(db.execute("PRAGMA user_version").fetchone())
                found[name] = hashlib.sha256(dump.encode()).hexdigest()
            except sqlite3.DatabaseError:  # not a database: its bytes
                found[name] = _file_hash(path)
        elif path.is_file():
            found[name] = _file_hash(path)
    return found


def changes(before: dict[str, str], after: dict[str, str]) -> list[str]:
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


# ---- running a case ----------------------------------------------------------------------------

def expand(argv: tuple[str, ...], workspace: Workspace) -> list[str]:
    fields = workspace.fields()
    return [arg.format(**fields) for arg in argv]


def _environment(workspace: Workspace) -> dict[str, str]:
    home = workspace.root.parent / f"{workspace.root.name}-home"  # the rerun CLI keeps its settings there
    return {"HOME": str(home), "SHADOWPSR_DATA": str(workspace.root / "default-data"), "MPLBACKEND": "Agg",
            "XDG_CONFIG_HOME": str(home / ".config"), "XDG_CACHE_HOME": str(home / ".cache")}


def run_in_subprocess(argv: list[str], workspace: Workspace, stdin: str | None) -> Outcome:
    before = digest(workspace.root)
    env = dict(os.environ, **_environment(workspace), PYTHONPATH=str(ROOT))
    started = time.monotonic()
    try:
        result = subprocess.run([sys.executable, "-m", "app.cli", *argv], cwd=workspace.root, env=env, capture_output=True,
                                text=True, input=stdin if stdin is not None else "", timeout=TIMEOUT_S)
        status, stderr = result.returncode, result.stderr
    except subprocess.TimeoutExpired as expired:
        status = None
        stderr = expired.stderr.decode(errors="replace") if isinstance(expired.stderr, bytes) else (expired.stderr or "")
    seconds = time.monotonic() - started
    return Outcome(status, stderr, changes(before, digest(workspace.root)), seconds)


def run_in_process(argv: list[str], workspace: Workspace, stdin: str | None, capfd: object) -> Outcome:
    """``app.cli.main`` on a worker thread; ``capfd`` (pytest's) captures file descriptors 1 and 2,
    so native libraries' lines count as well."""
    from app.cli import main

    before = digest(workspace.root)
    result: dict[str, int] = {}
    old_cwd, old_stdin = os.getcwd(), sys.stdin
    old_env = {key: os.environ.get(key) for key in _environment(workspace)}
    os.environ.update(_environment(workspace))
    os.chdir(workspace.root)
    sys.stdin = io.StringIO(stdin or "")
    started = time.monotonic()
    try:
        def call() -> None:
            try:
                result["status"] = main(argv)
            except SystemExit as stop:  # argparse's usage errors
                result["status"] = stop.code if isinstance(stop.code, int) else 1

        worker = threading.Thread(target=call, daemon=True)
        worker.start()
        worker.join(TIMEOUT_S)
    finally:
        sys.stdin = old_stdin
        os.chdir(old_cwd)
        for key, value in old_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    seconds = time.monotonic() - started
    captured = capfd.readouterr()  # type: ignore[attr-defined]
    status = result.get("status") if not worker.is_alive() else None
    if not worker.is_alive() and "status" not in result:
        status = 1  # the worker died of an exception: its traceback is on stderr
    return Outcome(status, captured.err, changes(before, digest(workspace.root)), seconds)
