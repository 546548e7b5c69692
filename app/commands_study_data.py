"""``shadowpsr`` subcommands that read stored sessions: `sessions list|show|export`, `replay`,
`reanalyze`, `report`.

Each takes ``--data-dir`` (default $SHADOWPSR_DATA, else ~/.local/share/shadowpsr), first
recovers sessions killed mid-run (sessions.recovery; a live session is never touched), and
never creates a data folder or a database. Bad input - an unknown session ID, a corrupt
recording, a newer-schema database, an output folder that cannot be written - is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from app.data_options import data_dir_argument, open_store
from app.errors import CommandError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    many = subparsers.add_parser("sessions", help="list, show or export stored sessions")
    many_sub = many.add_subparsers(dest="sessions_command", metavar="SUBCOMMAND")
    many_sub.required = True
    p = many_sub.add_parser("list", help="every stored session")
    data_dir_argument(p)
    p.set_defaults(func=_sessions_list)
    p = many_sub.add_parser("show", help="one session: phases, transitions, surveys, steps")
    p.add_argument("session_id")
    data_dir_argument(p)
    p.set_defaults(func=_sessions_show)
    p = many_sub.add_parser("export", help="one session as tables (csv or parquet) and its recording")
    p.add_argument("session_id")
    p.add_argument("--format", default="csv", choices=("csv", "parquet"))
    p.add_argument("--no-video", action="store_true", help="leave the camera frames out of the exported recording")
    p.add_argument("-o", "--out", default=None, help="output folder (default: ./<session ID>-export)")
    data_dir_argument(p)
    p.set_defaults(func=_sessions_export)

    p = subparsers.add_parser("replay", help="open a session's recording in the Rerun viewer (the study in 3D on one timeline)",
                              description="Open the session in the Rerun viewer with the review layout: the arm in 3D with its "
                              "shadow, the camera with the overlay, the behaviour strip, the PSR, protocol events, surveys and "
                              "notes on the session's clock. The viewer's server listens on 127.0.0.1 only. A running session "
                              "is shown as a snapshot up to now.")
    p.add_argument("session_id")
    p.add_argument("--check", action="store_true",
                   help="instead: verify the recording and compare it row for row with what the database says happened")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead of opening the native one")
    p.add_argument("--port", type=int, default=9876, help="the viewer's gRPC port on 127.0.0.1 (default 9876)")
    p.add_argument("--web-port", type=int, default=9090, help="with --web: the web viewer's HTTP port on 127.0.0.1 (9090)")
    data_dir_argument(p)
    p.set_defaults(func=_replay)

    p = subparsers.add_parser("reanalyze", help="another learner over a session's recorded a/o stream (counterfactual)")
    p.add_argument("session_id")
    p.add_argument("--learner", default="gradient", choices=("gradient", "spectral", "naive"))
    p.add_argument("--max-length", type=int, default=2, help="longest initial core test (gradient)")
    p.add_argument("--discovery-at", type=float, default=0.5, help="fraction of each phase after which discovery runs (gradient; 0 = never)")
    p.add_argument("--out", default=None, help="folder for a Markdown summary and error plot")
    data_dir_argument(p)
    p.set_defaults(func=_reanalyze)

    p = subparsers.add_parser("report", help="Table I, Table II, imitation rates and error plots of every session")
    p.add_argument("--out", default=None, help="output folder (default: <data dir>/report)")
    data_dir_argument(p)
    p.set_defaults(func=_report)


# ---- sessions list / show / export ----------------------------------------------------------

def _sessions_list(args: argparse.Namespace) -> int:
    import time

    store = open_store(args)
    rows = store.sessions()
    if not rows:
        print(f"no sessions in {store.data_dir}")
        return 0
    print(f"{'session ID':40} {'participant':12} {'sim':3} {'status':11} {'started (UTC)':19} {'steps':>6}")
    for row in rows:
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(row.started_wall))
        print(f"{row.session_id:40} {row.participant_id:12} {'yes' if row.simulated else 'no':3} {row.status:11} {started:19} "
              f"{store.step_count(row.session_id):6d}")
    return 0


def _sessions_show(args: argparse.Namespace) -> int:
    from sessions.analysis import match_rate

    store = open_store(args)
    row = store.session(args.session_id)
    print(f"session {row.session_id}: participant {row.participant_id} (ordinal {row.ordinal}, consent {row.consent}, "
          f"{'simulated' if row.simulated else 'real'}), status {row.status}")
    print(f"recording: {row.recording_path}")
    if "phase_order_rule" in row.config or "paper_exact" in row.config:
        print(f"phase order rule {row.config.get('phase_order_rule', '-')}, Algorithm 1 "
              f"{'paper-exact' if row.config.get('paper_exact') else 'improved'}")
    for phase in store.phases(row.session_id):
        steps = store.steps(row.session_id, phase["name"])
        rate = f"{match_rate(steps):.3f}" if steps else "-"
        print(f"phase {phase['ordinal'] + 1} {phase['name']}: {len(steps)} steps, {phase['planned_seconds']:.0f} s planned, "
              f"ended {phase['end_reason'] or '-'}, robot matched the person on {rate} of steps")
    for t in store.transitions(row.session_id):
        print(f"  {t['time_s']:8.2f} s  {t['event']:18} {t['from_state']} -> {t['to_state']} {t['phase'] or ''} {t['detail']}")
    for survey in store.surveys(row.session_id):
        print(f"survey {survey['phase']}: Q1 {survey['q1']}  Q2 {survey['q2']}  Q3 {survey['q3']!r}")
    for note in store.notes(row.session_id):
        print(f"note {note['time_s']:8.2f} s  [{note['kind']}] {note['author']}: {note['text']}")
    return 0


def _sessions_export(args: argparse.Namespace) -> int:
    from sessions.export import export_session

    store = open_store(args)
    out = Path(args.out) if args.out else Path.cwd() / f"{args.session_id}-export"
    exported = export_session(store, args.session_id, out, fmt=args.format, no_video=args.no_video)
    if exported.message:
        print(f"shadowpsr sessions export: {exported.message}", file=sys.stderr)
    for path in exported.files:
        print(path)
    return 0


# ---- replay ---------------------------------------------------------------------------------

def _replay(args: argparse.Namespace) -> int:
    import tempfile

    from sessions.recording import APP_ID, review_blueprint
    from sessions.recording_check import check_session_recording
    from sessions.recovery import rerun_command
    from sessions.snapshot import late_notes_layer, open_recording

    for name in ("port", "web_port"):
        if not 0 < getattr(args, name) < 65536:
            raise CommandError(f"--{name.replace('_', '-')}: {getattr(args, name)} is not a port number (1-65535)")
    store = open_store(args)
    row = store.session(args.session_id)
    if row.recording_needs_repair:
        raise CommandError(f"session {row.session_id}: its recording waits for repair (the disk was full); free space and "
                           "run any shadowpsr command")
    if not row.recording_path or not Path(row.recording_path).is_file():
        raise CommandError(f"session {row.session_id}: recording {row.recording_path} is missing")
    with tempfile.TemporaryDirectory(prefix="shadowpsr-replay-") as work:
        if args.check:
            for line in check_session_recording(store, row.session_id, workdir=Path(work)):
                print(line)
            return 0
        opened = open_recording(store, row.session_id, workdir=Path(work))
        if opened.snapshot:
            print(f"shadowpsr replay: {opened.message}", file=sys.stderr)
        layout = Path(work) / "review.rbl"
        review_blueprint().save(APP_ID, layout)
        files = [str(opened.path), str(layout)]
        late = late_notes_layer(store, row.session_id, opened, Path(work) / "late-notes.rrd")
        if late is not None:
            files.append(str(late))
        command = rerun_command()
        if shutil.which(command[0]) is None and command[0] != sys.executable:
            raise CommandError("the rerun viewer is not installed (pip install rerun-sdk)")
        viewer = ["--bind", LOOPBACK, "--port", str(args.port)]
        if args.web:
            viewer += ["--web-viewer", "--web-viewer-port", str(args.web_port)]
            url = f"http://{LOOPBACK}:{args.web_port}/?url=rerun%2Bhttp%3A%2F%2F{LOOPBACK}%3A{args.port}%2Fproxy"
            print(f"shadowpsr replay: web viewer at {url} (Ctrl-C stops)", flush=True)
        return _run_viewer(command + viewer + files)


def _run_viewer(command: list[str]) -> int:
    """Run the viewer until it exits; Ctrl-C or a plain ``kill`` of this command stops it too.

    The viewer runs in its own process group (the ``rerun`` on PATH may be a wrapper that starts
    the real binary as its child), and the whole group is stopped."""
    import os
    import signal

    from app.errors import viewer_environment

    viewer = subprocess.Popen(command, start_new_session=True, env=viewer_environment())

    def stop_group(sig: int = signal.SIGTERM) -> None:
        try:
            os.killpg(viewer.pid, sig)
        except ProcessLookupError:
            pass

    previous = signal.signal(signal.SIGTERM, lambda *_: stop_group())
    try:
        return viewer.wait()
    except KeyboardInterrupt:
        stop_group()
        return viewer.wait()
    finally:
        signal.signal(signal.SIGTERM, previous)
        if viewer.poll() is None:
            stop_group(signal.SIGKILL)
            viewer.wait()


LOOPBACK = "127.0.0.1"  # the viewer's servers listen here only (its own default is every address)


# ---- reanalyze and report -------------------------------------------------------------------

def _reanalyze(args: argparse.Namespace) -> int:
    from psr.sequences import format_test
    from sessions.analysis import reanalysis_tables, reanalyze
    from sessions.files import check_output_folder

    if args.max_length < 1 or args.max_length > 4:
        raise CommandError(f"--max-length must be 1-4, got {args.max_length}")
    if not 0.0 <= args.discovery_at < 1.0:
        raise CommandError(f"--discovery-at must be in [0, 1), got {args.discovery_at}")
    if args.out:
        check_output_folder(Path(args.out))
    store = open_store(args)
    store.session(args.session_id)
    results = reanalyze(store.steps(args.session_id), args.learner, args.max_length, args.discovery_at)
    print(f"session {args.session_id}: {args.learner} learner over the recorded a/o stream (counterfactual)")
    print(f"{'phase':12} {'steps':>6} {'recorded PSR':>13} {args.learner + ' (re-run)':>18} {'naive':>7}   second-half errors")
    for r in results:
        print(f"{r.phase:12} {r.n_steps:6d} {r.recorded_error:13.3f} {r.rerun_error:18.3f} {r.naive_error:7.3f}")
    tables = reanalysis_tables(store.steps(args.session_id))
    print("Table II of the paper's learner re-run over each phase (counterfactual; best test per prefix, * = most likely):")
    for table in tables:
        cells = "  ".join(f"{format_test(row.prefix)}->{format_test(row.best_test) if row.valid else row.status}"
                          f"{'*' if row is table.best else ''}" for row in table.rows)
        print(f"  {table.phase:12} {cells}  [{table.verdict}]")
    if args.out:
        from sessions.report import write_reanalysis

        print(write_reanalysis(Path(args.out), args.session_id, args.learner, results))
    return 0


def _report(args: argparse.Namespace) -> int:
    from sessions.files import check_output_folder
    from sessions.report import write_report

    store = open_store(args)
    if args.out:
        check_output_folder(Path(args.out))
    out = Path(args.out) if args.out else store.data_dir / "report"
    print(write_report(store, out))
    return 0
