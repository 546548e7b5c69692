"""The console in Debian's chromium (playwright): a whole study session as a lab would run it.

The whole protocol on the embedded default (synthetic camera + real perception + simulated
WAM): the experimenter registers, records each gesture of the calibration, starts a phase
with the `S` key, stops it early through its confirmation; the participant's screen shows
only "please wait" during the phase and the survey after it; in the second phase the
experimenter's browser is killed (SIGKILL, its page never closes) and the phase must pause; an observer
takes the role through its confirmation, resumes with `P`, and the session completes. A
second test has an observer stop the robot with `Esc`. Each test is one short session.

Screenshots go to a temporary folder, or to $SHADOWPSR_SCREENSHOTS (how docs/console-*.png
are made). Skipped where /usr/bin/chromium is missing unless SHADOWPSR_REQUIRE_BROWSER=1.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import time
from pathlib import Path

import pytest

from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController
from app.console.server import ConsoleServer
from sessions.protocol import ABORTED, COMPLETED, PAUSED, READY, RUNNING, SURVEY

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}

pytestmark = pytest.mark.browser

# The page helpers shared with benchmarks/console_screenshot.py (how docs/console.png is made).
_spec = importlib.util.spec_from_file_location(
    "console_screenshot", Path(__file__).resolve().parents[1] / "benchmarks" / "console_screenshot.py")
SCREENSHOT = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(SCREENSHOT)


def _require_browser() -> None:
    if CHROMIUM.exists():
        return
    if os.environ.get("SHADOWPSR_REQUIRE_BROWSER") == "1":
        pytest.fail(f"{CHROMIUM} is missing and SHADOWPSR_REQUIRE_BROWSER=1")
    pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium); set SHADOWPSR_REQUIRE_BROWSER=1 to fail")


def _quick_embedded_loop(seed: int, intent: str, robot: str, camera: str):
    """The console's default loop (sessions.embedded.build_console_loop on the synthetic camera)
    with a shorter synthetic calibration clip, to keep the test short."""
    from sessions.embedded import CONSOLE_READ_TIMEOUT_S, build_embedded_loop

    return build_embedded_loop(seed=seed, intent=intent, robot=robot, calibration_seconds=9.0,
                               read_timeout_s=CONSOLE_READ_TIMEOUT_S)


def _arm_loop(seed: int, intent: str, robot: str, camera: str):
    from sessions.embedded import build_behaviour_loop

    return build_behaviour_loop(seed=seed, intent=intent, robot="wam4")


def _wait(predicate, timeout_s: float = 40.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.1)


def _shots(tmp_path: Path) -> Path:
    folder = Path(os.environ.get("SHADOWPSR_SCREENSHOTS") or tmp_path / "screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _snap(page, path: Path) -> None:
    page.evaluate(SCREENSHOT.HIDE_NOTICES)
    time.sleep(0.3)
    page.screenshot(path=str(path))


def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(") ", 1)[1].split()[1])
            table[int(entry.name)] = (parent, (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"))
        except (OSError, IndexError, ValueError):
            continue
    return table


def _kill_browser(marker: str) -> None:
    """SIGKILL the chromium launched with ``marker`` and every process under it: a browser that
    crashes (or a laptop that dies) without closing its page."""
    import signal

    table = _processes()
    doomed = {pid for pid, (_, command) in table.items() if marker in command}
    assert doomed, f"no process with {marker}"
    grew = True
    while grew:
        children = {pid for pid, (parent, _) in table.items() if parent in doomed} - doomed
        doomed |= children
        grew = bool(children)
    for pid in doomed:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass



def _choose(page, label: str, value: str) -> None:
    """Choose ``value`` in the console's dropdown labelled ``label`` as a person would (open, click)."""
    SCREENSHOT.field(page, label).click()
    page.get_by_role("option", name=value, exact=True).click()


