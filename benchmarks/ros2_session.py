"""A headless two-phase study session on a ROS 2 arm: tracking, e-stop stopping time, the recording.

The fake joint_trajectory_controller and arm run in a child process (benchmarks/ros2_lab.py),
as a lab's would; this process runs what `shadowpsr session run --headless --robot-driver
ros2:/NS` runs: the embedded default loop (a simulated participant through the synthetic
camera and the gesture pipeline) whose rig is Ros2TrajectoryDriver, paced in real time by
the session (sessions.clock.Pacer), stored and recorded. DDS is confined to loopback.

- Session: two phases of ``--phase-seconds`` each (imitate, non-imitate); every command the
  driver streamed against the measured joints (/joint_states) interpolated at the time it
  was scheduled on the arm: max, p99, p50 over the joints the gestures move [mrad].
- Recording: the session's .rrd read back; every ``robot/q_measured`` row must be a
  /joint_states message the driver received (not the command), and lag its command.
- E-stop: ``--stops`` more sessions, each stopped with ``Session.emergency_stop`` at a
  random moment 2-7 s into its first phase while the arm moves fast; from the call until
  the measured joints stay below 1 mrad/s, and the travel after the call.

    python benchmarks/ros2_session.py [--phase-seconds 30] [--stops 3] [--seed 11] [--robot wam4]

The seed is the simulated participant's (none was tuned here). The fake arm is a
first-order servo (20 ms, joint states at 200 Hz): figures of the driver on that model of an
arm, not of a real WAM. Timings on a shared machine: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import functools
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ros2_arm import command_errors, stop_figures  # noqa: E402  (beside this file)
from ros2_lab import LabProcess  # noqa: E402

print = functools.partial(print, flush=True)  # noqa: A001  (progress as it happens)


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def make_session(store, seed: int, phases, driver, hardware, model):
    """The embedded default loop on the ROS 2 arm, as `session run` builds it."""
    from sessions.embedded import build_embedded_loop
    from sessions.protocol import ProtocolConfig, StudyProtocol
    from sessions.session import Session, open_participant

    loop = build_embedded_loop(seed=seed, intent="imitate", robot="wam4",
                               driver=driver)
    hardware.ready_arm(model)
    protocol = StudyProtocol(open_participant(store, "simulated"), ProtocolConfig(phases=phases))
    return Session(store, protocol, loop, extra_config={"seed": seed, "robot_driver": hardware.driver_spec})


def run_session(store, seed: int, phase_seconds: float, driver, hardware, model) -> dict:
    from sessions.protocol import PhaseSpec
    from sessions.recovery import scalar_rows
    from sessions import entities as E

    phases = (PhaseSpec("imitate", "imitate", phase_seconds), PhaseSpec("non-imitate", "non-imitate", phase_seconds))
    session = make_session(store, seed, phases, driver, hardware, model)
    first_sent = len(driver.sent_history())
    started = time.monotonic()
    state = session.run_protocol(speed="realtime")
    wall = time.monotonic() - started
    session.close()
    time.sleep(driver.config.lead_s + 0.3)
    sent = driver.sent_history()[first_sent:]
    history = driver.measurement_history()
    errors = command_errors(sent, history, model.nq)
    commanded = np.array([q for _, _, q in sent])
    moving = np.ptp(commanded, axis=0) > 1e-3
    values = errors[np.isfinite(errors).all(axis=1)][:, moving].ravel()
    measured = np.array(scalar_rows(session.recording_path, E.ROBOT_Q_MEASURED))
    recorded_commands = np.array(scalar_rows(session.recording_path, E.ROBOT_Q_COMMANDED))
    received = np.array([m.positions for m in history])
    nearest = np.array([np.abs(received - row).max(axis=1).min() for row in measured])
    return {
        "session": session.session_id, "state": state, "steps": store.step_count(session.session_id), "wall_s": wall,
        "clock_s": session.now_s, "commands": len(sent), "slips": driver.slips, "fault": driver.fault,
        "moving": [model.joint_names[j] for j in np.flatnonzero(moving)],
        "max": float(values.max()), "p99": float(np.percentile(values, 99)), "p50": float(np.percentile(values, 50)),
        "recorded_rows": len(measured), "rows_from_joint_states": int((nearest < 1e-12).sum()),
        "recorded_lag_max": float(np.abs(measured - recorded_commands).max()),
        "recording": str(session.recording_path),
    }


def stop_session(store, seed: int, rng: random.Random, driver, hardware, model) -> dict:
    """One session stopped by the experimenter's emergency stop while the arm moves fast."""
    from sessions.clock import Pacer
    from sessions.protocol import PhaseSpec

    session = make_session(store, seed, (PhaseSpec("imitate", "imitate", 60.0),), driver, hardware, model)
    session.calibrate()
    session.start_phase()
    pacer = Pacer(session.clock.frame_period_s)
    not_before = rng.uniform(2.0, 7.0)
    frames: list = []
    session.events.subscribe(lambda event: frames.append(event) if hasattr(event, "robot_q_commanded") else None)
    stop_at = None
    while stop_at is None or session.now_s < stop_at:
        if not session.tick():  # the driver stopped the arm itself (a starved machine): no figure
            session.close()
            return {"state": session.state, "fault": driver.fault or session.status().end_detail}
        pacer.wait()
        if stop_at is None and session.now_s > not_before and len(frames) > 1:
            speed = np.abs(frames[-1].robot_q_commanded - frames[-2].robot_q_commanded).max() * session.frame_rate_hz
            if speed >= 0.05:  # [rad/s] a fast moment of a gesture (peaks are ~0.1 rad/s)
                stop_at = session.now_s + driver.config.lead_s  # the arm runs lead_s behind
        if session.now_s > 40:
            raise RuntimeError("the arm never moved fast: did the participant stay still?")
    called = time.monotonic()
    session.emergency_stop(by="benchmark")
    figures = stop_figures(driver, called)
    figures["state"] = session.state
    session.close()
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--phase-seconds", type=float, default=30.0)
    parser.add_argument("--stops", type=int, default=3)
    parser.add_argument("--seed", type=int, default=11, help="the simulated participant's seed (reported, not tuned)")
    args = parser.parse_args()
    from app.ros_options import RosHardware
    from robot.model import RobotModel
    from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver
    from sessions.storage import Store

    os.environ.setdefault("RUST_LOG", "off")
    model = RobotModel.load("wam4")
    domain_id = random.Random(os.getpid()).randrange(11, 200)
    namespace = f"/session{os.getpid()}"
    lab = LabProcess(namespace, domain_id)
    work = tempfile.TemporaryDirectory(prefix="shadowpsr-ros2-session-")
    os.environ["HOME"] = work.name  # the rerun CLI (recording compaction) writes under $HOME
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=domain_id))
    hardware = RosHardware(f"ros2:{namespace}", driver)
    try:
        driver.connect()
        store = Store(Path(work.name) / "data")
        print(f"wam4 on the fake controller (servo 20 ms, joint states 200 Hz); seed {args.seed}; load {load()}")
        run = run_session(store, args.seed, args.phase_seconds, driver, hardware, model)
        print(f"session {run['session']}: {run['state']}, {run['steps']} steps, session clock {run['clock_s']:.1f} s in "
              f"{run['wall_s']:.1f} s of wall time; {run['commands']} commands, {run['slips']} late, fault {run['fault']}")
        print(f"  |measured - commanded| over {', '.join(run['moving'])}: max {run['max'] * 1000:.2f} mrad, "
              f"p99 {run['p99'] * 1000:.2f} mrad, p50 {run['p50'] * 1000:.2f} mrad")
        print(f"  recording: {run['recorded_rows']} rows of robot/q_measured, {run['rows_from_joint_states']} of them "
              f"exactly a received /joint_states message; recorded measured vs commanded up to "
              f"{run['recorded_lag_max'] * 1000:.1f} mrad (the arm runs {driver.config.lead_s:g} s behind)")
        rng = random.Random(args.seed)
        stops = []
        for k in range(args.stops):
            result = stop_session(store, args.seed + 1 + k, rng, driver, hardware, model)
            if "stopping_time_s" in result:
                stops.append(result)
            else:
                print(f"  (session {k + 1} was stopped by the driver first: {result['fault']})")
        if stops:
            times = np.array([s["stopping_time_s"] for s in stops]) * 1000
            travel = np.array([s["travel_rad"] for s in stops]) * 1000
            speeds = np.array([s["speed_at_call_rad_s"] for s in stops])
            publish = np.array([s["to_publish_ms"] for s in stops])
            print(f"e-stop ({len(stops)} sessions, seeds {args.seed + 1}-{args.seed + len(stops)}, states "
                  f"{sorted({s['state'] for s in stops})}; joint speed at the call {speeds.min():.3f}-{speeds.max():.3f} rad/s):")
            print(f"  Session.emergency_stop -> hold published: max {publish.max():.2f} ms; -> arm at rest (< 1 mrad/s): "
                  f"median {np.median(times):.0f} ms, max {times.max():.0f} ms; travel after the call max {travel.max():.2f} mrad")
        store.close()
    finally:
        driver.close()
        report = lab.stop()
        work.cleanup()
    print(f"controller: {report['received']} messages, {len(report['rejected'])} rejected; load {load()}")


if __name__ == "__main__":
    main()
