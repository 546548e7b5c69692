"""The ROS 2 driver against the fake joint_trajectory_controller: tracking error and e-stop stopping time.

The controller and arm run in a child process (benchmarks/ros2_lab.py), as a lab's would;
this process runs what the project runs: robot.GesturePlayer at the loop's rate feeding
Ros2TrajectoryDriver in real time. DDS is confined to loopback.

- Tracking: Nod, Talk, None in turn; for every command, |measured - commanded| per joint,
  the measured joints (from /joint_states) interpolated at the time the command was
  scheduled on the arm. Figures: max, p99, p50 over all joints and commands [rad].
- E-stop: during a Nod, ``emergency_stop()``; the stopping time is from the call until the
  measured joints stay within 0.5 mrad of where they end, and the travel is how far they
  move after the call. Each run then re-arms, moves back to rest (``move_to``) and goes on.
- ``--sweep``: tracking for other leads and command rates (what streaming tolerates).

The fake arm is a first-order servo (time constant ``--servo``, default 20 ms) publishing
joint states at ``--rate`` Hz (default 200): the figures are this driver on that model of
an arm, not of a real WAM. Timings on a shared machine: report the load average with them.

    python benchmarks/ros2_arm.py [--robot wam4] [--seconds 12] [--stops 10] [--sweep] [--servo 0.02] [--rate 200]
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ros2_lab import LabProcess  # noqa: E402  (benchmarks/ros2_lab.py, beside this file)


def tracking(model, namespace: str, domain_id: int, seconds: float, dt: float, lead_s: float) -> dict:
    """Stream Nod, Talk, None (``seconds`` each, None half) and measure commanded vs measured."""
    from robot.drivers import DriverStateError
    from robot.gestures import GesturePlayer
    from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver

    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=domain_id, lead_s=lead_s))
    driver.connect()
    player = GesturePlayer(model)
    spans = []
    try:
        start, t = time.monotonic(), 0.0
        try:
            for behaviour, length in (("Nod", seconds), ("Talk", seconds), ("None", seconds / 2)):
                player.set_behaviour(behaviour)
                first = len(driver.sent_history())
                for _ in range(int(round(length / dt))):
                    t += dt
                    driver.command(player.step(dt), t)
                    delay = start + t - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                spans.append((behaviour, first, len(driver.sent_history())))
        except DriverStateError:  # the watchdog stopped the arm (reported as the fault)
            spans.append((behaviour, first, len(driver.sent_history())))
        time.sleep(lead_s + 0.3)
        sent = driver.sent_history()
        errors = command_errors(sent, driver.measurement_history(), model.nq)
        result = {"lead_s": lead_s, "dt": dt, "commands": len(sent), "slips": driver.slips, "fault": driver.fault}
        commanded = np.array([q for _, _, q in sent])
        moving = np.ptp(commanded, axis=0) > 1e-3  # joints the gestures move (WAM: joints 2 and 4)
        result["moving_joints"] = [model.joint_names[j] for j in np.flatnonzero(moving)]
        for behaviour in ("all", "Nod", "Talk", "None"):
            result[behaviour] = {"max": float("nan"), "p99": float("nan"), "p50": float("nan")}
        for behaviour, first, last in [("all", 0, len(sent))] + spans:
            values = errors[first:last][np.isfinite(errors[first:last]).all(axis=1)][:, moving].ravel()
            if values.size:
                result[behaviour] = {"max": float(values.max()), "p99": float(np.percentile(values, 99)),
                                     "p50": float(np.percentile(values, 50))}
        return result
    finally:
        driver.close()


def command_errors(sent: list, history: list, nq: int) -> np.ndarray:
    """|measured - commanded| (commands, nq) [rad]: each sent command against the measured joints
    (/joint_states) interpolated at the ROS time it was scheduled on the arm (NaN outside them)."""
    stamps = np.array([m.stamp_s for m in history])
    measured = np.array([m.positions for m in history])
    errors = np.full((len(sent), nq), np.nan)
    for k, (_, when, q) in enumerate(sent):
        if stamps[0] <= when <= stamps[-1]:
            errors[k] = np.abs([np.interp(when, stamps, measured[:, j]) for j in range(nq)] - q)
    return errors


def peak_nod_speed(model, dt: float) -> float:
    """The fastest joint speed [rad/s] of a steady Nod as the player commands it (offline, no ROS)."""
    from robot.gestures import GesturePlayer

    player = GesturePlayer(model)
    player.set_behaviour("Nod")
    q = [player.step(dt) for _ in range(int(12 / dt))]
    return float(np.abs(np.diff(q[-int(6 / dt):], axis=0)).max() / dt)


def stopping(model, namespace: str, domain_id: int, runs: int, seed: int) -> list[dict]:
    """``runs`` emergency stops during a Nod, each at a moment of near-peak joint speed.

    Per stop: the time from the call until the hold message left the driver, the time the
    arm needed to come to rest (measured joint speed below 1 mrad/s from then on, from
    /joint_states), and how far the measured joints moved after the call.
    """
    from robot.drivers import DriverStateError
    from robot.gestures import GesturePlayer
    from robot.ros2_driver import Ros2DriverConfig, Ros2TrajectoryDriver

    rng = random.Random(seed)
    dt = 0.04
    fast = 0.8 * peak_nod_speed(model, dt)
    driver = Ros2TrajectoryDriver(model, Ros2DriverConfig(namespace=namespace, domain_id=domain_id))
    driver.connect()
    results: list[dict] = []
    watchdog_stops = []
    try:
        while len(results) < runs and len(watchdog_stops) < runs:
            try:
                results.append(one_stop(driver, model, rng, dt, fast, GesturePlayer))
            except DriverStateError as error:  # the watchdog stopped the arm first (a loaded machine)
                watchdog_stops.append(driver.fault or str(error))
                time.sleep(0.5)
            driver.resume()
            driver.move_to(model.rest)
    finally:
        driver.close()
    for reason in watchdog_stops:
        print(f"  (a run was stopped by the driver's watchdog instead: {reason})")
    return results


def one_stop(driver, model, rng: random.Random, dt: float, fast: float, player_class) -> dict:
    """Stream a Nod until a fast moment, stop there, and measure (see ``stopping``)."""
    player = player_class(model)
    player.set_behaviour("Nod")
    start, t, previous = time.monotonic(), 0.0, player.q
    not_before = rng.uniform(2.0, 7.0)  # a random cycle phase among the fast moments
    stop_at = None
    while stop_at is None or t < stop_at:
        t += dt
        q = player.step(dt)
        driver.command(q, t)
        delay = start + t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if stop_at is None and t > not_before and np.abs(q - previous).max() / dt >= fast:
            stop_at = t + driver.config.lead_s  # the arm runs lead_s behind: stop when it is there
        previous = q
    called = time.monotonic()
    driver.emergency_stop()
    return stop_figures(driver, called)


def stop_figures(driver, called: float) -> dict:
    """After an emergency stop called at ``called`` (time.monotonic()): wait 1 s, then the figures
    of ``stopping`` from the driver's joint-state history."""
    published = driver.last_sent()[0]
    time.sleep(1.0)
    history = driver.measurement_history()
    before = [m for m in history if m.received_s < called][-1]
    after = [m for m in history if m.received_s >= called]
    stamps = np.array([m.stamp_s for m in after])
    positions = np.array([m.positions for m in after])
    speeds = np.abs(np.diff(positions, axis=0)).max(axis=1) / np.diff(stamps)
    moving = np.flatnonzero(speeds >= 1e-3)
    rest_index = int(moving[-1]) + 1 if moving.size else 0
    return {
        "speed_at_call_rad_s": float(np.abs(before.velocities).max()),
        "to_publish_ms": (published - called) * 1000,
        "stopping_time_s": float(after[rest_index].received_s - called),
        "travel_rad": float(np.abs(positions - before.positions).max()),
        "hold_stamp_s": driver.stops[-1].stamp_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=12.0, help="seconds of Nod and of Talk (None: half)")
    parser.add_argument("--stops", type=int, default=10)
    parser.add_argument("--sweep", action="store_true")
    parser.add_argument("--servo", type=float, default=0.02, help="fake arm servo time constant [s]")
    parser.add_argument("--rate", type=float, default=200.0, help="fake joint state rate [Hz]")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--robot", default="wam4", help="wam4, wam7, panda, ur5 or a URDF path")
    args = parser.parse_args()
    from robot.model import RobotModel

    model = RobotModel.load(args.robot)
    domain_id = random.Random(os.getpid()).randrange(11, 200)
    namespace = f"/bench{os.getpid()}"
    lab = LabProcess(namespace, domain_id, servo_time_constant_s=args.servo, rate_hz=args.rate, robot=args.robot)
    try:
        print(f"{model.name}; fake arm: servo {args.servo * 1000:g} ms, joint states {args.rate:g} Hz; load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        main_run = tracking(model, namespace, domain_id, args.seconds, 0.04, 0.12)
        print(f"tracking, 25 Hz commands, lead 0.12 s: {main_run['commands']} commands, {main_run['slips']} late, "
              f"fault {main_run['fault']}; error over the moving joints {', '.join(main_run['moving_joints'])}")
        for behaviour in ("all", "Nod", "Talk", "None"):
            row = main_run[behaviour]
            print(f"  {behaviour:<5} |measured - commanded| max {row['max'] * 1000:.2f} mrad, "
                  f"p99 {row['p99'] * 1000:.2f} mrad, p50 {row['p50'] * 1000:.2f} mrad")
        if args.sweep:
            print("sweep (Nod/Talk/None, 6 s each): lead, command rate -> max / p99 [mrad], late commands")
            for lead, dt in ((0.05, 0.04), (0.25, 0.04), (0.12, 0.02), (0.12, 0.1), (0.3, 0.1)):
                run = tracking(model, namespace, domain_id, 6.0, dt, lead)
                print(f"  lead {lead:.2f} s, {1 / dt:>4.0f} Hz: {run['all']['max'] * 1000:6.2f} / "
                      f"{run['all']['p99'] * 1000:6.2f}, late {run['slips']}, fault {run['fault']}")
        if args.stops:
            stops = stopping(model, namespace, domain_id, args.stops, args.seed)
    finally:
        report = lab.stop()
    if args.stops:
        arrivals = {round(stamp, 6): arrived for arrived, stamp in report["arrivals"]}
        transit = [(arrivals[round(s["hold_stamp_s"], 6)] - s["hold_stamp_s"]) * 1000 for s in stops
                   if round(s["hold_stamp_s"], 6) in arrivals]
        times = np.array([s["stopping_time_s"] for s in stops])
        travel = np.array([s["travel_rad"] for s in stops])
        speeds = np.array([s["speed_at_call_rad_s"] for s in stops])
        publish = np.array([s["to_publish_ms"] for s in stops])
        print(f"e-stop ({len(stops)} stops, seed {args.seed}; measured joint speed at the call "
              f"{speeds.min():.3f}-{speeds.max():.3f} rad/s):")
        print(f"  call -> hold published: max {publish.max():.2f} ms; published -> at the controller: "
              f"max {max(transit) if transit else float('nan'):.2f} ms ({len(transit)} matched)")
        print(f"  call -> arm at rest (< 1 mrad/s): median {np.median(times) * 1000:.0f} ms, max {times.max() * 1000:.0f} ms; "
              f"travel after the call: max {travel.max() * 1000:.2f} mrad")
    print(f"controller: {report['received']} messages, {len(report['rejected'])} rejected; "
          f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
