"""The console on a ROS 2 lab: camera topic and arm driver (how docs/console-ros2.png is made).

    python benchmarks/ros2_console_screenshot.py [--out docs/console-ros2.png] [--seconds 8]

Starts the lab side in a child process (benchmarks/ros2_lab.py: the fake
joint_trajectory_controller and a camera node publishing synthetic frames on
``<namespace>/image_raw``), then ``shadowpsr console --camera ros2:<namespace>/image_raw
--robot-driver ros2:<namespace>`` on a free loopback port, and drives it in Debian's headless
chromium (benchmarks/console_screenshot.py) as the experimenter would: registers a
participant, records the calibration from the topic's frames, starts the first phase and
saves the screenshot, scaled to ``--width`` pixels. DDS and the console stay on loopback.
"""

from __future__ import annotations

import argparse
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros2_lab import LabProcess  # noqa: E402


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "console-ros2.png"))
    parser.add_argument("--seconds", type=float, default=8.0, help="phase time before the screenshot")
    parser.add_argument("--width", type=int, default=1100, help="width of the saved PNG [px]")
    args = parser.parse_args()
    import cv2

    domain_id = random.Random(os.getpid()).randrange(11, 200)
    namespace = f"/lab{os.getpid()}"
    lab = LabProcess(namespace, domain_id, camera_fps=15.0)
    work = tempfile.TemporaryDirectory(prefix="shadowpsr-ros2-console-")
    env = dict(os.environ, HOME=work.name)
    port = free_port()
    command = [sys.executable, "-m", "app.cli", "console", "--port", str(port), "--data-dir", str(Path(work.name) / "data"),
               "--camera", f"ros2:{namespace}/image_raw", "--robot-driver", f"ros2:{namespace}", "--ros-domain-id",
               str(domain_id), "--ros-publish", "--phase-seconds", "120"]
    console = None
    try:
        for _ in range(20):  # the camera node renders its frames first: the console may find no publisher yet
            console = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            output = []
            while True:
                line = console.stdout.readline()  # type: ignore[union-attr]
                output.append(line)
                if not line or "open http" in line:
                    break
            if "open http" in line:
                print(line.strip(), flush=True)
                break
            console.wait()
            print("console did not start:", "".join(output).strip(), flush=True)
            time.sleep(5)
        else:
            raise RuntimeError("the console did not start")
        raw = str(Path(work.name) / "console.png")
        subprocess.run([sys.executable, str(ROOT / "benchmarks" / "console_screenshot.py"), f"http://127.0.0.1:{port}", raw,
                        "--seconds", str(args.seconds), "--participant", "P01"], env=env)
        for source, target in ((raw, args.out), (raw.removesuffix(".png") + "-calibration.png",
                                                 args.out.removesuffix(".png") + "-calibration.png")):
            if not Path(source).is_file():  # a later stage failed (printed above): keep what was taken
                print(f"not taken: {target}", flush=True)
                continue
            image = cv2.imread(source)
            height = int(round(image.shape[0] * args.width / image.shape[1]))
            small = cv2.resize(image, (args.width, height), interpolation=cv2.INTER_AREA)
            cv2.imwrite(target, small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            print(f"saved {target} ({args.width}x{height})", flush=True)
    finally:
        if console is not None and console.poll() is None:
            console.terminate()
            try:
                console.wait(timeout=30)
            except subprocess.TimeoutExpired:
                console.kill()
        lab.stop()
        work.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