def test_the_whole_protocol_with_the_experimenter_page_killed_mid_phase(tmp_path: Path) -> None:
    _require_browser()
    from playwright.sync_api import sync_playwright

    shots = _shots(tmp_path)
    controller = ConsoleController(tmp_path / "data", phase_seconds=20.0, loop_factory=_quick_embedded_loop)
    console = ConsoleServer(ConsoleConfig(port=0), controller)
    console.start()
    try:
        with sync_playwright() as playwright:
            marker = f"--shadowpsr-experimenter-{os.getpid()}"  # a switch chromium ignores: finds its processes
            experimenter_browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                                              args=[*CHROMIUM_ARGS, marker])
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
            experimenter = experimenter_browser.new_page(viewport=VIEWPORT)
            experimenter.set_default_timeout(60_000)
            experimenter.goto(console.url)
            field = functools.partial(SCREENSHOT.field, experimenter)
            button = functools.partial(SCREENSHOT.button, experimenter)
            button("Register participant").wait_for()
            assert field("Participant ID").input_value() == "sim-001"  # a fresh ID, suggested
            button("Register participant").click()
            experimenter.get_by_text("CALIBRATION", exact=True).wait_for()
            for number, gesture in ((2, "Nod"), (3, "Talk"), (4, "None")):
                button(f"{number}. Record {gesture}").click()
                experimenter.get_by_text(f"{gesture}:", exact=False).first.wait_for()
            experimenter.get_by_text("frames recognised").first.wait_for()
            button("5. Finish calibration").click()
            # a recording judged worse than the calibration in use is held back once, said so, and
            # installed by a second Finish (the wizard's rule); which happens depends on the frames
            ready, held_back = experimenter.get_by_text("READY", exact=True), experimenter.get_by_text("kept the calibration in use")
            ready.or_(held_back).first.wait_for()
            if not ready.is_visible():
                button("5. Finish calibration").click()
                ready.wait_for()

            participant = browser.new_page(viewport=VIEWPORT)
            participant.set_default_timeout(60_000)
            participant.goto(console.url)
            SCREENSHOT.button(participant, "Use this screen for the participant").click()
            participant.get_by_text("Please wait").wait_for()

            experimenter.locator("body").click(position={"x": 900, "y": 60})  # no field has the cursor
            experimenter.keyboard.press("s")  # Start phase (S)
            _wait(lambda: controller.state == RUNNING)
            experimenter.get_by_text("RUNNING", exact=True).wait_for()
            time.sleep(2.0)
            _snap(participant, shots / "console-participant-phase.png")
            assert "imitate" not in participant.inner_text("body")

            experimenter.keyboard.press("x")  # Stop phase early (X): asks first
            experimenter.get_by_text("Stop the phase early?").wait_for()
            _snap(experimenter, shots / "console-confirm-stop.png")
            assert controller.state == RUNNING
            button("Stop the phase").click()
            _wait(lambda: controller.state == SURVEY)
            participant.get_by_text("A few questions (part 1 of 2)").wait_for()
            _choose(participant, "Q1 The robot could recognize", "5")
            _choose(participant, "Q2 The robot could understand", "4")
            SCREENSHOT.field(participant, "Q3 Briefly describe").fill("I led with Nod and waited for it to follow")
            _snap(participant, shots / "console-participant-survey.png")
            assert "imitate" not in participant.inner_text("body")
            observer = browser.new_page(viewport=VIEWPORT)  # joins between the phases
            observer.set_default_timeout(60_000)
            observer.goto(console.url)
            SCREENSHOT.button(observer, "EMERGENCY STOP (Esc)").wait_for()
            SCREENSHOT.button(participant, "Submit survey").click()
            _wait(lambda: controller.state == READY)

            button("Start phase (S)").click()
            _wait(lambda: controller.state == RUNNING)
            _wait(lambda: controller.live.snapshot()[4].steps >= 1)
            _kill_browser(marker)  # the experimenter's browser dies mid-phase
            _wait(lambda: controller.experimenter_id is None, timeout_s=30)  # its websocket closed with it
            _wait(lambda: controller.state == PAUSED, timeout_s=5)  # paused in the same step as the role was freed
            assert controller.status().paused_by == "no experimenter"
            steps_when_paused = controller.live.snapshot()[4].steps
            observer.get_by_text("No experimenter connected: phase paused").first.wait_for()
            SCREENSHOT.button(observer, "Take the experimenter role…").click()
            observer.get_by_text("Take the experimenter role?").wait_for()
            _snap(observer, shots / "console-confirm-role.png")
            SCREENSHOT.button(observer, "Take the role").click()
            SCREENSHOT.button(observer, "Resume (P)").wait_for()
            assert controller.state == PAUSED and controller.live.snapshot()[4].steps == steps_when_paused
            observer.locator("body").click(position={"x": 900, "y": 60})
            observer.keyboard.press("p")  # Resume (P)
            _wait(lambda: controller.state == RUNNING)
            _wait(lambda: controller.state == SURVEY, timeout_s=90)  # the phase ends by its time
            participant.get_by_text("A few questions (part 2 of 2)").wait_for()
            SCREENSHOT.field(participant, "Q3 Briefly describe").fill("I did something else each time")
            SCREENSHOT.button(participant, "Submit survey").click()  # the ratings still say "no answer": refused
            participant.get_by_text("choose an answer from 1 to 6").first.wait_for()
            assert controller.state == SURVEY
            _choose(participant, "Q1 The robot could recognize", "2")
            _choose(participant, "Q2 The robot could understand", "3")
            SCREENSHOT.button(participant, "Submit survey").click()
            _wait(lambda: controller.state == COMPLETED)
            participant.get_by_text("Thank you!").wait_for()
            observer.get_by_text("COMPLETED", exact=True).wait_for()
            browser.close()
        session = controller.session
        assert session is not None
        surveys = controller.store.surveys(session.session_id)
        assert [s["q3"] for s in surveys] == ["I led with Nod and waited for it to follow", "I did something else each time"]
        assert [(s["q1"], s["q2"]) for s in surveys] == [(5, 4), (2, 3)]  # what was chosen, nothing preset
        phases = controller.store.phases(session.session_id)
        assert [p["end_reason"] for p in phases] == ["stopped by the experimenter", "elapsed"]
        events = [t["event"] for t in controller.store.transitions(session.session_id)]
        assert events.count("pause") == 1 and events.count("resume") == 1
        notes = " ".join(n["text"] for n in controller.store.notes(session.session_id))
        assert "disconnected; the phase was paused" in notes and "took the experimenter role (confirmed)" in notes
        assert (shots / "console-participant-survey.png").stat().st_size > 10_000
    finally:
        console.stop()


