"""Faults a study meets, on real processes, a real SQLite file and real Rerun recordings:

1. kill -9 at random moments, while the phase runs or while the participant fills in the
   terminal survey (a real participant: the command waits on stdin);
2. two sessions at once into one data folder, one of them killed mid-phase while the other
   runs on (a command in between must recover the dead one and leave the live one alone);
3. the disk filling mid-phase, to below the low-water mark and to the last block, on a small
   tmpfs mounted here (or, where mounting is not allowed, a file-size limit, RLIMIT_FSIZE,
   which makes writes fail with EFBIG instead: said in the output).

Afterwards the database must pass ``PRAGMA integrity_check``, every recording
``rerun rrd verify`` (after the next command's recovery), at most 0.5 s of the session may be
lost (session clock at the kill or at the end the full disk forced, minus the last time kept
in the database / in the recording), and no command may crash (no traceback, exit 0 or the
one-line exit 2). Prints one line per trial and a summary; exit status 1 if a goal is missed.

    python benchmarks/study_faults.py [--kills 6] [--seed S] [--sensing behaviour|pixels]

Figures on a loaded machine are indicative (the kill moment is measured on the wall clock).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sessions.recovery import max_time_s, verify_recording  # noqa: E402
from sessions.storage import DB_NAME, Store  # noqa: E402

GOAL_LOSS_S = 0.5
PHASE_S = 8.0


@dataclass
class Report:
    losses: list[float] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    commands: int = 0
    recordings: int = 0

    def check(self, ok: bool, what: str) -> None:
        if not ok:
            self.problems.append(what)
            print(f"  PROBLEM: {what}", flush=True)


def _env(home: Path) -> dict[str, str]:
    return dict(os.environ, HOME=str(home), PYTHONPATH=str(ROOT), RERUN_ANALYTICS="false")


def _start(args: list[str], home: Path, limit_bytes: int | None = None) -> subprocess.Popen[str]:
    def limit() -> None:  # the RLIMIT_FSIZE stand-in for a full disk
        import resource

        if limit_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], cwd=ROOT, env=_env(home), stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=limit if limit_bytes is not None else None)


def command(args: list[str], home: Path, report: Report, stdin: str = "") -> subprocess.CompletedProcess[str]:
    """A later command: it must not crash (exit 0, or 2 with one line)."""
    result = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, env=_env(home), capture_output=True,
                            text=True, input=stdin, timeout=300)
    report.commands += 1
    crashed = "Traceback" in result.stderr or result.returncode not in (0, 2)
    report.check(not crashed, f"`{' '.join(args[:3])}` crashed (exit {result.returncode}): {result.stderr[-300:]}")
    if result.returncode == 2:
        report.check(result.stderr.strip().count("\n") == 0, f"`{' '.join(args[:3])}`: more than one error line")
    return result


def _steps(data: Path, session_id: str | None = None) -> int:
    try:
        with contextlib.closing(sqlite3.connect(data / DB_NAME, timeout=30)) as db:
            where, params = ("WHERE session_id=?", (session_id,)) if session_id else ("", ())
            return int(db.execute(f"SELECT COUNT(*) FROM steps {where}", params).fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def _wait_steps(data: Path, n: int, process: subprocess.Popen[str], timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    while _steps(data) < n:
        if process.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"the session did not start: {process.stderr.read() if process.stderr else ''}")
        time.sleep(0.05)


class ClockWatch:
    """Polls the newest stored step of a session every 20 ms: the session clock at a wall time is
    then (wall time) - min(wall - newest step time) over the last 3 s of polls. A step is stored
    within the commit interval of being made, and right after a commit the gap is nearly the true
    offset, so the minimum is within about one poll of it; unlike an anchor at the phase's start
    it stays right when the session clock slips behind the wall clock on a busy machine (the
    pacer drops its schedule when it is more than five frames late)."""

    def __init__(self, data: Path, session_id: str | None = None) -> None:
        self.data, self.session_id = data, session_id
        self.samples: list[tuple[float, float]] = []  # (wall time [s], newest stored step time [s])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(0.02):
            try:
                with contextlib.closing(sqlite3.connect(self.data / DB_NAME, timeout=5)) as db:
                    where, params = ("WHERE session_id=?", (self.session_id,)) if self.session_id else ("", ())
                    newest = db.execute(f"SELECT MAX(time_s) FROM steps {where}", params).fetchone()[0]
            except sqlite3.Error:
                continue
            if newest is not None:
                self.samples.append((time.time(), float(newest)))

    def clock_at(self, wall: float) -> float:
        self._stop.set()
        self._thread.join()
        recent = [(w, t) for w, t in self.samples if wall - 3.0 <= w <= wall]
        return wall - min(w - t for w, t in recent)


def integrity(data: Path, report: Report) -> None:
    with contextlib.closing(sqlite3.connect(data / DB_NAME)) as db:
        result = db.execute("PRAGMA integrity_check").fetchone()[0]
    report.check(result == "ok", f"{data}: integrity_check says {result}")


def verify_all(data: Path, report: Report) -> None:
    store = Store(data)
    for row in store.sessions():
        if row.recording_path and Path(row.recording_path).is_file():
            ok, message = verify_recording(row.recording_path)
            report.recordings += 1
            report.check(ok, f"{row.session_id}: rrd verify: {message}")
    store.close()


def _clock_at(data: Path, session_id: str, wall: float) -> float:
    """[s] the session clock at wall time ``wall`` during the phase running then."""
    store = Store(data)
    starts = [t for t in store.transitions(session_id) if t["event"] in ("start_phase", "resume") and t["wall_time"] <= wall]
    store.close()
    start = starts[-1]
    return wall - (start["wall_time"] - start["time_s"])


def loss(data: Path, session_id: str, clock_s: float, report: Report, label: str) -> None:
    """What the session had produced by ``clock_s`` and did not keep: the last step due by then
    (steps every 1 / step rate) minus the last step stored, the last frame due (camera rate)
    minus the last time in the recording."""
    import math

    store = Store(data)
    row = store.session(session_id)
    kept_db = store.last_step_time(session_id) or 0.0
    store.close()
    kept_rec = (max_time_s(row.recording_path) or 0.0) if row.recording_path else 0.0
    step_rate, frame_rate = float(row.config["step_rate_hz"]), float(row.config["frame_rate_hz"])
    due_step = math.floor(clock_s * step_rate + 1e-6) / step_rate
    due_frame = math.floor(clock_s * frame_rate + 1e-6) / frame_rate
    lost_db, lost_rec = max(0.0, due_step - kept_db), max(0.0, due_frame - kept_rec)
    lost = max(lost_db, lost_rec)
    report.losses.append(lost)
    report.check(lost <= GOAL_LOSS_S, f"{label}: lost {lost:.3f} s")
    print(f"  {label}: session clock {clock_s:.2f} s; kept {kept_db:.2f} s of steps (lost {lost_db:.3f} s), "
          f"{kept_rec:.2f} s in the recording (lost {lost_rec:.3f} s)", flush=True)


# ---- 1. kills -----------------------------------------------------------------------------------

def kill_trial(i: int, folder: Path, home: Path, sensing: str, rng: random.Random, report: Report) -> None:
    data = folder / f"kill-{i}"
    run = _start(["session", "run", "--participant", f"K{i:02d}", "--headless", "--speed", "realtime", "--phase-seconds",
                  str(PHASE_S), "--sensing", sensing, "--consent", "no-video", "--data-dir", str(data)], home)
    try:
        _wait_steps(data, 1, run)
        watch = ClockWatch(data)
        # past PHASE_S the survey waits on stdin; the second trial always kills there
        wait = rng.uniform(PHASE_S + 1.0, PHASE_S + 4.0) if i == 1 else rng.uniform(0.5, PHASE_S + 4.0)
        time.sleep(wait)
        killed_at = time.time()
        os.kill(run.pid, signal.SIGKILL)
        run.communicate(timeout=30)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    store = Store(data)
    (row,) = store.sessions()
    state = store.transitions(row.session_id)[-1]["to_state"]
    store.close()
    where = "in the survey" if state == "survey" else "mid-phase"
    print(f"kill {i + 1}: {wait:.2f} s after the first step ({where})", flush=True)
    result = command(["sessions", "list", "--data-dir", str(data)], home, report)
    report.check(f"recovered session {row.session_id}" in result.stderr, f"kill {i + 1}: not recovered")
    integrity(data, report)
    verify_all(data, report)
    clock = watch.clock_at(killed_at)
    if where == "mid-phase":
        anchored = _clock_at(data, row.session_id, killed_at)
        print(f"  kill {i + 1}: session clock at the kill {clock:.2f} s (anchored at the phase's start: {anchored:.2f} s)",
              flush=True)
        loss(data, row.session_id, clock, report, f"kill {i + 1}")
    else:
        store = Store(data)
        expected = int(PHASE_S * float(store.session(row.session_id).config["step_rate_hz"]))  # the whole phase
        kept = store.step_count(row.session_id)
        store.close()
        report.check(kept == expected, f"kill {i + 1}: {kept} steps kept of {expected}")
        report.losses.append(0.0)
        print(f"  kill {i + 1}: the phase had ended ({kept} steps kept, lost 0 s); resuming the survey", flush=True)
        resumed = command(["session", "resume", row.session_id, "--headless", "--data-dir", str(data)], home, report,
                          stdin="4\n4\nkept on\n" * 2)
        report.check(resumed.returncode == 0 and "completed" in resumed.stdout, f"kill {i + 1}: resume did not complete")
        integrity(data, report)
        verify_all(data, report)


# ---- 2. two at once -----------------------------------------------------------------------------

def two_at_once(folder: Path, home: Path, sensing: str, rng: random.Random, report: Report) -> None:
    data = folder / "two"
    args = ["session", "run", "--headless", "--speed", "realtime", "--phase-seconds", str(PHASE_S), "--sensing", sensing,
            "--consent", "no-video", "--data-dir", str(data)]
    runs = [_start(args, home), _start(args, home)]
    try:
        deadline = time.monotonic() + 180
        while True:  # both phases running
            store = Store(data) if (data / DB_NAME).exists() else None
            counts = [store.step_count(r.session_id) for r in store.sessions()] if store else []
            if store:
                store.close()
            if len(counts) == 2 and min(counts) >= 2:
                break
            if time.monotonic() > deadline or any(r.poll() is not None for r in runs):
                raise SystemExit("two at once: the sessions did not start")
            time.sleep(0.1)
        victim = runs[1]
        store = Store(data)
        victim_id = next(r.session_id for r in store.sessions() if r.pid == victim.pid)
        store.close()
        watch = ClockWatch(data, victim_id)
        time.sleep(rng.uniform(0.5, 3.0))
        killed_at = time.time()
        os.kill(victim.pid, signal.SIGKILL)
        victim.communicate(timeout=30)
        listed = command(["sessions", "list", "--data-dir", str(data)], home, report)  # while the other runs
        survivor_out, survivor_err = runs[0].communicate(timeout=300)
    finally:
        for run in runs:
            if run.poll() is None:
                run.kill()
                run.communicate()
    report.check(runs[0].returncode == 0 and "Traceback" not in survivor_err, f"two at once: the survivor failed: {survivor_err[-300:]}")
    store = Store(data)
    rows = store.sessions()
    store.close()
    ids = sorted(r.participant_id for r in rows)
    ordinals = sorted(r.ordinal for r in rows)
    statuses = sorted(r.status for r in rows)
    print(f"two at once: participants {ids} (ordinals {ordinals}), statuses {statuses}", flush=True)
    report.check(len(set(ids)) == 2 and len(set(ordinals)) == 2, "two at once: a participant ID or ordinal was shared")
    report.check(statuses == ["completed", "interrupted"], f"two at once: statuses {statuses}")
    report.check(listed.stderr.count("recovered session") == 1, "two at once: `sessions list` did not recover exactly the dead one")
    integrity(data, report)
    verify_all(data, report)
    dead = next(r for r in rows if r.status == "interrupted")
    report.check(dead.session_id == victim_id, "two at once: another session than the killed one was marked interrupted")
    loss(data, dead.session_id, watch.clock_at(killed_at), report, "two at once, the killed one")
    alive = next(r for r in rows if r.status == "completed")
    expected = 2 * int(PHASE_S * float(alive.config["step_rate_hz"]))
    report.check(_steps(data, alive.session_id) == expected, "two at once: the survivor lost steps")
    del survivor_out


# ---- 3. a full disk -----------------------------------------------------------------------------

def _mount_tmpfs(mount_point: Path, size_mb: int) -> bool:
    mount_point.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(mount_point)],
                          capture_output=True).returncode == 0


def _fill(folder: Path, leave_bytes: int) -> None:
    free = shutil.disk_usage(folder).free
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        if free > leave_bytes:
            os.posix_fallocate(fd, 0, free - leave_bytes)
    except OSError:
        pass
    finally:
        os.close(fd)
    if leave_bytes == 0:
        try:
            with open(folder / "filler-rest", "wb") as rest:
                while True:
                    rest.write(b"\0" * 4096)
                    rest.flush()
        except OSError:
            pass


def disk_trial(label: str, mount_point: Path | None, folder: Path, home: Path, sensing: str, leave_bytes: int,
               rng: random.Random, report: Report) -> None:
    base = mount_point if mount_point is not None else folder
    data = base / f"disk-{label}"
    limit = None
    if mount_point is None:  # RLIMIT_FSIZE: no file of the session may grow past this
        limit = 600_000 if leave_bytes else 300_000
    run = _start(["session", "run", "--headless", "--speed", "realtime", "--phase-seconds", "60", "--sensing", sensing,
                  "--consent", "no-video", "--data-dir", str(data)], home, limit_bytes=limit)
    try:
        _wait_steps(data, 4, run)
        time.sleep(rng.uniform(0.2, 2.0))
        if mount_point is not None:
            _fill(mount_point, leave_bytes)
        _, err = run.communicate(timeout=180)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    lines = [line for line in err.splitlines() if line.strip()]
    print(f"disk {label}: exit {run.returncode}: {lines[-1][:160] if lines else ''}", flush=True)
    report.check(run.returncode == 2 and len(lines) == 1 and "Traceback" not in err, f"disk {label}: not one line / exit 2")
    report.check("disk full" in err or "File too large" in err or "too large" in err, f"disk {label}: the message does not say so")
    command(["sessions", "list", "--data-dir", str(data)], home, report)  # with the disk still full
    integrity(data, report)
    for name in ("filler", "filler-rest"):
        (base / name).unlink(missing_ok=True)
    command(["sessions", "list", "--data-dir", str(data)], home, report)  # repairs what waited for room
    verify_all(data, report)
    store = Store(data)
    (row,) = store.sessions()
    end = store.transitions(row.session_id)[-1]
    store.close()
    report.check(row.status in ("aborted", "interrupted"), f"disk {label}: status {row.status}")
    loss(data, row.session_id, float(end["time_s"]), report, f"disk {label}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=6)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--sensing", default="behaviour", choices=("behaviour", "pixels"))
    args = parser.parse_args()
    seed = args.seed if args.seed is not None else random.randrange(2**31)
    rng = random.Random(seed)
    report = Report()
    print(f"seed {seed}; load average {Path('/proc/loadavg').read_text().split()[0]}", flush=True)
    with tempfile.TemporaryDirectory(prefix="shadowpsr-faults-") as tmp:
        folder, home = Path(tmp), Path(tmp) / "home"
        home.mkdir()
        for i in range(args.kills):
            kill_trial(i, folder, home, args.sensing, rng, report)
        two_at_once(folder, home, args.sensing, rng, report)
        mount_point = folder / "small-fs"
        mounted = _mount_tmpfs(mount_point, 48)
        print(f"full disk: {'a 48 MiB tmpfs' if mounted else 'RLIMIT_FSIZE (cannot mount a tmpfs here)'}", flush=True)
        try:
            disk_trial("below-low-water", mount_point if mounted else None, folder, home, args.sensing, 1 << 20, rng, report)
            disk_trial("to-the-last-block", mount_point if mounted else None, folder, home, args.sensing, 0, rng, report)
        finally:
            if mounted:
                subprocess.run(["umount", "-l", str(mount_point)], check=False)
    worst = max(report.losses) if report.losses else 0.0
    print(f"summary: worst loss {worst:.3f} s (goal <= {GOAL_LOSS_S} s) over {len(report.losses)} trials; "
          f"{report.recordings} recording checks, {report.commands} later commands; "
          f"{len(report.problems)} problems", flush=True)
    sys.exit(1 if report.problems else 0)


if __name__ == "__main__":
    main()
