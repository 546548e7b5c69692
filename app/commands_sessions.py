"""``shadowpsr`` subcommands of the study: `session`, `sessions`, `replay`, `reanalyze`, `report`.

Every command takes ``--data-dir`` (default $SHADOWPSR_DATA, else ~/.local/share/shadowpsr)
and first recovers sessions killed mid-run (sessions.recovery; a live session is never
touched). The commands that only read (`sessions`, `replay`, `reanalyze`, `report`) never
create a data folder or a database. Bad input - an unknown session ID, a corrupt recording,
a newer-schema database, a data directory that is not writable, a full disk - is one line
on stderr and exit status 2. A survey answer out of range is asked again; without a
terminal (stdin closed) the session is suspended and `session resume ID` goes on with it.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from app.errors import CommandError
from app.ros_options import SIMULATED, RosHardware, add_ros_arguments, check_ros_arguments, open_ros_hardware, uses_ros_driver

if TYPE_CHECKING:
    from robot.drivers import RobotDriver
    from robot.model import RobotModel
    from sessions.events import Event
    from sessions.loop import InteractionLoop
    from sessions.protocol import PhaseSpec, SurveyAnswers
    from sessions.session import Session
    from sessions.storage import Store


def _data_dir_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=None, help="study data folder (default: $SHADOWPSR_DATA or ~/.local/share/shadowpsr)")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.add_argument("--camera", default=None, help="a real person: camera spec for perception (device index, video file, URL, ros2:/TOPIC)")
    p.add_argument("--calibration", default=None, help="with --camera: the person's calibration file (shadowpsr perception calibrate)")
    p.add_argument("--robot", default=None, help="wam4 (default), wam7, panda, ur5 or a URDF path")
    add_ros_arguments(p)
    p.add_argument("--seed", type=int, default=None, help="seed of the simulated participant (default: its ordinal)")
    p.add_argument("--mimic", type=float, default=0.0, help="simulated participant's tendency to mimic (0-1)")
    p.add_argument("--count", type=int, default=1, help="run this many sessions in a row (simulated participants)")
    p.add_argument("--phase-order", default="imitate,non-imitate",
                   help="base order of the phases (comma-separated; default the paper's)")
    p.add_argument("--order", default="paper", choices=("paper", "counterbalanced", "reversed"),
                   help="paper: every participant gets the base order (IV-B, default); counterbalanced: reversed for "
                        "even participant ordinals; reversed: reversed for everyone (stored with the session)")
    p.add_argument("--no-counterbalance", action="store_true", help=argparse.SUPPRESS)  # the older spelling of --order paper
    p.add_argument("--paper-exact", action="store_true",
                   help="Algorithm 1 as the paper writes it (no interpretations: docs/paper-departures.md); stored with the session")
    _data_dir_argument(p)
    p.set_defaults(func=_session_run)
    p = run_sub.add_parser("resume", help="go on with a session suspended (or killed) between phases: its survey, then the rest")
    p.add_argument("session_id")
    p.add_argument("--headless", action="store_true", help="as fast as the CPU allows by default, no progress lines")
    p.add_argument("--speed", default=None, choices=("realtime", "max"), help="default: max when headless, else realtime")
    p.add_argument("--camera", default=None, help="a session with a real camera: the camera spec again")
    p.add_argument("--calibration", default=None, help="with --camera: the person's calibration file again")
    add_ros_arguments(p)
    _data_dir_argument(p)
    p.set_defaults(func=_session_resume)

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

def _open_store(args: argparse.Namespace, create: bool = False) -> Store:
    """The store in the chosen data folder, after recovering sessions killed mid-run (``create``:
    a new data folder and database are made if needed; the reading commands make none)."""
    from sessions.files import data_dir
    from sessions.recovery import recover_interrupted
    from sessions.storage import Store

    store = Store(data_dir(args.data_dir), create=create)
    for item in recover_interrupted(store):
        if item.recording_verified or item.message == "no recording":
            print(f"recovered session {item.session_id}: interrupted, {item.steps_kept} steps kept, {item.message}", file=sys.stderr)
        else:
            print(f"session {item.session_id}: {item.message}", file=sys.stderr)
    return store


def _check_seed(seed: int | None) -> None:
    if seed is not None and not 0 <= seed < 2**63:
        raise CommandError(f"--seed must be a whole number from 0 to 2**63 - 1, got {seed}")


def _build_loop(sensing: str, seed: int, mimic: float, robot: str | None = None,
                driver: RobotDriver | None = None, intent: str = "imitate",
                paper_exact: bool = False) -> tuple[InteractionLoop, str]:
    """The simulated participant's loop: pixels on ``robot`` (default wam4) driven by ``driver``
    (default the simulated arm), or behaviour level (the arm simulated when ``robot`` is given);
    the first phase's ``intent``; ``paper_exact``: Algorithm 1 as written."""
    from sessions.embedded import build_behaviour_loop, build_embedded_loop

    if sensing in ("auto", "pixels"):
        return build_embedded_loop(seed=seed, intent=intent, tendency_to_mimic=mimic, robot=robot or "wam4",
                                   driver=driver, paper_exact=paper_exact), "pixels"
    return build_behaviour_loop(seed=seed, intent=intent, tendency_to_mimic=mimic, robot=robot,
                                paper_exact=paper_exact), "behaviour"


