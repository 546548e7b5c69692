"""Console benchmark: loop latency (frame in -> robot command out) and the server's CPU.

Runs the console in this process on the embedded default (synthetic camera, real
perception, simulated WAM) with the session recording on (Session always records: Rerun
.rrd + SQLite), drives one phase in real time at 30 fps, and connects one headless
chromium (the experimenter's view) plus optional raw websocket clients (extra observers
that receive everything a browser would, without rendering it). Prints:

- frame -> joint command: from the frame's arrival (camera read returned) to the joint command
  of that frame (perception, gesture player, driver) [ms], p50 / p99;
- frame -> behaviour command: on frames that end a step, from the frame's arrival to the next
  behaviour commanded to the robot (coding, PSR update, Algorithm 1) [ms], p50 / p99;
- whole tick with recording: everything one frame costs in the loop thread [ms] (the recording
  with the arm's poses and its shadow included);
- the same two on the loop thread's CPU clock, which a busy machine does not inflate;
- the loop's achieved frame rate, and the console process's CPU (% of one core, all its
  threads: loop, publisher, web server) over the measured window.

Goals: p99 <= 10 ms frame -> joint command at 30 fps with recording on (the arm's 3D poses
and its shadow included); CPU <= 50 % of one core with one client. It prints the load
average: figures taken on a loaded machine are indicative only.

    python benchmarks/console_latency.py [--seconds 20] [--observers 4] [--no-browser] [--loop-priority normal]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController
from app.console.server import ConsoleServer
from perception.frames import FramePacket
from robot.model import RobotModel
from perception.pipeline import GesturePipeline
from sessions.embedded import CONSOLE_READ_TIMEOUT_S, build_embedded_loop, default_controller_factory
from sessions.loop import InteractionLoop
from sessions.realtime import PRIORITY_CHOICES
from sessions.rig import RobotRig
from sessions.sensing import Camera, PersonCamera, PixelSensor

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
BENCH_CLIENT = -1  # the benchmark itself acts as the experimenter


class Timed:
    """Time stamps frame in and commands out (benchmark only), through a loop built with a
    timing camera and a timing rig around the embedded default's own (``loop_factory``).

    "Frame in" is the moment the camera hands the frame to the loop (the synthetic camera's
    own rendering of the person is the camera's time, not the loop's).
    """

    def __init__(self) -> None:
        self.frame_to_joint: list[float] = []
        self.frame_to_behaviour: list[float] = []
        self.frame_to_joint_cpu: list[float] = []  # the loop thread's CPU time over the same interval
        self._frame_start = 0.0
        self._frame_cpu = 0.0
        self.loop: InteractionLoop | None = None

    def loop_factory(self, seed: int, intent: str, robot: str, camera: str) -> InteractionLoop:
        """The console's default loop (synthetic camera) with the timing parts."""
        inner = build_embedded_loop(seed=seed, intent=intent, robot=robot, read_timeout_s=CONSOLE_READ_TIMEOUT_S)
        pixels = inner.pixel_sensor
        assert pixels is not None
        timed = self

        class TimedCamera:
            name = pixels.camera.name

            def read(self, timeout_s: float = 2.0) -> FramePacket | None:
                packet = pixels.camera.read(timeout_s)
                timed._frame_start, timed._frame_cpu = time.perf_counter(), time.thread_time()
                return packet

            def set_gesture(self, label: str) -> None:
                camera = pixels.camera
                assert isinstance(camera, PersonCamera)
                camera.set_gesture(label)

        class TimedRig:
            def __init__(self, rig: RobotRig) -> None:
                self.rig = rig

            @property
            def robot_model(self) -> RobotModel | None:
                return self.rig.robot_model

            def advance(self, dt_s: float, time_s: float) -> tuple[np.ndarray, np.ndarray]:
                out = self.rig.advance(dt_s, time_s)
                timed.frame_to_joint.append(time.perf_counter() - timed._frame_start)
                timed.frame_to_joint_cpu.append(time.thread_time() - timed._frame_cpu)
                return out

            def set_behaviour(self, name: str) -> None:
                self.rig.set_behaviour(name)
                if timed._frame_start:
                    timed.frame_to_behaviour.append(time.perf_counter() - timed._frame_start)

            def measured_behaviour(self) -> str | None:
                return self.rig.measured_behaviour()

            def emergency_stop(self) -> None:
                self.rig.emergency_stop()

        camera_: Camera = TimedCamera()
        sensor = PixelSensor(camera_, GesturePipeline(pixels.calibration), read_timeout_s=CONSOLE_READ_TIMEOUT_S)
        self.loop = InteractionLoop(inner.config, inner.person, default_controller_factory(seed, step_rate_hz=inner.config.step_rate_hz),
                                    sensor, TimedRig(inner.rig))
        return self.loop


