"""kill -9 a real-time session at a random moment, recover it, and measure what was lost
(goal: at most 0.5 s of the session, in the recording and in the database) and that the
repaired recording passes ``rerun rrd verify``.

Each trial starts ``shadowpsr session run --headless --speed realtime`` in a subprocess,
waits a random 2-8 s after the first step is committed, sends SIGKILL, then runs the
start-up recovery (sessions.recovery.recover_interrupted). Lost time = the session clock at
the kill (wall time since the phase started, from the stored start_phase transition) minus
the last session time kept in the repaired recording / in the database. Figures taken on a
loaded machine are indicative.

    python benchmarks/study_kill_recovery.py [--trials 3] [--sensing auto|pixels|behaviour]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sessions.recovery import max_time_s, recover_interrupted, verify_recording
from sessions.storage import DB_NAME, Store


def _steps_committed(db_path: Path) -> int:
    if not db_path.exists():
        return 0
    try:
        with sqlite3.connect(db_path) as db:
            return int(db.execute("SELECT COUNT(*) FROM steps").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def trial(data_dir: Path, sensing: str, rng: random.Random) -> dict[str, float]:
    command = [sys.executable, "-m", "app.cli", "session", "run", "--headless", "--speed", "realtime",
               "--phase-seconds", "120", "--sensing", sensing, "--data-dir", str(data_dir)]
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while _steps_committed(data_dir / DB_NAME) == 0:
            if child.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the session did not start")
            time.sleep(0.05)
        wait = rng.uniform(2.0, 8.0)
        time.sleep(wait)
        killed_at = time.time()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    store = Store(data_dir)
    (row,) = store.sessions(status="running")
    start = next(t for t in store.transitions(row.session_id) if t["event"] == "start_phase")
    clock_at_kill = killed_at - (start["wall_time"] - start["time_s"])  # [s] session clock at the kill
    recovery_started = time.perf_counter()
    (recovered,) = recover_interrupted(store)
    recovery_s = time.perf_counter() - recovery_started
    ok, message = verify_recording(row.recording_path)
    kept_recording = max_time_s(row.recording_path) or 0.0
    kept_db = store.last_step_time(row.session_id) or 0.0
    store.close()
    return {"killed_after_s": clock_at_kill, "lost_recording_s": clock_at_kill - kept_recording,
            "lost_db_s": clock_at_kill - kept_db, "verified": float(ok and recovered.recording_verified),
            "steps_kept": recovered.steps_kept, "recovery_s": recovery_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--sensing", default="auto", choices=("auto", "pixels", "behaviour"))
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    results = []
    for i in range(args.trials):
        with tempfile.TemporaryDirectory() as folder:
            r = trial(Path(folder), args.sensing, rng)
        results.append(r)
        print(f"trial {i + 1}: killed {r['killed_after_s']:.2f} s into the phase; lost {r['lost_recording_s']:.3f} s of "
              f"recording, {r['lost_db_s']:.3f} s of database steps; {r['steps_kept']} steps kept; repaired recording "
              f"{'passes' if r['verified'] else 'FAILS'} rerun rrd verify (recovery {r['recovery_s']:.2f} s)", flush=True)
    worst = max(max(r["lost_recording_s"], r["lost_db_s"]) for r in results)
    print(f"worst loss over {len(results)} trials: {worst:.3f} s (goal <= 0.5 s); "
          f"all verified: {all(r['verified'] for r in results)}")


if __name__ == "__main__":
    main()
