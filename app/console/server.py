"""The console's web server: the access gate, the roles, the loop thread and the publisher.

Every element a browser sees is created per client (``client.gui`` / ``client.scene``),
never through the shared ``server.gui`` / ``server.scene``: a browser that has not given
the access token holds only the token field, and nothing of the session is ever sent to
it (wrong tokens are counted per client address: app.console.access). Once verified it gets
the read-only panels and the emergency stop; the experimenter (app.console.roles) also gets
the controls. A screen made the participant's loses every panel and shows only the survey
or a neutral "please wait".

Threads (docs/architecture.md has the whole lock contract): viser's own threads run the
callbacks (``app.console.forms``) that call the controller; the loop thread ticks the
session at the camera rate (real time, sessions.clock.Pacer); the publisher renders each
panel once at its own rate (camera 15 fps, tables 4 Hz) and sends the same bytes to every
verified browser, so browsers never slow the loop.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

import viser
from viser import _messages

from app.console.access import TokenGate
from app.console.browser import Browser
from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController, ControlError
from app.console.forms import ExperimenterForms, ParticipantView, SafetyControls, confirm, guarded
from app.console.panels import SessionPanels, robot_scene
from app.console.publisher import Publisher
from sessions.clock import Pacer
from sessions.loop import LoopConfig
from sessions.realtime import LoopPriority, current_priority, request_realtime_priority

log = logging.getLogger(__name__)

LOOP_RATE_HZ = LoopConfig().frame_rate_hz  # [Hz] the loop thread's pace: the camera rate


class ConsoleServer:
    """The experiment console: a viser server around one ``ConsoleController``."""

    def __init__(self, config: ConsoleConfig, controller: ConsoleController) -> None:
        self.config = config
        self.controller = controller
        self.tick_durations_s: deque[float] = deque(maxlen=100_000)  # wall time of each loop tick [s]
        self.tick_cpu_s: deque[float] = deque(maxlen=100_000)  # the loop thread's CPU time of each tick [s]
        self._clients: dict[int, Browser] = {}
        self._clients_lock = threading.Lock()
        self._stop = threading.Event()
        self.loop_priority: LoopPriority | None = None  # how the loop thread is scheduled, once it runs
        self._loop_started = threading.Event()
        self.gate = None if config.token is None else TokenGate(config.token)
        self.server = viser.ViserServer(host=config.host, port=config.port, label="shadowpsr console",
                                        verbose=False)
        # No share tunnel: any connected browser could otherwise ask for a public URL.
        for message in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
            self.server._websock_server.unregister_handler(message)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self.publisher = Publisher(config, controller, self.verified_clients)
        self.controller.on_change = self.publisher.wake
        self._loop_thread = threading.Thread(target=self._run_loop, name="console-loop", daemon=True)
        self._publish_thread = threading.Thread(target=self.publisher.run, args=(self._stop,),
                                                name="console-publisher", daemon=True)

    # ----- lifecycle ---------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.config.host}:{self.port}"

    def start(self) -> None:
        """Start the loop and publisher threads (returns once the loop thread has its priority)."""
        self._loop_thread.start()
        self._publish_thread.start()
        self._loop_started.wait(timeout=5.0)

    def stop(self) -> None:
        """Stop the threads, close the session (flushes storage and recording), then the server."""
        self._stop.set()
        for thread in (self._loop_thread, self._publish_thread):
            if thread.is_alive():
                thread.join(timeout=5.0)
        try:
            self.controller.close()
        finally:
            self.server.stop()

    def verified_clients(self) -> list[Browser]:
        """Connected clients that gave the token (or needed none) and have their views."""
        connected = self.server.get_clients()
        with self._clients_lock:
            return [c for c in self._clients.values()
                    if c.verified and (c.panels is not None or c.participant is not None) and c.client.client_id in connected]

    # ----- the loop ------------------------------------------------------------------------
    def _run_loop(self) -> None:
        """Tick the session at the camera rate in real time; a failing tick pauses the phase.
        The thread first asks for real-time scheduling (``config.loop_priority``), so a busy
        machine does not hold a frame's robot command back (sessions.realtime)."""
        wanted = self.config.loop_priority == "realtime"
        self.loop_priority = request_realtime_priority() if wanted else current_priority()
        if not self.loop_priority.realtime and wanted:
            log.warning("%s", self.loop_priority.describe())
        self._loop_started.set()
        pacer = Pacer(1.0 / LOOP_RATE_HZ, sleep=self._stop.wait)
        while not self._stop.is_set():
            try:
                started, started_cpu = time.perf_counter(), time.thread_time()
                outcome = self.controller.tick()
                if outcome.ran:
                    self.tick_durations_s.append(time.perf_counter() - started)
                    self.tick_cpu_s.append(time.thread_time() - started_cpu)
                if outcome.preview is not None:
                    self.controller.live.record(outcome.preview, None)
            except Exception as error:  # keep serving: log it with its traceback, show it, pause the phase
                log.exception("session loop failed")
                self.controller.loop_failed(f"loop: {type(error).__name__}: {error}")
            self.publisher.frame_done()  # the browsers' update runs now, between this frame and the next
            pacer.wait()

    # ----- browsers ------------------------------------------------------------------------
    def _address(self, client: viser.ClientHandle) -> str:
        """The client's IP address, as its websocket connection reports it."""
        connection = self.server._websock_server._live_connections.get(client.client_id)
        if connection is None or not connection.remote_address:
            return "unknown"
        return str(connection.remote_address[0])

    def _on_connect(self, client: viser.ClientHandle) -> None:
        browser = Browser(client, self._address(client))
        with self._clients_lock:
            self._clients[client.client_id] = browser
        try:
            if self.gate is None:
                self._verify(browser)
            else:
                self._show_gate(browser)
        except Exception:
            log.exception("setting up client %s failed", client.client_id)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._clients_lock:
            self._clients.pop(client.client_id, None)
        self.controller.release_client(client.client_id)

    def _show_gate(self, browser: Browser) -> None:
        gate = self.gate
        assert gate is not None
        gui = browser.client.gui
        intro = gui.add_markdown("### shadowpsr console\nThis console needs its access token "
                                 "(printed where it was started).")
        field = gui.add_text("Access token", "")
        error = gui.add_markdown("")
        button = gui.add_button("Enter")
        browser.gate = [intro, field, error, button]
        if gate.locked(browser.address):
            error.content = "too many wrong tokens from this address: try again later"

        @guarded(self.controller, browser.client)
        def check(_: viser.GuiEvent) -> None:
            with browser.lock:
                if browser.verified:
                    return
                if not gate.check(browser.address, field.value):
                    left = gate.attempts_left(browser.address)
                    error.content = (f"wrong token ({left} tries left from this address)" if left
                                     else "too many wrong tokens from this address: try again later")
                    return
                for handle in browser.gate:
                    handle.remove()
                browser.gate = []
            log.info("client %s (%s) gave the access token", browser.client_id, browser.address)
            self._verify(browser)

        button.on_click(check)

    def _verify(self, browser: Browser) -> None:
        """The client may see the session: its panels and emergency stop, and the controls if it is
        the experimenter; the others can take the free role (confirmed) or become the participant's screen."""
        client = browser.client
        robot = self.controller.robot
        self.controller.viewer_joined(client.client_id)
        with browser.lock:
            browser.verified = True
            browser.safety = SafetyControls(client, self.controller)
            browser.panels = SessionPanels(self.server, client, robot_scene(robot))
            browser.robot_shown = robot
            take = client.gui.add_button("Take the experimenter role…", order=1.5, visible=False)
            screen = client.gui.add_button("Use this screen for the participant", order=1.6, visible=False)
            browser.take_role, browser.participant_button = take, screen
        take.on_click(guarded(self.controller, client)(lambda _: self._ask_take_role(browser)))
        screen.on_click(guarded(self.controller, client)(lambda _: self._claim_participant_screen(browser)))
        self._claim(browser)
        self.publisher.wake()

    def _ask_take_role(self, browser: Browser) -> None:
        state = self.controller.status()
        during = f" The session of `{state.participant_id}` is {state.state}." if state.participant_id else ""
        confirm(browser.client, self.controller, "Take the experimenter role?",
                f"This screen will control the session.{during} The change is logged with the session; "
                "a paused phase stays paused until you resume it.",
                "Take the role", lambda: self._take_role(browser))

    def _take_role(self, browser: Browser) -> None:
        self.controller.take_experimenter_role(browser.client_id)
        self._give_forms(browser)

    def _claim_participant_screen(self, browser: Browser) -> None:
        """This screen shows only the participant's view from now on (until it reloads)."""
        if not self.controller.claim_participant_screen(browser.client_id):
            raise ControlError("another screen is the participant's already")
        with browser.lock:
            for handle in (browser.take_role, browser.participant_button):
                if handle is not None:
                    handle.remove()
            browser.take_role = browser.participant_button = None
            if browser.panels is not None:
                browser.panels.remove()
                browser.panels = None
            if browser.safety is not None:
                browser.safety.keys.content = ""
            browser.participant = ParticipantView(browser.client, self.controller)
            browser.participant.refresh(self.controller.status())
        self.publisher.wake()

    def _claim(self, browser: Browser) -> None:
        if self.controller.claim_experimenter(browser.client_id):
            self._give_forms(browser)
        self.publisher.wake()

    def _give_forms(self, browser: Browser) -> None:
        with browser.lock:
            if browser.forms is None and browser.participant is None:
                browser.forms = ExperimenterForms(browser.client, self.controller, self.config.camera, self.config.robot)
                browser.forms.refresh(self.controller.status())
                if browser.safety is not None:
                    browser.safety.keys.content = ""  # the experimenter's own list of keys replaces it
        self.publisher.wake()
