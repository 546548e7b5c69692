"""``shadowpsr`` subcommands of the study: `session`, `sessions`, `replay`, `reanalyze`, `report`.

Every command takes ``--data-dir`` (default $SHADOWPSR_DATA, else ~/.local/share/shadowpsr)
and first recovers sessions killed mid-run (sessions.recovery). Bad input - an unknown
session ID, a corrupt recording, a newer-schema database, an out-of-range survey answer,
a data directory that is not writable - is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from app.errors import CommandError


def _data_dir_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=None, help="study data folder (default: $SHADOWPSR_DATA or ~/.local/share/shadowpsr)")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    run = subparsers.add_parser("session", help="run the study protocol (IV-B) with one participant")
    run_sub = run.add_subparsers(dest="session_command", metavar="SUBCOMMAND")
    run_sub.required = True
    p = run_sub.add_parser("run", help="calibration, two phases and their surveys; stored and recorded")
    p.add_argument("--participant", default="simulated", help="'simulated' (a new simulated participant) or a pseudonymous ID")
    p.add_argument("--consent", default="full-video", choices=("full-video", "landmarks", "no-video"))
    p.add_argument("--headless", action="store_true",
                   help="as fast as the CPU allows by default, no progress lines (without it: real time with progress; "
                        "the browser console is `shadowpsr console`)")
    p.add_argument("--speed", default=None, choices=("realtime", "max"), help="default: max when headless, else realtime")
    p.add_argument("--phase-seconds", type=float, default=300.0, help="length of each phase [s] (paper: 300)")
    p.add_argument("--sensing", default="auto", choices=("auto", "pixels", "behaviour"),
                   help="pixels: synthetic camera + perception (embedded default); behaviour: no pixels (fast)")
    p.add_argument("--camera", default=None, help="a real person: camera spec for perception (device index, video file, URL)")
    p.add_argument("--calibration", default=None, help="with --camera: the person's calibration file (shadowpsr perception calibrate)")
    p.add_argument("--seed", type=int, default=None, help="seed of the simulated participant (default: its ordinal)")
    p.add_argument("--mimic", type=float, default=0.0, help="simulated participant's tendency to mimic (0-1)")
    p.add_argument("--count", type=int, default=1, help="run this many sessions in a row (simulated participants)")
    p.add_argument("--phase-order", default="imitate,non-imitate",
                   help="base order of the phases (comma-separated; reversed for even participant ordinals)")
    p.add_argument("--no-counterbalance", action="store_true", help="every participant gets the base phase order")
    _data_dir_argument(p)
    p.set_defaults(func=_session_run)

    many = subparsers.add_parser("sessions", help="list, show or export stored sessions")
    many_sub = many.add_subparsers(dest="sessions_command", metavar="SUBCOMMAND")
    many_sub.required = True
    p = many_sub.add_parser("list", help="every stored session")
    _data_dir_argument(p)
    p.set_defaults(func=_sessions_list)
    p = many_sub.add_parser("show", help="one session: phases, transitions, surveys, steps")
    p.add_argument("session_id")
    _data_dir_argument(p)
    p.set_defaults(func=_sessions_show)
    p = many_sub.add_parser("export", help="one session as tables (csv or parquet) and its recording")
    p.add_argument("session_id")
    p.add_argument("--format", default="csv", choices=("csv", "parquet"))
    p.add_argument("--no-video", action="store_true", help="leave the camera frames out of the exported recording")
    p.add_argument("-o", "--out", default=None, help="output folder (default: ./<session ID>-export)")
    _data_dir_argument(p)
    p.set_defaults(func=_sessions_export)

    p = subparsers.add_parser("replay", help="open a session's recording in the Rerun viewer")
    p.add_argument("session_id")
    p.add_argument("--check", action="store_true", help="verify the recording (rerun rrd verify + read back) instead")
    _data_dir_argument(p)
    p.set_defaults(func=_replay)

    p = subparsers.add_parser("reanalyze", help="another learner over a session's recorded a/o stream (counterfactual)")
    p.add_argument("session_id")
    p.add_argument("--learner", default="gradient", choices=("gradient", "spectral", "naive"))
    p.add_argument("--max-length", type=int, default=2, help="longest initial core test (gradient)")
    p.add_argument("--discovery-at", type=float, default=0.5, help="fraction of each phase after which discovery runs (gradient; 0 = never)")
    p.add_argument("--out", default=None, help="folder for a Markdown summary and error plot")
    _data_dir_argument(p)
    p.set_defaults(func=_reanalyze)

    p = subparsers.add_parser("report", help="Table I, Table II, imitation rates and error plots of every session")
    p.add_argument("--out", default=None, help="output folder (default: <data dir>/report)")
    _data_dir_argument(p)
    p.set_defaults(func=_report)


# ---- shared -------------------------------------------------------------------------------

def _open_store(args: argparse.Namespace) -> Any:
    """The store in the chosen data folder, after recovering sessions killed mid-run."""
    from sessions.recovery import recover_interrupted
    from sessions.session import data_dir_from
    from sessions.storage import Store

    store = Store(data_dir_from(args.data_dir))
    for item in recover_interrupted(store):
        print(f"recovered session {item.session_id}: interrupted, {item.steps_kept} steps kept, {item.message}", file=sys.stderr)
    return store


def _build_loop(sensing: str, seed: int, mimic: float) -> tuple[Any, str]:
    from sessions.embedded import build_behaviour_loop

    if sensing in ("auto", "pixels"):
        try:
            from sessions.embedded import build_embedded_loop

            return build_embedded_loop(seed=seed, intent="imitate", tendency_to_mimic=mimic), "pixels"
        except ImportError as error:  # an installation without the perception / robot parts
            if sensing == "pixels":
                raise CommandError(f"--sensing pixels: the embedded loop is not available ({error})") from None
            print(f"embedded loop not available ({error}); using behaviour-level sensing", file=sys.stderr)
    return build_behaviour_loop(seed=seed, tendency_to_mimic=mimic), "behaviour"


def _build_live_loop(camera: str, calibration_path: str, seed: int) -> Any:
    """A real person in front of ``camera``, classified with their calibration (IV-B)."""
    from perception.calibration import Calibration
    from sessions.embedded import build_live_loop

    return build_live_loop(camera, Calibration.load(calibration_path), seed=seed)


def _ask_survey(phase: str) -> dict[str, Any]:
    from sessions.protocol import SURVEY_QUESTIONS

    print(f"Survey after phase {phase} (1 = not true .. 6 = very true)")
    answers: dict[str, Any] = {}
    for key, question in SURVEY_QUESTIONS.items():
        answers[key] = input(f"  {key.upper()}. {question}: ").strip()
    return answers


# ---- session run ---------------------------------------------------------------------------

def _session_run(args: argparse.Namespace) -> int:
    from sessions.protocol import Protocol, ProtocolConfig
    from sessions.session import Session, open_participant

    if args.count < 1:
        raise CommandError("--count must be at least 1")
    if args.count > 1 and args.participant != "simulated":
        raise CommandError("--count needs --participant simulated")
    if args.camera is not None and (args.participant == "simulated" or args.calibration is None):
        raise CommandError("--camera is for a real participant: give --participant ID and --calibration FILE")
    if args.calibration is not None and not Path(args.calibration).is_file():
        raise CommandError(f"--calibration {args.calibration}: file not found")
    if not 0.0 <= args.mimic <= 1.0:
        raise CommandError(f"--mimic must be in [0, 1], got {args.mimic}")
    speed = args.speed or ("max" if args.headless else "realtime")
    phases = _phases(args.phase_order, args.phase_seconds)  # validated before any file is touched
    store = _open_store(args)
    for _ in range(args.count):
        participant = open_participant(store, args.participant, args.consent)
        config = ProtocolConfig(phases=phases, counterbalance=not args.no_counterbalance)
        protocol = Protocol(participant, config)
        seed = participant.ordinal if args.seed is None else args.seed
        if args.camera is not None:
            loop, sensing = _build_live_loop(args.camera, args.calibration, seed), "camera"
        else:
            loop, sensing = _build_loop(args.sensing, seed, args.mimic)
        session = Session(store, protocol, loop, extra_config={"seed": seed, "sensing": sensing, "speed": speed, "mimic": args.mimic})
        print(f"session {session.session_id}: participant {participant.participant_id} (ordinal {participant.ordinal}), "
              f"phases {' then '.join(p.name for p in protocol.phase_order)}, {sensing} sensing, speed {speed}", flush=True)
        if not args.headless:
            session.add_listener(_progress_printer(session))
        answer = None if participant.simulated else _ask_survey
        try:
            state = session.run_protocol(speed=speed, answer=answer)
        finally:
            session.close()
        steps = store.step_count(session.session_id)
        print(f"session {session.session_id}: {state}, {steps} steps, recording {session.recording_path}", flush=True)
    return 0


def _phases(order: str, seconds: float) -> tuple:
    """--phase-order "imitate,non-imitate" -> PhaseSpecs named after their intent."""
    from sessions.protocol import PhaseSpec

    names = [name.strip() for name in order.split(",") if name.strip()]
    return tuple(PhaseSpec(name, name, seconds) for name in names)


def _progress_printer(session: Any) -> Any:
    def listener(kind: str, payload: Any) -> None:
        if kind == "transition":
            print(f"  {payload.time_s:7.1f} s  {payload.event} -> {payload.to_state}", flush=True)
        elif kind == "step" and payload.step % 80 == 0:
            print(f"  {payload.time_s:7.1f} s  {payload.phase} step {payload.step}: stage {payload.stage}", flush=True)
    return listener


# ---- sessions list / show / export ----------------------------------------------------------

def _sessions_list(args: argparse.Namespace) -> int:
    import time

    store = _open_store(args)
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

    store = _open_store(args)
    row = store.session(args.session_id)
    print(f"session {row.session_id}: participant {row.participant_id} (ordinal {row.ordinal}, consent {row.consent}, "
          f"{'simulated' if row.simulated else 'real'}), status {row.status}")
    print(f"recording: {row.recording_path}")
    for phase in store.phases(row.session_id):
        steps = store.steps(row.session_id, phase["name"])
        rate = f"{match_rate(steps):.3f}" if steps else "-"
        print(f"phase {phase['ordinal'] + 1} {phase['name']}: {len(steps)} steps, {phase['planned_seconds']:.0f} s planned, "
              f"ended {phase['end_reason'] or '-'}, robot matched the person on {rate} of steps")
    for t in store.transitions(row.session_id):
        print(f"  {t['time_s']:8.2f} s  {t['event']:18} {t['from_state']} -> {t['to_state']} {t['phase'] or ''} {t['detail']}")
    for survey in store.surveys(row.session_id):
        print(f"survey {survey['phase']}: Q1 {survey['q1']}  Q2 {survey['q2']}  Q3 {survey['q3']!r}")
    return 0


def _sessions_export(args: argparse.Namespace) -> int:
    from sessions.export import export_session

    store = _open_store(args)
    out = Path(args.out) if args.out else Path.cwd() / f"{args.session_id}-export"
    written = export_session(store, args.session_id, out, fmt=args.format, no_video=args.no_video)
    for path in written:
        print(path)
    return 0


# ---- replay ---------------------------------------------------------------------------------

def _replay(args: argparse.Namespace) -> int:
    from sessions.recovery import check_session_recording, rerun_command, verify_recording

    store = _open_store(args)
    row = store.session(args.session_id)
    if not row.recording_path or not Path(row.recording_path).is_file():
        raise CommandError(f"session {row.session_id}: recording {row.recording_path} is missing")
    if args.check:
        for line in check_session_recording(store, row.session_id):
            print(line)
        return 0
    ok, message = verify_recording(row.recording_path)
    if not ok:
        raise CommandError(f"{row.recording_path}: not a valid recording ({message}); nothing was opened")
    command = rerun_command() + [row.recording_path]
    if shutil.which(command[0]) is None and command[0] != sys.executable:
        raise CommandError("the rerun viewer is not installed (pip install rerun-sdk)")
    return subprocess.call(command)


# ---- reanalyze and report -------------------------------------------------------------------

def _reanalyze(args: argparse.Namespace) -> int:
    from psr.tests import format_test
    from sessions.analysis import reanalysis_tables, reanalyze

    if args.max_length < 1 or args.max_length > 4:
        raise CommandError(f"--max-length must be 1-4, got {args.max_length}")
    if not 0.0 <= args.discovery_at < 1.0:
        raise CommandError(f"--discovery-at must be in [0, 1), got {args.discovery_at}")
    store = _open_store(args)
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
    from sessions.report import write_report

    store = _open_store(args)
    out = Path(args.out) if args.out else store.data_dir / "report"
    print(write_report(store, out))
    return 0