def test_an_observer_stops_the_robot_with_escape(tmp_path: Path) -> None:
    _require_browser()
    from playwright.sync_api import sync_playwright

    shots = _shots(tmp_path)
    controller = ConsoleController(tmp_path / "data", phase_seconds=60.0, loop_factory=_arm_loop)
    controller.claim_experimenter(-1)  # the test itself is the experimenter; the browser observes
    console = ConsoleServer(ConsoleConfig(port=0), controller)
    console.start()
    try:
        controller.new_participant(-1, "P-estop", "full-video", ("imitate", "non-imitate"))
        controller.finish_calibration(-1)
        controller.start_phase(-1)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
            observer = browser.new_page(viewport=VIEWPORT)
            observer.set_default_timeout(60_000)
            observer.goto(console.url)
            SCREENSHOT.button(observer, "EMERGENCY STOP (Esc)").wait_for()
            assert SCREENSHOT.button(observer, "Register participant").count() == 0  # it observes
            assert SCREENSHOT.field(observer, "Note").count() == 0
            observer.get_by_text("RUNNING", exact=True).wait_for()
            observer.keyboard.press("Escape")
            _wait(lambda: controller.state == ABORTED, timeout_s=20)
            observer.get_by_text("EMERGENCY STOP: the robot is stopped").wait_for()
            _snap(observer, shots / "console-observer-estop.png")
            browser.close()
        session = controller.session
        assert session is not None and session.robot_stopped
        abort = next(t for t in controller.store.transitions(session.session_id) if t["event"] == "abort")
        assert abort["detail"].startswith("emergency stop (observer, client")
    finally:
        console.stop()
