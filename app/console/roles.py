"""Who holds which role in the console: the experimenter, the participant's screen, observers.

Pure state, no viser and no lock of its own (the controller's lock guards it). The rules:

- Every browser that gave the access token (or needed none) is a viewer, and every viewer may
  press the emergency stop.
- At most one viewer is the experimenter, the only one who changes the session. While no
  session is open (before the first participant, or after a session ended) a viewer gets the
  free role by connecting (the first browser at start). While a session is open the role is
  only ever taken deliberately: confirmed in the browser and logged with the session.
- At most one viewer is the participant's screen: it shows only the survey or a neutral
  "please wait", and may only answer the survey (and press the emergency stop).
"""

from __future__ import annotations

from dataclasses import dataclass, field

EXPERIMENTER, OBSERVER, PARTICIPANT = "experimenter", "observer", "participant"
ROLES: tuple[str, ...] = (EXPERIMENTER, OBSERVER, PARTICIPANT)


@dataclass
class Roles:
    """The viewers and which of them is the experimenter and the participant's screen."""

    viewers: set[int] = field(default_factory=set)
    experimenter: int | None = None
    participant: int | None = None

    def role(self, client_id: int) -> str:
        """One of ROLES."""
        if client_id == self.experimenter:
            return EXPERIMENTER
        return PARTICIPANT if client_id == self.participant else OBSERVER

    def label(self, client_id: int) -> str:
        """How the session's record names a client: "observer, client 4"."""
        return f"{self.role(client_id)}, client {client_id}"

    def leave(self, client_id: int) -> str | None:
        """Forget a client; the role it held (None if it held none but observing)."""
        self.viewers.discard(client_id)
        if client_id == self.experimenter:
            self.experimenter = None
            return EXPERIMENTER
        if client_id == self.participant:
            self.participant = None
            return PARTICIPANT
        return None