def _build_live_loop(camera: str, calibration_path: str, seed: int, robot: str | None = None,
                     driver: RobotDriver | None = None, paper_exact: bool = False) -> InteractionLoop:
    """A real person in front of ``camera``, classified with their calibration (IV-B)."""
    from perception.calibration import Calibration
    from sessions.embedded import build_live_loop

    return build_live_loop(camera, Calibration.load(calibration_path), robot or "wam4", seed=seed, driver=driver,
                           paper_exact=paper_exact)


def _check_hardware_options(args: argparse.Namespace, sensing: str) -> str | None:
    """The ROS options against the others (before anything opens); returns the speed asked for.

    A real arm (or a real camera) runs the loop in real time at the camera rate: "max" is refused
    with a ROS driver, and the default is "realtime" whenever a camera or a ROS driver is used."""
    check_ros_arguments(args)
    if uses_ros_driver(args):
        if sensing == "behaviour":
            raise CommandError("--robot-driver ros2 needs pixel sensing (the synthetic camera, or --camera)")
        if args.speed == "max":
            raise CommandError("--speed max with --robot-driver ros2: a real arm needs the loop in real time")
        return "realtime"
    if args.camera is not None:
        return args.speed or "realtime"
    return args.speed


def _open_hardware(args: argparse.Namespace, robot: str) -> tuple[RosHardware, RobotModel]:
    """The robot model and the ROS parts the options ask for, connected (CommandError: one line)."""
    from app.commands_robot import load_robot

    model = load_robot(robot)
    return open_ros_hardware(args, model), model


def _check_live_sources(camera: str, calibration_path: str) -> None:
    """The calibration reads and the camera opens, before any file is touched."""
    from app.errors import native_stderr_captured
    from perception.calibration import Calibration
    from perception.sources import open_source

    Calibration.load(calibration_path)
    with native_stderr_captured(replay_on_success=False), open_source(camera):
        pass


def _ask_survey(phase: str) -> SurveyAnswers:
    """The IV-B survey on the terminal; an answer that is not valid is asked again. EOFError
    when stdin is closed (the caller suspends the session)."""
    from sessions.protocol import SURVEY_QUESTIONS, ProtocolError, SurveyAnswers, validate_rating

    print(f"Survey after phase {phase} (1 = not true .. 6 = very true)", flush=True)
    answers: dict[str, object] = {}
    for key, question in SURVEY_QUESTIONS.items():
        while True:
            text = input(f"  {key.upper()}. {question}: ").strip()
            try:
                answers[key] = validate_rating(key, text) if key != "q3" else SurveyAnswers(1, 1, text).q3
                break
            except ProtocolError as error:
                print(f"  {error}; please answer again", flush=True)
    return SurveyAnswers.from_mapping(answers)


