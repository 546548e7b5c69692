"""``shadowpsr session run`` and ``session resume``: the study protocol with one participant.

Both take ``--data-dir`` (default $SHADOWPSR_DATA, else ~/.local/share/shadowpsr) and first
recover sessions killed mid-run (sessions.recovery; a live session is never touched); the
commands that read stored sessions are app.commands_study_data. Bad input - an unknown session ID, a corrupt recording,
a newer-schema database, a data directory that is not writable, a full disk - is one line
on stderr and exit status 2. A survey answer out of range is asked again; without a
terminal (stdin closed) the session is suspended and `session resume ID` goes on with it.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from app.data_options import data_dir_argument, open_store
from app.errors import CommandError
from app.ros_options import SIMULATED, RosHardware, add_ros_arguments, check_ros_arguments, open_ros_hardware, uses_ros_driver

if TYPE_CHECKING:
    from robot.drivers import RobotDriver
    from robot.model import RobotModel
    from sessions.events import Event
    from sessions.loop import InteractionLoop
    from sessions.protocol import PhaseSpec, SurveyAnswers
    from sessions.session import Session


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
    data_dir_argument(p)
    p.set_defaults(func=_session_run)
    p = run_sub.add_parser("resume", help="go on with a session suspended (or killed) between phases: its survey, then the rest")
    p.add_argument("session_id")
    p.add_argument("--headless", action="store_true", help="as fast as the CPU allows by default, no progress lines")
    p.add_argument("--speed", default=None, choices=("realtime", "max"), help="default: max when headless, else realtime")
    p.add_argument("--camera", default=None, help="a session with a real camera: the camera spec again")
    p.add_argument("--calibration", default=None, help="with --camera: the person's calibration file again")
    add_ros_arguments(p)
    data_dir_argument(p)
    p.set_defaults(func=_session_resume)


# ---- shared -------------------------------------------------------------------------------

def _check_seed(seed: int | None) -> None:
    if seed is not None and not 0 <= seed < 2**63:
        raise CommandError(f"--seed must be a whole number from 0 to 2**63 - 1, got {seed}")


def _build_loop(sensing: str, seed: int, mimic: float, robot: str | None = None,
                driver: RobotDriver | None = None, intent: str = "imitate",
                paper_exact: bool = False, data_dir: Path | None = None) -> tuple[InteractionLoop, str]:
    """The simulated participant's loop: pixels on ``robot`` (default wam4) driven by ``driver``
    (default the simulated arm), or behaviour level (the arm simulated when ``robot`` is given);
    the first phase's ``intent``; ``paper_exact``: Algorithm 1 as written. With pixels the
    synthetic camera renders ahead in a second process where there are two cores, and the
    simulated participant's calibration is kept in ``data_dir``/cache (both change no result:
    sessions.render_ahead, sessions.calibration_cache)."""
    from sessions.embedded import build_behaviour_loop, build_embedded_loop

    if sensing in ("auto", "pixels"):
        return build_embedded_loop(seed=seed, intent=intent, tendency_to_mimic=mimic, robot=robot or "wam4",
                                   driver=driver, paper_exact=paper_exact, render_ahead=_cores() >= 2,
                                   calibration_cache=None if data_dir is None else data_dir / "cache"), "pixels"
    return build_behaviour_loop(seed=seed, intent=intent, tendency_to_mimic=mimic, robot=robot,
                                paper_exact=paper_exact), "behaviour"


def _cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - systems without affinity
        return os.cpu_count() or 1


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
        store = open_store(args, create=True)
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
                                            args.paper_exact, store.data_dir)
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
    store = open_store(args)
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
                                  paper_exact=paper_exact, data_dir=store.data_dir)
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
