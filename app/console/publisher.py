"""Pushes the live session to every verified browser, each piece at its own rate.

Each piece (camera JPEG, behaviour strip, PSR tables, status) is rendered once per
update and the same bytes go to every client, inside ``client.atomic()`` so a browser
applies one update as a whole; the latest of each is kept, so a browser that joins (or
reloads) gets the current state at once, not empty panels until the next change. The
participant's screen gets none of it, only its own view. The loop never waits for this thread.

This thread reads the console's status (controller lock, briefly), the live view (its own
lock) and the PSR snapshot (the session's lock, for the time of one read); it renders the
overlay (perception) and the shadow (robot: Pinocchio through the model's own lock), and it
alone drives the browsers' 3D visualizers after they are built.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from app.console.browser import Browser
from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController, ControllerStatus
from app.console.panels import RobotScene, SessionPanels, robot_scene, set_jpeg
from app.console.render import (
    banner_markdown,
    behaviour_strip,
    camera_placeholder,
    encode_jpeg,
    fit_width,
    label_markdown,
    psr_markdown,
    status_markdown,
)
from app.console.roles import EXPERIMENTER, OBSERVER
from perception.overlay import draw_overlay
from robot.model import RobotModel
from robot.shadow import DEFAULT_WALL, render_shadow
from sessions.records import FrameRecord

log = logging.getLogger(__name__)

CAMERA_WIDTH = 380  # [px] the camera feed as sent: the panel's width (smaller JPEGs, less CPU)


def overlay(frame: FrameRecord) -> np.ndarray:
    """The camera image with what perception found drawn on it (a blank frame without pixels)."""
    image = frame.image if frame.image is not None else np.zeros((480, 640, 3), np.uint8)
    if frame.perception is None:
        return image
    return draw_overlay(image, frame.perception, frame.truth_label)


def shadow_on_wall(robot: str, q: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float], float] | None:
    """(the shadow image, the wall's centre [m], its width [m]) of ``robot`` at joints ``q`` (paper Fig. 4)."""
    model = RobotModel.load(robot)
    if q.shape != (model.nq,):
        return None
    image = render_shadow(model, q, size=(320, 240), bgr=True)
    centre = DEFAULT_WALL.centre
    return image, (float(centre[0]), float(centre[1]), float(centre[2])), float(DEFAULT_WALL.width_m)


class Publisher:
    """Renders and sends the panels; ``wake()`` makes the next update immediate (tables too),
    ``frame_done()`` runs the next pass now.

    The loop thread calls ``frame_done()`` right after each tick, so a pass (overlay, JPEGs,
    the shadow, the messages to the browsers) runs in the gap between two frames and not while
    the next frame is being processed: the two threads share the interpreter lock and the
    machine's cores, and a pass that overlaps a frame delays that frame's joint command.
    Without ticks (no session running) a pass runs every ``period``.
    """

    def __init__(self, config: ConsoleConfig, controller: ConsoleController,
                 browsers: Callable[[], list[Browser]]) -> None:
        self.config = config
        self.controller = controller
        self.browsers = browsers
        self._wake = threading.Event()
        self._force_tables = False  # set by wake(): the next pass renders the tables whatever their rate
        self._due: dict[str, float] = {}
        self._frame_version = -1
        self._step_version = -1
        self._placeholder: str | None = None
        self._applied: dict[int, tuple[object, ...]] = {}  # client id -> last (allowed, estop, free role, ...) applied
        self._cache: dict[str, object] = {}  # the latest of every piece, for a browser that joins late
        self.pushes = 0

    def wake(self) -> None:
        self._force_tables = True
        self._wake.set()

    def frame_done(self) -> None:
        self._wake.set()

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / max(self.config.camera_fps, self.config.robot_hz)
        failures = 0
        while not stop.is_set():
            self._wake.wait(period)
            self._wake.clear()
            woken, self._force_tables = self._force_tables, False
            try:
                self.publish_once(force_tables=woken)
                failures = 0
            except Exception:
                failures += 1
                if failures <= 3 or failures % 100 == 0:
                    log.exception("publishing to the browsers failed (%d times in a row)", failures)

    def _is_due(self, name: str, rate_hz: float, now: float, force: bool = False) -> bool:
        if force or now >= self._due.get(name, 0.0):
            self._due[name] = now + 1.0 / rate_hz
            return True
        return False

    def publish_once(self, force_tables: bool = False) -> None:
        clients = self.browsers()
        if not clients:
            return
        controller, config, now = self.controller, self.config, time.monotonic()
        status = controller.status()
        frame, frame_version, steps, step_version, tally, matches = controller.live.snapshot()
        cache = self._cache

        fresh: dict[str, object] = {}  # pieces rendered in this pass (also kept in the cache for late joiners)
        if status.camera_lost or frame is None:
            text = "camera lost" if status.camera_lost else "waiting for frames"
            if text != self._placeholder:
                fresh["camera"], self._placeholder = encode_jpeg(camera_placeholder(text)), text
                fresh["label"] = "### gesture: –"
        elif frame_version != self._frame_version and self._is_due("camera", config.camera_fps, now):
            self._frame_version, self._placeholder = frame_version, None
            fresh["camera"] = encode_jpeg(fit_width(overlay(frame), CAMERA_WIDTH))
            perception = frame.perception
            fresh["label"] = label_markdown(None if perception is None else perception.label,
                                            None if perception is None else perception.probabilities, frame.truth_label)

        if frame is not None and self._is_due("robot", config.robot_hz, now):
            fresh["q"] = np.asarray(frame.robot_q_measured, dtype=float)
        if frame is not None and self._is_due("shadow", config.shadow_hz, now):
            wall = shadow_on_wall(status.robot, np.asarray(frame.robot_q_measured, dtype=float))
            if wall is not None:
                image, centre, width_m = wall
                # viser lays an image's first row along the plane's -y: flip so the wall's up is +z.
                fresh["shadow"] = (encode_jpeg(np.ascontiguousarray(image[::-1])), image.shape[1] / image.shape[0],
                                   centre, width_m)

        if self._is_due("tables", config.table_hz, now, force=force_tables):
            if step_version != self._step_version:
                self._step_version = step_version
                fresh["strip"] = encode_jpeg(behaviour_strip(steps, n_columns=controller.live.steps.maxlen or 40))
                snapshot = controller.psr_snapshot()
                fresh["psr"] = (psr_markdown(snapshot, tally, matches) if snapshot is not None
                                else "*the PSR appears when the first phase starts*")
            fresh["status"] = {role: status_markdown(status, tally.steps, role) for role in (EXPERIMENTER, OBSERVER)}
            fresh["banner"] = banner_markdown(status)
        cache.update(fresh)

        role_free = status.experimenter_id is None
        scene: RobotScene | None = None
        for browser in clients:
            if browser.panels is not None and browser.robot_shown != status.robot:  # the experimenter chose another robot
                scene = scene or robot_scene(status.robot)
                browser.panels.set_robot(scene)
                browser.robot_shown = status.robot
        for browser in clients:
            pieces = fresh if browser.primed else cache  # a late joiner gets the latest of everything at once
            browser.primed = True
            with browser.client.atomic():
                if browser.panels is not None:
                    self._show_panels(browser.panels, pieces, controller.roles.role(browser.client_id))
                applied = (status.allowed, status.emergency_stopped, role_free, status.current_phase,
                           status.participant_screen_id, status.state)
                if self._applied.get(browser.client_id) != applied:
                    self._applied[browser.client_id] = applied
                    self._apply_roles(browser, status, role_free)
            self.pushes += 1

    @staticmethod
    def _show_panels(panels: SessionPanels, pieces: dict[str, object], role: str) -> None:
        camera, label, q, shadow = pieces.get("camera"), pieces.get("label"), pieces.get("q"), pieces.get("shadow")
        strip, psr, status, banner = pieces.get("strip"), pieces.get("psr"), pieces.get("status"), pieces.get("banner")
        if isinstance(camera, bytes):
            set_jpeg(panels.camera, camera)
        if isinstance(label, str):
            panels.label.content = label
        if isinstance(q, np.ndarray):
            panels.show_robot(q)
        if isinstance(shadow, tuple):
            panels.show_shadow(*shadow)
        if isinstance(strip, bytes):
            set_jpeg(panels.strip, strip)
        if isinstance(psr, str):
            panels.psr.content = psr
        if isinstance(status, dict):
            panels.status.content = status[role if role in status else OBSERVER]
        if isinstance(banner, str) and panels.banner.content != banner:
            panels.banner.content = banner

    @staticmethod
    def _apply_roles(browser: Browser, status: ControllerStatus, role_free: bool) -> None:
        """The controls this browser's role has now: the experimenter's forms, the participant's view,
        and an observer's buttons for the free role and the participant's screen."""
        if browser.forms is not None:
            browser.forms.refresh(status)
        if browser.participant is not None:
            browser.participant.refresh(status)
        if browser.take_role is not None:
            browser.take_role.visible = role_free and browser.forms is None and browser.participant is None
        if browser.participant_button is not None:
            browser.participant_button.visible = (browser.forms is None and browser.participant is None
                                                  and status.participant_screen_id is None)
