"""The console's web server: the access gate, the roles, the loop thread and the publisher.

Every element a browser sees is created per client (``client.gui`` / ``client.scene``),
never through the shared ``server.gui`` / ``server.scene``: a browser that has not given
the access token holds only the token field, and nothing of the session is ever sent to
it. Once verified it gets the read-only panels; the first verified browser (or whoever
takes the free role) is the experimenter and also gets the controls.

Two threads keep the session live: the loop thread ticks the session at the camera rate
(real time), and the publisher renders each panel once at its own rate (camera 15 fps,
tables 4 Hz) and sends the same bytes to every verified browser, so browsers never slow
the loop.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import viser
from viser import _messages

from app.console.access import MAX_TOKEN_ATTEMPTS, token_matches
from app.console.backend import ConsoleBackend
from app.console.backend import ConsoleState
from app.console.controller import SessionController
from app.console.forms import ExperimenterForms, SurveyForm, guarded
from app.console.live import LiveView
from app.console.panels import SessionPanels
from app.console.publisher import Publisher

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConsoleConfig:
    """How the console serves (validated: rates positive, port in range)."""

    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None  # required of every browser when set
    camera: str = "synthetic"
    robot: str = "wam4"
    camera_fps: float = 15.0  # [Hz] camera pushes to browsers
    table_hz: float = 4.0  # [Hz] PSR tables, status, behaviour strip
    robot_hz: float = 15.0  # [Hz] 3D arm pose
    shadow_hz: float = 2.0  # [Hz] shadow wall image (rendering it costs ~10 ms)

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0-65535, got {self.port}")
        for name in ("camera_fps", "table_hz", "robot_hz", "shadow_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


class ClientSession:
    """One browser: its gate until verified, then its panels, and the controls if experimenter."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.verified = False
        self.attempts = 0
        self.panels: SessionPanels | None = None
        self.forms: ExperimenterForms | None = None
        self.take_role: viser.GuiButtonHandle | None = None
        self.participant_button: viser.GuiButtonHandle | None = None
        self.robot_shown: str | None = None  # the robot its 3D view shows
        self.survey: SurveyForm | None = None  # the participant's screen
        self.gate: list = []
        self.lock = threading.Lock()


