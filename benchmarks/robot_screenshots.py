"""Screenshots of the arm in each gesture (viser in headless chromium) and the shadow figures in docs/.

Run: python benchmarks/robot_screenshots.py [--robot wam4] [--out docs]
Writes robot-nod.png, robot-talk.png, robot-none.png (the viser view of `shadowpsr robot show`
at the peak of each gesture), robot-shadow.png (shadow frames) and robot-gestures.png
(the gesture design: end-point strokes, joint trajectories, shadows). Prints what it wrote.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.commands_robot import RobotShow  # noqa: E402
from robot.gesture_library import BEHAVIOURS, gestures_for  # noqa: E402
from robot.model import RobotModel  # noqa: E402
from robot.shadow import render_shadow  # noqa: E402

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SCREENSHOT_NOTES = {
    "Nod": "bottom of the dip: head 3 cm down, beak pitched down",
    "Talk": "head jutted 1.9 cm forward, beak tilted up",
    "None": "rest pose, still",
}
PEAK_PHASE = np.pi / 2  # the first extreme of each stroke (head down for Nod, forward for Talk)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def browser_screenshots(robot: str, out: Path, prefix: str = "robot") -> list[Path]:
    from playwright.sync_api import sync_playwright

    port = free_port()
    show = RobotShow(robot, port=port)
    gestures = show.player.gestures
    written = []
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 900, "height": 640})
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("text=Connected", timeout=30000)
            page.wait_for_timeout(5000)  # load the meshes and draw the first frames
            dismiss_notifications(page)
            for name in BEHAVIOURS:
                q = show.model.rest + gestures[name].offset(PEAK_PHASE)
                show.status.content = f"**Behaviour:** {name} ({SCREENSHOT_NOTES[name]})"
                show.display(q)
                page.wait_for_timeout(2500)
                path = out / f"{prefix}-{name.lower()}.png"
                page.screenshot(path=str(path))
                shrink_png(path, 720)
                written.append(path)
            browser.close()
    finally:
        show.close()
    return written


def dismiss_notifications(page) -> None:
    """Close viser's "software WebGL" notice so it does not cover the view."""
    page.add_style_tag(content=".mantine-Notifications-root, .mantine-Notification-root { display: none !important; }")
    page.wait_for_timeout(300)


def shrink_png(path: Path, width: int) -> None:
    image = cv2.imread(str(path))
    scale = width / image.shape[1]
    if scale < 1:
        image = cv2.resize(image, (width, int(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def shadow_sheet(robot: str, out: Path) -> Path:
    """Rows: Nod and Talk; columns: phases through one cycle; the last column is the rest pose."""
    model = RobotModel.load(robot)
    gestures = gestures_for(model)
    phases = [np.pi / 2, 0.0, 3 * np.pi / 2]
    labels = ["stroke out", "rest", "stroke back"]
    tiles = []
    for name in ("Nod", "Talk"):
        row = []
        for phase, label in zip(phases, labels):
            image = render_shadow(model, model.rest + gestures[name].offset(phase), size=(320, 240), bgr=True)
            cv2.putText(image, f"{name}: {label}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (40, 40, 200), 1, cv2.LINE_AA)
            image[:, -1] = 120  # a thin frame between the tiles
            image[-1, :] = 120
            row.append(image)
        tiles.append(np.hstack(row))
    path = out / "robot-shadow.png"
    cv2.imwrite(str(path), np.vstack(tiles), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path


def gesture_figure(out: Path) -> Path:
    """The gesture design: wall-plane end-point strokes of every arm, WAM joint trajectories, shadow overlay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phases = np.linspace(0, 2 * np.pi, 200)
    figure, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    colours = {"Nod": "tab:blue", "Talk": "tab:orange"}
    for robot, style in (("wam4", "-"), ("wam7", ":"), ("panda", "--"), ("ur5", "-.")):
        model = RobotModel.load(robot)
        gestures = gestures_for(model)
        rest = model.end_point(model.rest)
        for name in ("Nod", "Talk"):
            path = np.array([model.end_point(model.rest + gestures[name].offset(p)) - rest for p in phases])
            axes[0].plot(100 * path[:, 1], 100 * path[:, 2], style, color=colours[name],
                         label=f"{name} ({robot})" if robot in ("wam4", "panda") else None)
    axes[0].plot([0], [0], "ko", label="rest")
    axes[0].set(xlabel="along the wall, towards the beak [cm]", ylabel="up [cm]", title="End-point strokes (wall plane)")
    axes[0].set_aspect("equal")
    axes[0].legend(fontsize=7)
    wam4 = RobotModel.load("wam4")
    gestures = gestures_for(wam4)
    seconds = phases / (2 * np.pi) * 5.0
    for name in ("Nod", "Talk"):
        offsets = gestures[name].offset(phases)
        axes[1].plot(seconds, offsets[:, 1], color=colours[name], label=f"{name} joint 2 (shoulder)")
        axes[1].plot(seconds, offsets[:, 3], "--", color=colours[name], label=f"{name} joint 4 (elbow)")
    axes[1].set(xlabel="time in one cycle at 0.2 Hz [s]", ylabel="offset from rest [rad]", title="4-DOF WAM joint offsets")
    axes[1].legend(fontsize=7)
    for axis, name in zip(axes[2:], ("Nod", "Talk")):
        overlay = np.full((300, 400, 3), 255, np.uint8)
        for phase, colour in ((3 * np.pi / 2, (235, 170, 120)), (np.pi / 2, (120, 40, 10))):
            mask = render_shadow(wam4, wam4.rest + gestures[name].offset(phase), size=(400, 300)) < 128
            overlay[mask] = colour
        axis.imshow(overlay[20:200, 120:400, ::-1])  # the head end of the silhouette
        axis.set(title=f"{name}: shadow at the stroke's two ends\n(dark: first half, light: second half)", xticks=[], yticks=[])
    figure.tight_layout()
    path = out / "robot-gestures.png"
    figure.savefig(path, dpi=80)
    plt.close(figure)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="wam4")
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--no-browser", action="store_true", help="only the shadow and design figures")
    parser.add_argument("--only-browser", action="store_true", help="only the viser screenshots")
    parser.add_argument("--prefix", default="robot", help="file name prefix of the screenshots")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    written = [] if args.only_browser else [shadow_sheet(args.robot, args.out), gesture_figure(args.out)]
    if not args.no_browser:
        written += browser_screenshots(args.robot, args.out, args.prefix)
    for path in written:
        print(f"{path} ({path.stat().st_size // 1024} kB)")
    print(f"done in {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
