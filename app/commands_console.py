"""``shadowpsr console``: the experiment console in the browser (viser)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from app.errors import CommandError
from app.network import check_bound_port, check_listen_address
from app.ros_options import RosHardware, add_ros_arguments, check_ros_arguments, open_ros_hardware
from sessions.realtime import PRIORITY_CHOICES

if TYPE_CHECKING:
    from sessions.loop import InteractionLoop


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    parser = subparsers.add_parser(
        "console",
        help="run the experiment console in the browser (default http://127.0.0.1:8080)",
        description="Serve the experiment console. With no camera and no robot it runs on the embedded "
        "default: a simulated participant seen through the synthetic camera, and the simulated WAM. "
        "Binding any address other than exactly 127.0.0.1, ::1 or localhost (also the rest of 127/8) requires an "
        "access token (printed, or --token). Every screen has an emergency stop (Esc); a second screen can be made "
        "the participant's (survey or 'please wait' only).",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; any other gets a token)")
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    parser.add_argument("--token", default=None, help="access token browsers must give (default: generated "
                        "when --host is not loopback)")
    parser.add_argument("--data-dir", type=Path, default=None, help="session data (default $SHADOWPSR_DATA "
                        "or ~/.local/share/shadowpsr)")
    parser.add_argument("--camera", default="synthetic", help="synthetic, a webcam INDEX, a video FILE or ros2:/TOPIC "
                        "(a sensor_msgs/Image topic)")
    parser.add_argument("--robot", default="wam4", help="wam4 (default), wam7, panda, ur5 or a URDF path")
    add_ros_arguments(parser)
    parser.add_argument("--phase-seconds", type=float, default=300.0, help="length of each phase [s] (300)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated participant")
    parser.add_argument("--loop-priority", choices=PRIORITY_CHOICES, default="realtime",
                        help="realtime (default): the loop thread asks for real-time scheduling (SCHED_RR), so "
                        "a busy machine does not delay the arm's commands; it runs normally, saying why, where "
                        "that is not permitted. normal: never ask")
    parser.set_defaults(func=run_console, serves=True)


def check_startup_options(args: argparse.Namespace) -> str | None:
    """Every start-up option, checked before the data folder is touched or anything served:
    the address and port can be listened on, the camera opens, the robot loads, the numbers
    make sense. Returns the access token (None on loopback without --token)."""
    from app.commands_robot import load_robot
    from app.console.access import resolve_token
    from app.errors import native_stderr_captured
    from perception.sources import open_source

    if not (math.isfinite(args.phase_seconds) and args.phase_seconds > 0):
        raise CommandError(f"--phase-seconds {args.phase_seconds}: must be a positive number of seconds")
    if not 0 <= args.seed < 2**63:
        raise CommandError(f"--seed {args.seed}: must be a whole number from 0 to 2**63 - 1")
    token = resolve_token(args.host, args.token)
    check_listen_address(args.host, args.port)
    if args.data_dir is not None and args.data_dir.exists() and not args.data_dir.is_dir():
        raise CommandError(f"--data-dir {args.data_dir}: exists and is not a folder")
    check_ros_arguments(args)
    load_robot(args.robot)
    if args.camera != "synthetic":
        with native_stderr_captured(replay_on_success=False), open_source(args.camera):
            pass  # SourceError: no such file or device, not a video
    return token


def run_console(args: argparse.Namespace, ready: threading.Event | None = None,
                stop: threading.Event | None = None) -> int:
    """Serve until Ctrl-C (or ``stop`` is set); returns 0 after a clean shutdown.

    The study data folder is opened first and sessions a killed console (or command) left
    running are recovered (sessions.recovery), as every command does."""
    from app.commands_robot import load_robot

    token = check_startup_options(args)  # before anything is created or served
    hardware = open_ros_hardware(args, load_robot(args.robot))  # the arm connected before the data folder is touched
    try:
        return _serve(args, token, hardware, ready, stop)
    finally:
        hardware.close()


def _serve(args: argparse.Namespace, token: str | None, hardware: RosHardware, ready: threading.Event | None,
           stop: threading.Event | None) -> int:
    from app.commands_robot import load_robot
    from app.console.config import ConsoleConfig
    from app.console.controller import ConsoleController
    from app.console.server import ConsoleServer
    from app.console.state import LoopFactory
    from sessions.embedded import build_console_loop
    from sessions.files import data_dir

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    config = ConsoleConfig(host=args.host, port=args.port, token=token, camera=args.camera, robot=args.robot,
                           loop_priority=args.loop_priority)
    model = load_robot(args.robot)

    def driven(seed: int, intent: str, robot: str, camera: str, paper_exact: bool = False) -> InteractionLoop:
        """The console's loop on the connected arm."""
        loop = build_console_loop(seed, intent, robot, camera, driver=hardware.driver, paper_exact=paper_exact)
        hardware.ready_arm(model)  # re-armed after an emergency stop, at rest: just before the session
        return loop

    factory: LoopFactory = build_console_loop if hardware.driver is None else driven

    controller = ConsoleController(data_dir(args.data_dir), camera=args.camera, robot=args.robot, seed=args.seed,
                                   phase_seconds=args.phase_seconds, loop_factory=factory,
                                   robot_driver=None if hardware.driver is None else hardware.label,
                                   event_subscribers=() if hardware.publisher is None else (hardware.publisher.on_event,))
    for item in controller.recovered:
        print(f"recovered session {item.session_id}: interrupted, {item.steps_kept} steps kept, {item.message}",
              file=sys.stderr, flush=True)
    try:
        console = ConsoleServer(config, controller)
    except OSError as error:
        controller.close()
        raise CommandError(f"--port {args.port}: cannot listen on {args.host} ({error})") from error
    if args.port and console.port != args.port:  # taken between the check and the start
        bound = console.port
        console.stop()
        check_bound_port(args.port, bound)
    console.start()
    print(f"shadowpsr console: open {console.url}", flush=True)
    if console.loop_priority is not None:
        print(f"shadowpsr console: {console.loop_priority.describe()}", flush=True)
    if token is not None:
        print(f"shadowpsr console: access token {token}  (browsers must enter it)", flush=True)
    print("shadowpsr console: Ctrl-C stops", flush=True)
    if ready is not None:
        ready.set()
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        # Ctrl-C and a plain `kill` both end the console cleanly (flushing the session), also when
        # it was started from a script that ignores SIGINT for background jobs.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("shadowpsr console: stopping", flush=True)
    finally:
        console.stop()
    return 0
