"""The console in Debian's chromium (playwright): a session with the simulated participant.

Loads the console, registers a participant, calibrates, starts the first phase on the
embedded default (synthetic camera + real perception + simulated WAM), sees the gesture
label and the PSR panel change, stops the phase, answers the survey in the browser, and
saves a screenshot. Skipped where /usr/bin/chromium is missing unless
SHADOWPSR_REQUIRE_BROWSER=1 (then it fails).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import re
import time
from pathlib import Path

import pytest

from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController
from app.console.server import ConsoleServer
from sessions.protocol import READY

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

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


def _changes(read, timeout_s: float) -> tuple[str, str]:
    """Two different values of ``read()`` within ``timeout_s``."""
    first = read()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(0.25)
        now = read()
        if now != first:
            return first, now
    raise AssertionError(f"{first!r} did not change in {timeout_s} s")


def test_a_session_in_the_browser(tmp_path: Path) -> None:
    _require_browser()
    from playwright.sync_api import sync_playwright

    controller = ConsoleController(tmp_path / "data", phase_seconds=300.0, loop_factory=_quick_embedded_loop)
    console = ConsoleServer(ConsoleConfig(port=0), controller)
    console.start()
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1440, "height": 900})
            page.set_default_timeout(40_000)
            page.goto(console.url)

            field = functools.partial(SCREENSHOT.field, page)
            button = functools.partial(SCREENSHOT.button, page)
            button("Register participant").wait_for()
            field("Participant ID").fill("sim-browser-01")
            button("Register participant").click()
            page.get_by_text("CALIBRATION", exact=True).wait_for()
            button("2. Record Talk").click()
            page.get_by_text("still to record").wait_for()
            button("3. Finish calibration").click()
            page.get_by_text("READY", exact=True).wait_for()
            button("Start phase").click()
            page.get_by_text("RUNNING", exact=True).wait_for()

            label = page.get_by_text(re.compile(r"^gesture: "))
            label.wait_for()
            before, after = _changes(lambda: label.inner_text().split(" p =")[0], 25.0)
            assert before != after
            psr = page.locator("p", has_text="One-step error").first
            psr_before, psr_after = _changes(psr.inner_text, 5.0)
            assert "vs naive" in psr_after
            assert page.get_by_text("Table II prefix").is_visible()
            page.screenshot(path=str(tmp_path / "console-running.png"))

            button("Stop phase (go to survey)").click()
            page.get_by_text("SURVEY", exact=True).wait_for()
            field("Q3 Briefly describe").fill("I led with Nod and waited for the robot to follow")
            button("Submit survey").click()
            page.get_by_text("READY", exact=True).wait_for()
            page.get_by_text("non-imitate", exact=True).first.wait_for()  # the next phase is up
            browser.close()
        assert controller.state == READY and controller.session is not None
        session_id = controller.session.session_id
        surveys = controller.store.surveys(session_id)
        assert len(surveys) == 1 and "waited for the robot" in surveys[0]["q3"]
        assert controller.store.step_count(session_id) > 0
        assert (tmp_path / "console-running.png").stat().st_size > 10_000
    finally:
        console.stop()