def _run_answering(session: Session, speed: str) -> str:
    """``session.run_protocol`` with the terminal survey for a real participant; closed stdin
    (or Ctrl-C) while the survey waits suspends the session, kept for `session resume`."""
    from sessions.protocol import SURVEY

    answer = None if session.participant.simulated else _ask_survey
    try:
        return session.run_protocol(speed=speed, answer=answer)
    except (EOFError, KeyboardInterrupt) as error:
        if session.state != SURVEY:
            raise
        why = "stdin closed" if isinstance(error, EOFError) else "interrupted"
        phase = session.protocol.current_phase
        session.suspend(f"{why} during the survey")
        raise CommandError(f"{why} during the survey of phase {phase.name if phase else '?'}: session {session.session_id} is "
                           f"kept (suspended); go on with `shadowpsr session resume {session.session_id}`") from None


# ---- session run ---------------------------------------------------------------------------

def _session_run(args: argparse.Namespace) -> int:
    from sessions.protocol import ProtocolConfig, StudyProtocol, validate_participant_id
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
    _check_seed(args.seed)
    if args.participant != "simulated":
        validate_participant_id(args.participant)
    speed = _check_hardware_options(args, args.sensing) or ("max" if args.headless else "realtime")
    phases = _phases(args.phase_order, args.phase_seconds)  # validated before any file is touched
    config = ProtocolConfig(phases=phases, order="paper" if args.no_counterbalance else args.order)
    if args.camera is not None:
        _check_live_sources(args.camera, args.calibration)
    robot = args.robot or "wam4"
    hardware, model = _open_hardware(args, robot)  # the arm connected before any file is touched
    try:
        store = _open_store(args, create=True)
        for _ in range(args.count):
            participant = open_participant(store, args.participant, args.consent)
            protocol = StudyProtocol(participant, config)
            seed = participant.ordinal if args.seed is None else args.seed
            first = protocol.phase_order[0].intent
            if args.camera is not None:
                loop, sensing = _build_live_loop(args.camera, args.calibration, seed, robot, hardware.driver,
                                                 args.paper_exact), "camera"
            else:
                loop, sensing = _build_loop(args.sensing, seed, args.mimic, args.robot, hardware.driver, first,
                                            args.paper_exact)
            hardware.ready_arm(model)  # re-armed after a stop, at rest: just before the phases
            session = Session(store, protocol, loop, extra_config={
                "seed": seed, "sensing": sensing, "speed": speed, "mimic": args.mimic, "robot": args.robot,
                "robot_driver": args.robot_driver, "camera": args.camera, "ros_publish": args.ros_publish,
                "paper_exact": args.paper_exact})
            hardware.subscribe(session.events.subscribe)
            print(f"session {session.session_id}: participant {participant.participant_id} (ordinal {participant.ordinal}), "
                  f"phases {' then '.join(p.name for p in protocol.phase_order)} ({config.order} order), {sensing} sensing, "
                  f"speed {speed}, {'paper-exact' if args.paper_exact else 'improved'} Algorithm 1"
                  + (f", {hardware.label}" if hardware.driver is not None else ""), flush=True)
            if not args.headless:
                session.events.subscribe(_print_progress)
            try:
                state = _run_answering(session, speed)
            finally:
                session.close()
            steps = store.step_count(session.session_id)
            print(f"session {session.session_id}: {state}, {steps} steps, recording {session.recording_path}", flush=True)
    finally:
        hardware.close()
    return 0