def raw_observer(port: int, stop: threading.Event, received: list[int]) -> None:
    """An observer over a plain websocket: receives (and counts) everything, renders nothing."""
    import msgspec
    import viser
    from viser import _messages
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    hello = _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                          (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    ws.send(msgspec.msgpack.encode(hello.as_serializable_dict()))
    while not stop.is_set():
        try:
            received.append(len(ws.recv(timeout=0.5)))
        except TimeoutError:
            continue
    ws.close()


def percentiles(values: list[float]) -> str:
    if not values:
        return "n/a"
    ms = np.asarray(values) * 1000.0
    return f"p50 {np.percentile(ms, 50):6.2f} ms   p99 {np.percentile(ms, 99):6.2f} ms   (n = {len(ms)})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measured seconds of the running phase")
    parser.add_argument("--observers", type=int, default=0, help="extra raw websocket observers (0-8)")
    parser.add_argument("--no-browser", action="store_true", help="no chromium client")
    parser.add_argument("--loop-priority", choices=PRIORITY_CHOICES, default="realtime",
                        help="the console's loop thread scheduling (default realtime, as the console)")
    args = parser.parse_args()

    data = Path(tempfile.mkdtemp(prefix="shadowpsr-bench-"))
    timed = Timed()
    controller_ = ConsoleController(data, phase_seconds=3600.0, loop_factory=timed.loop_factory)
    console = ConsoleServer(ConsoleConfig(port=0, loop_priority=args.loop_priority), controller_)
    console.controller.claim_experimenter(BENCH_CLIENT)
    console.start()
    stop = threading.Event()
    threads, received = [], []
    playwright = browser = None
    try:
        controller = console.controller
        started = time.perf_counter()
        controller.new_participant(BENCH_CLIENT, "sim-bench", "full-video", ("imitate", "non-imitate"))
        print(f"session built in {time.perf_counter() - started:.1f} s (embedded loop, calibration clip)")
        controller.finish_calibration(BENCH_CLIENT)
        if not args.no_browser:
            from playwright.sync_api import sync_playwright

            playwright = sync_playwright().start()
            browser = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(console.url)
            page.get_by_text("READY", exact=True).wait_for(timeout=60_000)
        for _ in range(max(0, min(args.observers, 8))):
            thread = threading.Thread(target=raw_observer, args=(console.port, stop, received), daemon=True)
            thread.start()
            threads.append(thread)
        controller.start_phase(BENCH_CLIENT)
        time.sleep(2.0)  # warm up, then measure
        for series in (timed.frame_to_joint, timed.frame_to_behaviour, timed.frame_to_joint_cpu):
            series.clear()
        console.tick_durations_s.clear()
        console.tick_cpu_s.clear()
        assert timed.loop is not None
        frames_before = timed.loop.frame_index
        cpu_before, wall_before = time.process_time(), time.perf_counter()
        time.sleep(args.seconds)
        cpu, wall = time.process_time() - cpu_before, time.perf_counter() - wall_before
        frames = timed.loop.frame_index - frames_before
        ticks = list(console.tick_durations_s)
        clients = len(console.verified_clients())
        print(f"clients: {clients} verified ({'1 chromium' if browser else 'no chromium'} + {len(threads)} raw observers)")
        print(f"frame -> joint command:      {percentiles(timed.frame_to_joint)}")
        print(f"frame -> behaviour command:  {percentiles(timed.frame_to_behaviour)}")
        print(f"whole tick with recording:   {percentiles(ticks)}")
        print("  the same on the loop thread's CPU clock (what the work costs, whatever the load):")
        print(f"  frame -> joint command CPU: {percentiles(timed.frame_to_joint_cpu)}")
        print(f"  whole tick CPU:             {percentiles(list(console.tick_cpu_s))}")
        print(console.loop_priority.describe() if console.loop_priority else "loop thread: not started")
        print(f"loop rate: {frames / wall:.1f} frames/s (target 30)")
        print(f"console process CPU: {100.0 * cpu / wall:.0f}% of one core over {wall:.1f} s")
        print(f"load average (1, 5, 15 min): {' '.join(Path('/proc/loadavg').read_text().split()[:3])} "
              f"on {os.cpu_count()} cores (figures on a loaded machine are provisional)")
        if received:
            print(f"each raw observer received {sum(received) / max(1, len(threads)) / wall / 1000:.0f} kB/s")
    finally:
        stop.set()
        if browser is not None:
            browser.close()
        if playwright is not None:
            playwright.stop()
        console.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
