"""``shadowpsr robot show`` (a viser view cycling through the gestures) and ``robot check`` (limit report)."""

from __future__ import annotations

import argparse
import functools
import json
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from app.network import check_bound_port, check_listen_address

if TYPE_CHECKING:
    import viser

ROBOT_CHOICES_HELP = "wam4, wam7, panda, ur5 or a path to a .urdf file"
SHOW_CYCLE: tuple[tuple[str, float], ...] = (("Nod", 12.0), ("Talk", 12.0), ("None", 6.0))  # [s] per behaviour


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    robot = subparsers.add_parser("robot", help="the robot arm: 3D view of the gestures, limit report")
    commands = robot.add_subparsers(dest="robot_command", metavar="SUBCOMMAND")
    commands.required = True

    show = commands.add_parser("show", help="serve a viser view of the arm cycling through Nod, Talk and None")
    show.add_argument("--robot", default="wam4", help=f"{ROBOT_CHOICES_HELP} (default wam4)")
    show.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    show.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    show.add_argument("--behaviour", choices=("Nod", "Talk", "None"), help="hold one behaviour instead of cycling")
    show.add_argument("--cycle-rate", type=float, help="gesture cycles per second (default: the arm's safe default)")
    show.add_argument("--seconds", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    show.set_defaults(func=run_show_command, serves=True)

    check = commands.add_parser("check", help="limit report of every gesture: position margin, velocity, acceleration")
    check.add_argument("--robot", action="append", help=f"{ROBOT_CHOICES_HELP}; repeat for several (default: all four)")
    check.add_argument("--cycle-rate", type=float, help="gesture cycles per second (default: each arm's default)")
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    check.add_argument("--driver", help="ros2 or ros2:/NAMESPACE: inspect a ROS 2 arm (listens only, never moves it)")
    check.add_argument("--controller", default="joint_trajectory_controller", help="trajectory controller name (ros2)")
    check.add_argument("--joint-map", default="", help="MODEL=CONTROLLER joint names, comma separated (ros2)")
    check.add_argument("--timeout", type=float, default=3.0, help="seconds to listen (ros2, default 3)")
    check.add_argument("--domain-id", type=int, help="ROS domain id (ros2, default $ROS_DOMAIN_ID or 0)")
    check.add_argument("--discovery", choices=("localhost", "system"), default="localhost",
                       help="localhost: DDS confined to loopback (default); system: the ROS environment as set")
    check.set_defaults(func=run_check_command)


def load_robot(spec: str) -> Any:
    """``RobotModel.load`` with what urdfdom prints held back: a bad name or file is one line
    (quoting urdfdom's first complaint), a good one prints nothing extra."""
    from app.errors import native_stderr_captured
    from robot.exceptions import RobotError
    from robot.model import RobotModel

    try:
        with native_stderr_captured() as native:
            return RobotModel.load(spec)
    except RobotError as error:
        detail = native.first_error()
        if detail and detail not in str(error):
            raise type(error)(f"{error}: {detail}") from None
        raise


def _check_rate_and_seconds(args: argparse.Namespace) -> None:
    import math

    from app.errors import CommandError

    rate = getattr(args, "cycle_rate", None)
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise CommandError(f"--cycle-rate {rate}: must be a positive number of cycles per second")
    seconds = getattr(args, "seconds", None)
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise CommandError(f"--seconds {seconds}: must be a positive number of seconds")


# ---- robot check ------------------------------------------------------------------------------
def limit_report(spec: str, cycle_rate_hz: float | None = None) -> dict[str, Any]:
    """Per gesture: peak position margin to the stops, peak joint velocity / acceleration, end speed.

    Peaks are over one steady cycle (analytic derivatives of the gesture series at the cycle
    rate); "any switch" is the proven bound over every blend between behaviours.
    """
    from robot.gesture_library import BEHAVIOURS
    from robot.gestures import GesturePlayer, max_safe_cycle_rate, motion_bounds

    model = load_robot(spec)
    player = GesturePlayer(model, cycle_rate_hz=cycle_rate_hz)
    limits = player.limits
    omega = 2 * np.pi * player.cycle_rate_hz
    phases = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    rows = []
    for name in BEHAVIOURS:
        gesture = player.gestures[name]
        q = model.rest + gesture.offset(phases)  # (m, nq)
        velocity = omega * gesture.derivative(phases, 1)
        acceleration = omega**2 * gesture.derivative(phases, 2)
        margins = np.minimum(q - model.lower, model.upper - q)  # (m, nq) [rad]
        joint = int(np.unravel_index(np.argmin(margins), margins.shape)[1])
        end_speed = max(np.linalg.norm(model.jacobian(qi)[:3] @ vi) for qi, vi in zip(q[::6], velocity[::6]))
        rows.append(_row(name, model, float(margins.min()), joint, np.abs(velocity).max(), np.abs(acceleration).max(), float(end_speed), limits))
    bounds = motion_bounds(model.rest, player.gestures, player.cycle_rate_hz)
    bound_margin = np.minimum(bounds.lowest - model.lower, model.upper - bounds.highest)
    rows.append(_row("any switch", model, float(bound_margin.min()), int(np.argmin(bound_margin)),
                     bounds.velocity.max(), bounds.acceleration.max(), None, limits))
    return {
        "robot": model.name,
        "cycle_rate_hz": player.cycle_rate_hz,
        "max_safe_cycle_rate_hz": round(max_safe_cycle_rate(model, player.gestures, limits), 4),
        "limits": {"position_margin_rad": limits.position_margin, "velocity_rad_s": limits.velocity,
                   "acceleration_rad_s2": limits.acceleration, "end_point_speed_m_s": limits.end_point_speed},
        "gestures": rows,
        "ok": all(row["ok"] for row in rows),
    }


def _row(name: str, model: Any, margin: float, joint: int, velocity: float, acceleration: float,
         end_speed: float | None, limits: Any) -> dict[str, Any]:
    ok = margin >= limits.position_margin and velocity <= limits.velocity and acceleration <= limits.acceleration
    if end_speed is not None:
        ok = ok and end_speed <= limits.end_point_speed
    return {
        "gesture": name, "position_margin_rad": round(margin, 4), "closest_joint": model.joint_names[joint],
        "peak_velocity_rad_s": round(float(velocity), 4), "peak_acceleration_rad_s2": round(float(acceleration), 4),
        "peak_end_speed_m_s": None if end_speed is None else round(float(end_speed), 4), "ok": bool(ok),
    }


def format_report(report: dict[str, Any]) -> str:
    """The report of one robot as a text table."""
    limits = report["limits"]
    lines = [
        f"{report['robot']}: cycle rate {report['cycle_rate_hz']} Hz (at most {report['max_safe_cycle_rate_hz']} Hz); "
        f"limits: margin >= {limits['position_margin_rad']} rad, |v| <= {limits['velocity_rad_s']} rad/s, "
        f"|a| <= {limits['acceleration_rad_s2']} rad/s^2, end speed <= {limits['end_point_speed_m_s']} m/s",
        f"  {'gesture':<11}{'margin [rad]':>13}  {'joint':<22}{'|v| [rad/s]':>12}{'|a| [rad/s^2]':>15}{'end [m/s]':>11}  ok",
    ]
    for row in report["gestures"]:
        end = "-" if row["peak_end_speed_m_s"] is None else f"{row['peak_end_speed_m_s']:.4f}"
        lines.append(
            f"  {row['gesture']:<11}{row['position_margin_rad']:>13.4f}  {row['closest_joint']:<22}"
            f"{row['peak_velocity_rad_s']:>12.4f}{row['peak_acceleration_rad_s2']:>15.4f}{end:>11}  {'yes' if row['ok'] else 'NO'}"
        )
    return "\n".join(lines)


def parse_joint_map(text: str) -> tuple[tuple[str, str], ...]:
    """``"j1=wam/j1,j2=wam/j2"`` -> (("j1", "wam/j1"), ("j2", "wam/j2")); CommandError on a bad pair."""
    from app.errors import CommandError

    pairs = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        model_name, sep, controller_name = item.partition("=")
        if not sep or not model_name.strip() or not controller_name.strip():
            raise CommandError(f"--joint-map: {item!r} is not MODEL=CONTROLLER")
        pairs.append((model_name.strip(), controller_name.strip()))
    return tuple(pairs)


def run_ros2_check(args: argparse.Namespace) -> int:
    """``robot check --driver ros2[:NAMESPACE]``: what the ROS 2 graph shows of the arm, without moving it."""
    from app.errors import CommandError
    from robot.ros2_check import format_ros2_report, inspect_ros2_arm
    from robot.ros2_driver import Ros2DriverConfig
    from robot.ros2_runtime import import_rclpy

    if args.robot and len(args.robot) > 1:
        raise CommandError("--driver checks one robot: give --robot once")
    if not args.timeout > 0:
        raise CommandError(f"--timeout must be positive, got {args.timeout}")
    model = load_robot(args.robot[0] if args.robot else "wam4")
    config = Ros2DriverConfig.from_spec(args.driver, controller=args.controller, joint_map=parse_joint_map(args.joint_map),
                                        domain_id=args.domain_id, discovery=args.discovery)
    config.controller_joint_names(model)  # a bad joint map is one line before anything starts
    import_rclpy()
    report = inspect_ros2_arm(model, config, timeout_s=args.timeout)
    print(json.dumps(report, indent=2) if args.json else format_ros2_report(report))
    return 0 if report["ok"] else 1


def run_check_command(args: argparse.Namespace) -> int:
    _check_rate_and_seconds(args)
    if args.driver:
        return run_ros2_check(args)
    specs = args.robot or ["wam4", "wam7", "panda", "ur5"]
    reports = [limit_report(spec, args.cycle_rate) for spec in specs]
    if args.json:
        print(json.dumps(reports, indent=2))
    else:
        print("\n\n".join(format_report(report) for report in reports))
    return 0 if all(report["ok"] for report in reports) else 1


# ---- robot show -------------------------------------------------------------------------------
class RobotShow:
    """A viser server showing the arm playing its gestures, with its shadow on the wall."""

    def __init__(self, spec: str, host: str = "127.0.0.1", port: int = 8080, cycle_rate_hz: float | None = None,
                 shadow_size: tuple[int, int] = (320, 240)) -> None:
        import viser
        from pinocchio.visualize import ViserVisualizer

        from robot.gestures import GesturePlayer
        from robot.shadow import DEFAULT_LIGHT, DEFAULT_WALL, wall_placement

        self.model = load_robot(spec)
        self.player = GesturePlayer(self.model, cycle_rate_hz=cycle_rate_hz)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if port and self.server.get_port() != port:  # viser moved on to another port
            bound = self.server.get_port()
            self.server.stop()
            check_bound_port(port, bound)
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_grid("/floor", width=3.0, height=3.0, cell_size=0.25, position=(0.3, 0.3, 0.0))
        self.visualizer = self._visualizer(ViserVisualizer)
        self.visualizer.display(self.player.q)
        self.wall = DEFAULT_WALL
        self.shadow_size = shadow_size
        wxyz, position, width, height = wall_placement(self.wall, shadow_size)
        self.wall_image = self.server.scene.add_image(
            "/shadow_wall", self._shadow(), render_width=width, render_height=height,
            format="jpeg", jpeg_quality=80, wxyz=wxyz, position=position, cast_shadow=False, receive_shadow=False,
        )
        light = np.asarray(DEFAULT_LIGHT, dtype=float)  # (3,) [m]
        self.server.scene.add_icosphere("/light", radius=0.04, color=(255, 225, 120), position=light)
        self.status = self.server.gui.add_markdown("**Behaviour:** None")
        self.held: str | None = None
        for name in ("Nod", "Talk", "None"):
            self.server.gui.add_button(name).on_click(functools.partial(self._on_hold, name))
        self.server.gui.add_button("Cycle").on_click(lambda _event: self.hold(None))
        self.server.gui.add_button("Emergency stop", color="red").on_click(lambda _event: self.player.emergency_stop())

        # From the person's side of the table, a little above the lamp, so that the arm and its
        # shadow on the wall are both in view.
        self.server.initial_camera.position = (1.55, -0.55, 1.2)
        self.server.initial_camera.look_at = (-0.25, 0.4, 0.62)

        self._stop = threading.Event()

    def _visualizer(self, visualizer_class: Any) -> Any:
        """Pinocchio's viser visualizer of the arm; COLLADA visuals without pycollada fall back to the collision meshes."""
        try:
            visualizer = visualizer_class(self.model.model, self.model.collision_model, self.model.visual_model)
            visualizer.initViewer(viewer=self.server, loadModel=True)
        except ImportError as error:  # trimesh needs pycollada for .dae meshes
            print(f"shadowpsr robot show: visual meshes need an extra package ({error}); showing collision meshes", flush=True)
            self.server.scene.reset()
            visualizer = visualizer_class(self.model.model, self.model.collision_model, self.model.collision_model)
            visualizer.initViewer(viewer=self.server, loadModel=True)
            self.server.scene.add_grid("/floor", width=3.0, height=3.0, cell_size=0.25, position=(0.3, 0.3, 0.0))
        return visualizer

    def _shadow(self, q: np.ndarray | None = None) -> np.ndarray:
        from robot.shadow import render_shadow

        q = self.player.q if q is None else q
        return render_shadow(self.model, q, wall=self.wall, size=self.shadow_size, bgr=True)[:, :, ::-1]

    def display(self, q: np.ndarray) -> None:
        """Show the arm at ``q`` (nq,) [rad] and its shadow on the wall."""
        self.visualizer.display(q)
        self.wall_image.image = self._shadow(q)

    def _on_hold(self, behaviour: str, _event: viser.GuiEvent) -> None:
        self.hold(behaviour)

    def hold(self, behaviour: str | None) -> None:
        """Hold one behaviour (None: cycle through them)."""
        self.held = behaviour
        if self.player.stopped:
            self.player.resume()
        if behaviour is not None:
            self.player.set_behaviour(behaviour)

    def run(self, seconds: float | None = None, dt: float = 0.04) -> None:
        """Play until ``seconds`` have passed (or stop() is called)."""
        start = time.monotonic()
        cycle_start = 0.0
        index = 0
        while not self._stop.is_set() and (seconds is None or self.player.time_s < seconds):
            if self.held is None:
                name, length = SHOW_CYCLE[index]
                if self.player.behaviour != name and not self.player.stopped:
                    self.player.set_behaviour(name)
                if self.player.time_s - cycle_start >= length:
                    index, cycle_start = (index + 1) % len(SHOW_CYCLE), self.player.time_s
            self.display(self.player.step(dt))
            state = "stopping / stopped" if self.player.stopped else self.player.behaviour
            self.status.content = f"**Behaviour:** {state} &nbsp; ({self.player.cycle_rate_hz} Hz)"
            delay = start + self.player.time_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.server.stop()


def run_show_command(args: argparse.Namespace) -> int:
    _check_rate_and_seconds(args)
    check_listen_address(args.host, args.port)  # before anything is served: viser would wait for ever
    load_robot(args.robot)  # a bad name or path is one line before a server starts
    show = RobotShow(args.robot, host=args.host, port=args.port, cycle_rate_hz=args.cycle_rate)
    print(f"shadowpsr robot show: {show.model.name} at http://{args.host}:{show.server.get_port()} (Ctrl-C to stop)",
          flush=True)
    if args.behaviour:
        show.hold(args.behaviour)
    try:
        show.run(args.seconds)
    finally:
        show.close()
    return 0
