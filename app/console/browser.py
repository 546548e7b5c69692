"""One connected browser: its access gate until verified, then its panels and its role's controls."""

from __future__ import annotations

import threading

import viser

from app.console.forms import ExperimenterForms, ParticipantView, SafetyControls
from app.console.panels import SessionPanels


class Browser:
    """A viser client of the console. Its lock (a leaf) guards its gate and which views it has."""

    def __init__(self, client: viser.ClientHandle, address: str) -> None:
        self.client = client
        self.address = address  # the client's IP address (wrong tokens are counted per address)
        self.verified = False
        self.panels: SessionPanels | None = None  # the session panels (not on the participant's screen)
        self.safety: SafetyControls | None = None  # the emergency stop, on every verified screen
        self.forms: ExperimenterForms | None = None  # the experimenter's controls
        self.participant: ParticipantView | None = None  # the participant's screen: survey or "please wait"
        self.take_role: viser.GuiButtonHandle | None = None
        self.participant_button: viser.GuiButtonHandle | None = None
        self.robot_shown: str | None = None  # the robot its 3D view shows
        self.primed = False  # it has been sent the latest of every panel (a late joiner)
        self.gate: list[viser.GuiMarkdownHandle | viser.GuiTextHandle | viser.GuiButtonHandle] = []
        self.lock = threading.Lock()

    @property
    def client_id(self) -> int:
        return self.client.client_id
