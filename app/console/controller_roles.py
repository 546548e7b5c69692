"""The console's role changes: screens joining and leaving, the experimenter's role, the participant's screen.

Who holds which role is app.console.roles (pure state); here are the operations that change
it under the controller's lock, and their records: taking the experimenter role during a
session, and the experimenter or the participant's screen leaving, are kept with the session
as notes of kind "role". A running phase pauses when the experimenter leaves.
"""

from __future__ import annotations

from app.console.controller_core import ControllerCore
from app.console.roles import EXPERIMENTER, PARTICIPANT
from app.console.state import ControlError, NotConnected
from sessions.protocol import ProtocolError


class RoleControl(ControllerCore):
    """Viewers, the experimenter and the participant's screen, changed one client at a time."""

    def viewer_joined(self, client_id: int) -> None:
        """A browser gave the access token (or needed none): it sees the session and may stop the robot."""
        with self._lock:
            self.roles.viewers.add(client_id)

    def claim_experimenter(self, client_id: int) -> bool:
        """The role without asking, for a screen that connects while it is free and no session is
        open (the first browser at start); True if ``client_id`` holds it now. During a session
        the free role is only taken deliberately (:meth:`take_experimenter_role`)."""
        with self._lock:
            self.roles.viewers.add(client_id)
            if self.roles.experimenter is None and not self._session_open() and client_id != self.roles.participant:
                self.roles.experimenter = client_id
                self._done(f"client {client_id} is the experimenter")
            return self.roles.experimenter == client_id

    def take_experimenter_role(self, client_id: int) -> None:
        """Take the free experimenter role on purpose (the browser asked for a confirmation first);
        logged with the session. A paused phase stays paused until the new experimenter resumes it."""
        with self._lock:
            if client_id not in self.roles.viewers:
                raise NotConnected("this screen is not connected to the console")
            if self.roles.experimenter == client_id:
                return
            if self.roles.experimenter is not None:
                raise ControlError(f"the experimenter role is held by client {self.roles.experimenter}")
            if client_id == self.roles.participant:
                raise ControlError("the participant's screen cannot take the experimenter role")
            self.roles.experimenter = client_id
            self._role_note(f"client {client_id} took the experimenter role (confirmed)")
            self._done(f"client {client_id} took the experimenter role")

    def release_client(self, client_id: int) -> None:
        """A client left. If it was the experimenter, the role is free and a running phase pauses."""
        with self._lock:
            if self._closed:  # the console is stopping: its browsers go with it
                return
            role = self.roles.leave(client_id)
            if role == EXPERIMENTER:
                paused = self._pause_without_experimenter()
                self._role_note(f"the experimenter (client {client_id}) disconnected"
                                + ("; the phase was paused" if paused else ""))
                self._done(f"experimenter (client {client_id}) left; the role is free" + ("; phase paused" if paused else ""))
            elif role == PARTICIPANT:
                self._role_note(f"the participant's screen (client {client_id}) disconnected")
                self._done(f"the participant's screen (client {client_id}) left")

    def is_experimenter(self, client_id: int) -> bool:
        with self._lock:
            return self.roles.experimenter == client_id

    def claim_participant_screen(self, client_id: int) -> bool:
        """A screen for the participant: it shows only the survey or a neutral wait, answers the survey."""
        with self._lock:
            if self.roles.participant is None and client_id != self.roles.experimenter:
                self.roles.viewers.add(client_id)
                self.roles.participant = client_id
                self._role_note(f"client {client_id} is the participant's screen")
                self._done(f"client {client_id} is the participant's screen (survey)")
            return self.roles.participant == client_id

    def _role_note(self, text: str) -> None:
        """Keep a role change with the open session (a note of kind "role")."""
        session = self.session
        if session is None:
            return
        try:
            session.add_note(text, author="console", kind="role")
        except ProtocolError:  # the session was closed meanwhile: the console's log has it
            pass