def _phases(order: str, seconds: float) -> tuple[PhaseSpec, ...]:
    """--phase-order "imitate,non-imitate" -> PhaseSpecs named after their intent."""
    from sessions.protocol import PhaseSpec

    names = [name.strip() for name in order.split(",") if name.strip()]
    if not names:
        raise CommandError(f"--phase-order {order!r}: give at least one phase (imitate, non-imitate)")
    return tuple(PhaseSpec(name, name, seconds) for name in names)


def _session_resume(args: argparse.Namespace) -> int:
    """`session resume ID`: the suspended session's survey, then its remaining phases."""
    from sessions.resume import rebuild_protocol
    from sessions.session import Session

    check_ros_arguments(args)
    if args.camera is not None and args.calibration is None:
        raise CommandError("--camera needs --calibration FILE (the person's calibration)")
    if args.calibration is not None and not Path(args.calibration).is_file():
        raise CommandError(f"--calibration {args.calibration}: file not found")
    if args.camera is not None:
        _check_live_sources(args.camera, args.calibration)
    store = _open_store(args)
    row = store.session(args.session_id)
    protocol = rebuild_protocol(store, row)
    config = row.config
    seed, sensing = int(config.get("seed", row.ordinal)), str(config.get("sensing", "behaviour"))
    robot = None if config.get("robot") is None else str(config.get("robot"))
    if str(config.get("robot_driver", SIMULATED)) != SIMULATED and not uses_ros_driver(args):
        raise CommandError(f"session {row.session_id} drove a real arm: give --robot-driver "
                           f"{config.get('robot_driver')} again")
    if sensing == "camera" and args.camera is None:
        raise CommandError(f"session {row.session_id} used a camera: give --camera and --calibration again")
    speed = _check_hardware_options(args, sensing) or ("max" if args.headless else "realtime")
    hardware, model = _open_hardware(args, str(robot or "wam4"))  # connected before the session is reopened
    paper_exact = bool(config.get("paper_exact", False))
    try:
        if sensing == "camera":
            loop = _build_live_loop(args.camera, args.calibration, seed, robot, hardware.driver, paper_exact)
        else:
            loop, _ = _build_loop(sensing, seed, float(config.get("mimic", 0.0)), robot, hardware.driver,
                                  paper_exact=paper_exact)
        hardware.ready_arm(model)
        session = Session(store, protocol, loop, session_id=row.session_id, video_fps=float(config.get("video_fps", 15.0)),
                          jpeg_quality=int(config.get("jpeg_quality", 75)), resuming=True)
        hardware.subscribe(session.events.subscribe)
        print(f"session {session.session_id}: resumed at {session.now_s:.1f} s ({protocol.state}), participant "
              f"{row.participant_id}" + (f", {hardware.label}" if hardware.driver is not None else ""), flush=True)
        if not args.headless:
            session.events.subscribe(_print_progress)
        try:
            state = _run_answering(session, speed)
        finally:
            session.close()
    finally:
        hardware.close()
    print(f"session {session.session_id}: {state}, {store.step_count(session.session_id)} steps, recording "
          f"{session.recording_path}", flush=True)
    return 0


def _print_progress(event: Event) -> None:
    """The command line's subscription to the session's events: transitions, every 80th step, alerts."""
    from sessions.events import Alert
    from sessions.protocol import Transition
    from sessions.records import StepRecord

    if isinstance(event, Transition):
        print(f"  {event.time_s:7.1f} s  {event.event} -> {event.to_state}", flush=True)
    elif isinstance(event, StepRecord) and event.step % 80 == 0:
        print(f"  {event.time_s:7.1f} s  {event.phase} step {event.step}: stage {event.stage}", flush=True)
    elif isinstance(event, Alert):
        print(f"  {event.time_s:7.1f} s  {event.kind}: {event.message}", flush=True)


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

    store = _open_store(args)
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
    store = _open_store(args)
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
    from sessions.files import check_output_folder
    from sessions.report import write_report

    store = _open_store(args)
    if args.out:
        check_output_folder(Path(args.out))
    out = Path(args.out) if args.out else store.data_dir / "report"
    print(write_report(store, out))
    return 0

