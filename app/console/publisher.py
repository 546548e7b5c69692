"""Pushes the live session to every verified browser, each piece at its own rate.

Each piece (camera JPEG, behaviour strip, PSR tables, status) is rendered once per
update and the same bytes go to every client, inside ``client.atomic()`` so a browser
applies one update as a whole. The loop never waits for this thread.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from app.console.panels import set_jpeg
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

if TYPE_CHECKING:
    from app.console.server import ConsoleConfig, ConsoleServer

log = logging.getLogger(__name__)

CAMERA_WIDTH = 380  # [px] the camera feed as sent: the panel's width (smaller JPEGs, less CPU)


class Publisher:
    """Renders and sends the panels; ``wake()`` makes the next update immediate."""

    def __init__(self, console: ConsoleServer, config: ConsoleConfig) -> None:
        self.console = console
        self.config = config
        self._wake = threading.Event()
        self._due: dict[str, float] = {}
        self._frame_version = -1
        self._step_version = -1
        self._placeholder: str | None = None
        self._applied: dict[int, tuple] = {}  # client id -> last (allowed, estop, free role) applied
        self.pushes = 0

    def wake(self) -> None:
        self._wake.set()

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / max(self.config.camera_fps, self.config.robot_hz)
        failures = 0
        while not stop.is_set():
            self._wake.wait(period)
            woken = self._wake.is_set()
            self._wake.clear()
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
        clients = self.console.verified_clients()
        if not clients:
            return
        console, config, now = self.console, self.config, time.monotonic()
        status = console.controller.status()
        frame, frame_version, steps, step_version, tally, matches = console.live.snapshot()

        camera_jpeg = label_md = None
        if status.camera_lost or frame is None:
            text = "camera lost" if status.camera_lost else "waiting for frames"
            if text != self._placeholder:
                camera_jpeg, self._placeholder = encode_jpeg(camera_placeholder(text)), text
        elif frame_version != self._frame_version and self._is_due("camera", config.camera_fps, now):
            self._frame_version, self._placeholder = frame_version, None
            camera_jpeg = encode_jpeg(fit_width(console.backend.overlay(frame), CAMERA_WIDTH))
            perception = frame.perception
            label_md = label_markdown(getattr(perception, "label", None),
                                      getattr(perception, "probabilities", None), frame.truth_label)

        q = shadow = None
        if frame is not None and self._is_due("robot", config.robot_hz, now):
            q = np.asarray(frame.robot_q_measured, dtype=float)
        if frame is not None and self._is_due("shadow", config.shadow_hz, now):
            wall = console.backend.shadow(np.asarray(frame.robot_q_measured, dtype=float))
            if wall is not None:
                image, centre, width_m = wall
                # viser lays an image's first row along the plane's -y: flip so the wall's up is +z.
                shadow = (encode_jpeg(np.ascontiguousarray(image[::-1])), image.shape[1] / image.shape[0], centre,
                          width_m)

        tables = self._is_due("tables", config.table_hz, now, force=force_tables)
        strip_jpeg = psr_md = status_md = banner = None
        if tables:
            if step_version != self._step_version:
                self._step_version = step_version
                strip_jpeg = encode_jpeg(behaviour_strip(steps, n_columns=console.live.steps.maxlen or 40))
                snapshot = console.controller.psr_snapshot()
                if snapshot is not None:
                    psr_md = psr_markdown(snapshot, tally, matches)
            status_md = {role: status_markdown(status, tally.steps, console.session_clock_s(), role)
                         for role in ("experimenter", "observer", "participant (survey)")}
            banner = banner_markdown(status)

        role_free = status.experimenter_id is None
        robot = getattr(console.backend, "robot", None)
        scene = None
        for session in clients:
            if session.robot_shown != robot:  # the experimenter chose another robot
                scene = scene or console.robot_scene()
                session.panels.set_robot(scene)
                session.robot_shown = robot
        for session in clients:
            panels = session.panels
            assert panels is not None
            with session.client.atomic():
                if camera_jpeg is not None:
                    set_jpeg(panels.camera, camera_jpeg)
                if label_md is not None:
                    panels.label.content = label_md
                if q is not None:
                    panels.show_robot(q)
                if shadow is not None:
                    panels.show_shadow(*shadow)
                if strip_jpeg is not None:
                    set_jpeg(panels.strip, strip_jpeg)
                if psr_md is not None:
                    panels.psr.content = psr_md
                if status_md is not None:
                    role = console.role_of(session)
                    panels.status.content = status_md[role]
                    if panels.banner.content != banner:
                        panels.banner.content = banner
                applied = (status.allowed, status.emergency_stopped, role_free, status.current_phase,
                           status.participant_screen_id)
                if self._applied.get(session.client.client_id) != applied:
                    self._applied[session.client.client_id] = applied
                    if session.forms is not None:
                        session.forms.refresh(status)
                    if session.survey is not None:
                        session.survey.refresh(status)
                    if session.take_role is not None:
                        session.take_role.visible = role_free and session.forms is None
                    if session.participant_button is not None:
                        session.participant_button.visible = (
                            session.forms is None and session.survey is None and status.participant_screen_id is None)
            self.pushes += 1
