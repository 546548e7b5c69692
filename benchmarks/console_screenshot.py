"""Screenshots of a running console mid-session (how docs/console.png is made).

Start the console first (``shadowpsr console --port 8765 --data-dir /tmp/console-demo``), then

    python benchmarks/console_screenshot.py http://127.0.0.1:8765 /tmp/console.png [--seconds 25]

drives it in Debian's headless chromium as the experimenter would: registers a simulated
participant, records each gesture of the calibration (saving ``<out>-calibration.png``),
starts the first phase, waits, and saves ``<out>``. Prints the time of each stage.

``--wrong-marker`` makes a deliberately bad calibration instead: it first uses the wizard's
default marker colour (red, not the simulated person's band), records each gesture, and
saves ``<out>`` cropped to the wizard with its calibration quality report and warnings
(how docs/console-calibration-warning.png is made); the calibration is left open.
"""

from __future__ import annotations

import argparse
import time

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
HIDE_NOTICES = "document.querySelectorAll('[class*=Notification-root]').forEach(e => e.remove())"


def field(page, label: str):
    """The input of the console's GUI field with this label (viser's labels are not linked to inputs)."""
    row = page.locator("label", has_text=label).locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
    return row.locator("input, textarea").first


def button(page, name: str):
    return page.get_by_role("button", name=name)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("out")
    parser.add_argument("--seconds", type=float, default=25.0, help="phase time before the screenshot")
    parser.add_argument("--participant", default="sim-007")
    parser.add_argument("--wrong-marker", action="store_true",
                        help="use a marker colour that is not the band's and save the wizard's warnings as <out>")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    started = time.monotonic()

    def stage(name: str) -> None:
        print(f"{time.monotonic() - started:6.1f} s  {name}", flush=True)

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1440, "height": 900})
        page.set_default_timeout(180_000)  # a loaded machine calibrates the simulated person slowly
        page.goto(args.url)
        button(page, "Register participant").wait_for()
        stage("console loaded")
        field(page, "Participant ID").fill(args.participant)
        button(page, "Register participant").click()
        page.get_by_text("CALIBRATION", exact=True).wait_for()
        stage("participant registered")
        if args.wrong_marker:
            button(page, "Use this marker colour").click()  # the default red: not the band's colour
            page.get_by_text("marker: ").first.wait_for()
        for number, gesture in ((2, "Nod"), (3, "Talk"), (4, "None")):
            button(page, f"{number}. Record {gesture}").click()
            time.sleep(2.5)
        page.get_by_text("frames recognised").first.wait_for()
        if args.wrong_marker:
            page.get_by_text("was used instead").first.wait_for()
            page.evaluate(HIDE_NOTICES)
            time.sleep(0.5)
            folder = page.locator("div", has=button(page, "5. Finish calibration")).filter(
                has=page.get_by_text("cross-validated accuracy")).last
            folder.screenshot(path=args.out)
            stage(f"calibration warnings shown: {args.out}")
            browser.close()
            return 0
        page.evaluate(HIDE_NOTICES)
        calibration = args.out.removesuffix(".png") + "-calibration.png"
        page.screenshot(path=calibration)
        stage(f"calibration feedback shown: {calibration}")
        button(page, "5. Finish calibration").click()
        page.get_by_text("READY", exact=True).wait_for()
        button(page, "Start phase (S)").click()
        page.get_by_text("RUNNING", exact=True).wait_for()
        stage("phase running")
        time.sleep(args.seconds)
        page.evaluate(HIDE_NOTICES)
        time.sleep(0.5)
        page.screenshot(path=args.out)
        stage(f"mid-session screenshot: {args.out}")
        browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