class ConsoleServer:
    """The experiment console: a viser server around one ``SessionController``."""

    def __init__(self, config: ConsoleConfig, backend: ConsoleBackend) -> None:
        self.config = config
        self.backend = backend
        self.live = LiveView()
        self.controller = SessionController(backend)
        self.tick_durations_s: deque[float] = deque(maxlen=100_000)  # wall time of each loop tick [s]
        self._clients: dict[int, ClientSession] = {}
        self._clients_lock = threading.Lock()
        self._stop = threading.Event()
        self.server = viser.ViserServer(host=config.host, port=config.port, label="shadowpsr console",
                                        verbose=False)
        # No share tunnel: any connected browser could otherwise ask for a public URL.
        for message in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
            self.server._websock_server.unregister_handler(message)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self.publisher = Publisher(self, config)
        self.controller.on_change = self.publisher.wake
        self._loop_thread = threading.Thread(target=self._run_loop, name="console-loop", daemon=True)
        self._publish_thread = threading.Thread(target=self.publisher.run, args=(self._stop,),
                                                name="console-publisher", daemon=True)
        self._started_at = time.monotonic()

    # ----- lifecycle ---------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.config.host}:{self.port}"

    def start(self) -> None:
        self._loop_thread.start()
        self._publish_thread.start()

    def stop(self) -> None:
        """Stop the threads, close the session (flushes storage and recording), then the server."""
        self._stop.set()
        for thread in (self._loop_thread, self._publish_thread):
            if thread.is_alive():
                thread.join(timeout=5.0)
        try:
            self.backend.close()
        finally:
            self.server.stop()

    def session_clock_s(self) -> float:
        return time.monotonic() - self._started_at

    def verified_clients(self) -> list[ClientSession]:
        """Connected clients that gave the token (or needed none) and have their panels."""
        connected = self.server.get_clients()
        with self._clients_lock:
            return [c for c in self._clients.values()
                    if c.verified and c.panels is not None and c.client.client_id in connected]

    # ----- the loop ------------------------------------------------------------------------
    def _run_loop(self) -> None:
        """Tick the session at the camera rate in real time; a failing tick pauses the phase."""
        period = 1.0 / self.backend.frame_rate_hz
        deadline = time.monotonic()
        phase_serial = -1
        while not self._stop.is_set():
            try:
                if self.controller.phase_serial != phase_serial:
                    phase_serial = self.controller.phase_serial
                    self.live.reset_phase()
                started = time.perf_counter()
                result = self.controller.tick()
                if result is not None:
                    frame, step = result
                    if frame is not None and frame.frame_index >= 0:  # not a calibration preview
                        self.tick_durations_s.append(time.perf_counter() - started)
                    self.live.record(frame, step)
            except Exception as error:  # keep serving: show it, pause the phase
                log.exception("session loop failed")
                self.controller.loop_failed(f"loop: {type(error).__name__}: {error}")
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -5 * period:  # far behind (e.g. the machine was busy): do not try to catch up
                deadline = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    # ----- browsers ------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        session = ClientSession(client)
        with self._clients_lock:
            self._clients[client.client_id] = session
        try:
            if self.config.token is None:
                self._verify(session)
            else:
                self._show_gate(session)
        except Exception:
            log.exception("setting up client %s failed", client.client_id)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._clients_lock:
            self._clients.pop(client.client_id, None)
        self.controller.release_client(client.client_id)

    def _show_gate(self, session: ClientSession) -> None:
        gui = session.client.gui
        intro = gui.add_markdown("### shadowpsr console\nThis console needs its access token "
                                 "(printed where it was started).")
        field = gui.add_text("Access token", "")
        error = gui.add_markdown("")
        button = gui.add_button("Enter")
        session.gate = [intro, field, error, button]

        @guarded(self.controller, session.client)
        def check(_: viser.GuiEvent) -> None:
            with session.lock:
                if session.verified:
                    return
                if session.attempts >= MAX_TOKEN_ATTEMPTS:
                    error.content = "too many wrong tokens: reload the page to try again"
                    return
                assert self.config.token is not None
                if not token_matches(self.config.token, field.value):
                    session.attempts += 1
                    error.content = f"wrong token ({MAX_TOKEN_ATTEMPTS - session.attempts} tries left)"
                    return
                for handle in session.gate:
                    handle.remove()
                session.gate = []
            self._verify(session)

        button.on_click(check)

    def _verify(self, session: ClientSession) -> None:
        """The client may see the session: build its panels, and the controls if it is the experimenter."""
        client = session.client
        with session.lock:
            session.verified = True
            session.panels = SessionPanels(self.server, client, self._robot_scene())
            session.robot_shown = self.backend.robot
            take = client.gui.add_button("Take the experimenter role", order=1.5, visible=False)
            screen = client.gui.add_button("Use this screen for the participant's survey", order=1.6,
                                           visible=False)
            session.take_role, session.participant_button = take, screen
        take.on_click(guarded(self.controller, client)(lambda _: self._claim(session)))
        screen.on_click(guarded(self.controller, client)(lambda _: self._claim_participant_screen(session)))
        self._claim(session)
        if session.forms is None:
            screen.visible = True
        self.publisher.wake()

    def _claim_participant_screen(self, session: ClientSession) -> None:
        if self.controller.claim_participant_screen(session.client.client_id) and session.survey is None:
            session.survey = SurveyForm(session.client, self.controller, order=2)
            session.survey.refresh(self.controller.status())
            if session.participant_button is not None:
                session.participant_button.visible = False
        self.publisher.wake()

    def robot_scene(self):
        """The current robot's models for the 3D views (None, logged, if it cannot be built)."""
        return self._robot_scene()

    def _robot_scene(self):
        try:
            return self.backend.robot_scene()
        except Exception:
            log.exception("no robot model for the 3D view")
            return None

    def _claim(self, session: ClientSession) -> None:
        if self.controller.claim_experimenter(session.client.client_id) and session.forms is None:
            session.forms = ExperimenterForms(session.client, self.controller, self.config.camera,
                                              self.config.robot)
            session.forms.refresh(self.controller.status())
        self.publisher.wake()

    def role_of(self, session: ClientSession) -> str:
        if self.controller.is_experimenter(session.client.client_id):
            return "experimenter"
        return "participant (survey)" if session.survey is not None else "observer"

    def is_running(self) -> bool:
        return self.controller.status().state is ConsoleState.RUNNING
