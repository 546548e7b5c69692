"""One connected browser: its access gate until verified, then its panels and its role's controls."""

from __future__ import annotations

import threading

import viser

from app.console.forms import ExperimenterForms, SurveyForm
from app.console.panels import SessionPanels

ROLES: tuple[str, ...] = ("experimenter", "observer", "participant (survey)")


class Browser:
    """A viser client of the console. Its lock (a leaf) guards the token gate's state."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.verified = False
        self.attempts = 0  # wrong tokens given on this connection
        self.panels: SessionPanels | None = None
        self.forms: ExperimenterForms | None = None  # the experimenter's controls
        self.survey: SurveyForm | None = None  # the participant's screen
        self.take_role: viser.GuiButtonHandle | None = None
        self.participant_button: viser.GuiButtonHandle | None = None
        self.robot_shown: str | None = None  # the robot its 3D view shows
        self.gate: list[viser.GuiMarkdownHandle | viser.GuiTextHandle | viser.GuiButtonHandle] = []
        self.lock = threading.Lock()

    @property
    def client_id(self) -> int:
        return self.client.client_id

    def role(self, experimenter_id: int | None) -> str:
        """One of ROLES."""
        if self.client_id == experimenter_id:
            return "experimenter"
        return "participant (survey)" if self.survey is not None else "observer"
