"""A screenshot of `shadowpsr replay` (how docs/replay.png is made): the review layout in the web viewer.

Records a short session on the embedded default (synthetic camera, perception, simulated WAM;
a note, the first phase stopped early, the second run to its end) into a temporary data
folder, or takes ``--session ID --data-dir DIR``; serves it with ``shadowpsr replay --web``
(the viewer's servers on 127.0.0.1) and photographs the web viewer in Debian's headless
chromium, where WebGL runs on SwiftShader (the viewer says "software rasterizer"):

    python benchmarks/replay_screenshot.py /tmp/replay.png [--wait 60]

The page is photographed after ``--wait`` seconds (the software renderer needs a while to
decode and draw everything on a busy machine).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def record_demo_session(data_dir: Path) -> str:
    """A short session with everything the replay shows; returns its ID."""
    sys.path.insert(0, str(ROOT))
    from sessions.embedded import build_embedded_loop
    from sessions.protocol import ProtocolConfig, StudyProtocol, paper_phases
    from sessions.session import Session, open_participant
    from sessions.storage import Store

    store = Store(data_dir)
    participant = open_participant(store, "simulated", "full-video")
    protocol = StudyProtocol(participant, ProtocolConfig(phases=paper_phases(12.0)))
    session = Session(store, protocol, build_embedded_loop(seed=3, calibration_seconds=9.0))
    session.add_note("participant sat down, marker on the right wrist")
    session.calibrate()
    session.start_phase()
    for _ in range(200):
        session.tick()
    session.add_note("participant laughed")
    session.stop_phase(reason="stopped by the experimenter")
    session.submit_survey({"q1": 5, "q2": 4, "q3": "I led with Nod and it followed"})
    session.run_phase()
    session.submit_survey({"q1": 3, "q2": 2, "q3": "I did the opposite of the robot"})
    session.close()
    store.close()
    return session.session_id


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--session", default=None, help="an existing session (with --data-dir)")
    parser.add_argument("--data-dir", default=None)
    parser.add_argument("--wait", type=float, default=60.0, help="seconds before the screenshot")
    args = parser.parse_args()
    data_dir = Path(args.data_dir or tempfile.mkdtemp(prefix="shadowpsr-replay-demo-"))
    started = time.monotonic()
    session_id = args.session or record_demo_session(data_dir)
    print(f"{time.monotonic() - started:6.1f} s  session {session_id} in {data_dir}", flush=True)
    grpc, web = free_port(), free_port()
    replay = subprocess.Popen([sys.executable, "-m", "app.cli", "replay", session_id, "--web", "--port", str(grpc),
                               "--web-port", str(web), "--data-dir", str(data_dir)], cwd=ROOT,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        from playwright.sync_api import sync_playwright

        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1440, "height": 900})
            for _ in range(60):  # the viewer's server takes a moment to start
                try:
                    page.goto(url, timeout=10_000)
                    break
                except Exception:
                    time.sleep(1.0)
            time.sleep(args.wait)
            page.screenshot(path=args.out, timeout=180_000)
            browser.close()
        print(f"{time.monotonic() - started:6.1f} s  screenshot {args.out}", flush=True)
    finally:
        replay.terminate()
        replay.wait(timeout=30)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
