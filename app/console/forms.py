"""The controls: the emergency stop on every screen, the experimenter's forms, the survey.

Each callback is thin: it reads the form values and hands them, with the acting client's
id, to the ``ConsoleController``; ``guarded`` turns whatever goes wrong into a message next
to the field or a notification, so a bad value or a bug never kills the server. What cannot
be undone (stopping a phase early, aborting the session, taking the experimenter role)
asks first in a dialog (``confirm``).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import viser

from app.console.controller import ConsoleController, ControllerStatus, ControlError, InvalidField
from app.console.keys import (
    ESTOP_LABEL, NOTE_BUTTON, NOTE_FIELD, PAUSE_LABEL, RESUME_LABEL, START_LABEL, STOP_LABEL, install_shortcuts,
)
from app.console.render import SHORTCUTS_EXPERIMENTER, SHORTCUTS_OBSERVER, participant_markdown
from app.console.state import NO_ANSWER, SCALE_CHOICES
from sessions.protocol import CONSENT_TIERS
from sessions.records import BEHAVIOURS

log = logging.getLogger(__name__)

PHASE_ORDERS = {"imitate, then non-imitate (paper)": "paper",
                "counterbalanced: reversed for even ordinals": "counterbalanced",
                "non-imitate, then imitate (reversed)": "reversed"}
"""The registration form's phase orders: labels -> sessions.protocol.ORDER_RULES (IV-B's order first)."""
CAMERA_KINDS = ("synthetic", "webcam index", "video file", "ROS 2 topic")
ROBOTS = ("wam4", "wam7", "panda", "ur5")


P = ParamSpec("P")
T = TypeVar("T")


def set_value(handle: viser.GuiInputHandle[T], value: T) -> None:
    """Assign a GUI input's value (viser's own setter, which mypy reads as read-only)."""
    handle.value = value  # type: ignore[misc]


def guarded(controller: ConsoleController, client: viser.ClientHandle,
            field_errors: dict[str, viser.GuiMarkdownHandle] | None = None
            ) -> Callable[[Callable[P, None]], Callable[P, None]]:
    """Decorator for a GUI callback: show what went wrong, log bugs, never raise into viser."""

    def decorate(fn: Callable[P, None]) -> Callable[P, None]:
        @functools.wraps(fn)
        def wrapper(*args: P.args, **kwargs: P.kwargs) -> None:
            for handle in (field_errors or {}).values():
                handle.content = ""
            try:
                fn(*args, **kwargs)
            except InvalidField as error:
                target = (field_errors or {}).get(error.field_name)
                if target is not None:
                    target.content = f"<span style='color:#c00'>⚠ {error}</span>"
                client.add_notification("Check the form", str(error), color="yellow", auto_close_seconds=6)
            except ControlError as error:
                client.add_notification("Not now", str(error), color="yellow", auto_close_seconds=6)
            except Exception as error:  # a bug: show and log it, keep the server running
                log.exception("console callback %s failed", getattr(fn, "__name__", fn))
                message = f"{type(error).__name__}: {error}"
                try:
                    controller.note_error(message)
                    client.add_notification("Internal error (logged)", message, color="red", auto_close_seconds=10)
                except Exception:  # the client may have gone; the log has it
                    log.exception("could not show the error")

        return wrapper

    return decorate


def confirm(client: viser.ClientHandle, controller: ConsoleController, title: str, message: str, yes: str,
            action: Callable[[], None]) -> None:
    """Ask before doing something that cannot be undone: a dialog with ``yes`` and Cancel.

    The action runs (guarded) only on ``yes``, and the controller checks then whether it is still
    allowed; Cancel, or the other button, closes the dialog."""
    gui = client.gui
    modal = gui.add_modal(title)
    with modal:
        gui.add_markdown(message)
        go = gui.add_button(yes, color="red")
        cancel = gui.add_button("Cancel")

    def close() -> None:
        if not modal.closed:
            modal.close()

    @guarded(controller, client)
    def on_go(_: viser.GuiEvent) -> None:
        close()
        action()

    go.on_click(on_go)
    cancel.on_click(lambda _: close())


class SafetyControls:
    """What every screen that shows the study has: the emergency stop (and its key)."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController, participant: bool = False) -> None:
        gui = client.gui
        cid = client.client_id
        self.estop = gui.add_button(ESTOP_LABEL, color="red", icon=viser.Icon.HAND_STOP, order=0.5)
        self.estop.on_click(guarded(controller, client)(lambda _: controller.emergency_stop(cid)))
        self.keys = gui.add_markdown("" if participant else SHORTCUTS_OBSERVER, order=0.6)
        install_shortcuts(client)

    def remove(self) -> None:
        for handle in (self.estop, self.keys):
            handle.remove()


class ExperimenterForms:
    """Phase, survey, notes, participant, calibration and source controls for one client
    (its emergency stop is the screen's SafetyControls)."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController, default_camera: str,
                 default_robot: str) -> None:
        self.client = client
        self.controller = controller
        gui = client.gui
        cid = client.client_id
        guard = functools.partial(guarded, controller, client)

        self.keys = gui.add_markdown(SHORTCUTS_EXPERIMENTER, order=0.7)
        self.release = gui.add_button("Release emergency stop", order=3, visible=False)
        self.release.on_click(guard()(lambda _: controller.release_emergency_stop(cid)))

        with gui.add_folder("Phase", order=4):
            self.start = gui.add_button(START_LABEL, color="green", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button(PAUSE_LABEL, icon=viser.Icon.PLAYER_PAUSE)
            self.resume = gui.add_button(RESUME_LABEL, icon=viser.Icon.PLAYER_PLAY)
            self.stop = gui.add_button(STOP_LABEL, icon=viser.Icon.PLAYER_STOP)
            self.abort = gui.add_button("Abort session…", color="gray")
        self.start.on_click(guard()(lambda _: controller.start_phase(cid)))
        self.pause.on_click(guard()(lambda _: controller.pause(cid)))
        self.resume.on_click(guard()(lambda _: controller.resume(cid)))
        self.stop.on_click(guard()(self._on_stop))
        self.abort.on_click(guard()(self._on_abort))

        self.survey = SurveyForm(client, controller, order=5)

        with gui.add_folder("Notes", order=5.5):
            self.note = gui.add_text(NOTE_FIELD, "", hint="stamped on the session's timeline, e.g. 'participant laughed'")
            self.note_errors = {"Note": gui.add_markdown("")}
            self.add_note = gui.add_button(NOTE_BUTTON)
            self.note_feedback = gui.add_markdown("")
        self.add_note.on_click(guard(self.note_errors)(self._on_note))

        with gui.add_folder("New participant", order=6) as self.participant_folder:
            self.pid = gui.add_text("Participant ID", "", hint="a new pseudonym for each session, e.g. P07")
            self.again = gui.add_checkbox("Another session for this ID", False,
                                          hint="tick only to run a second session for a participant already in the study")
            self.consent = gui.add_dropdown("Consent tier", CONSENT_TIERS, initial_value=CONSENT_TIERS[0])
            self.order = gui.add_dropdown("Phase order", tuple(PHASE_ORDERS))
            self.paper_exact = gui.add_checkbox("Paper-exact Algorithm 1", False,
                                                hint="Algorithm 1 as the paper writes it, without our interpretations "
                                                     "(docs/paper-departures.md); stored with the session")
            self.participant_errors = {"Participant ID": gui.add_markdown(""), "Consent tier": gui.add_markdown(""),
                                       "Phase order": gui.add_markdown("")}
            self.register = gui.add_button("Register participant")
        self.register.on_click(guard(self.participant_errors)(self._on_register))

        with gui.add_folder("Calibration", order=7) as self.calibration_folder:
            self.marker = gui.add_rgb("1. Wrist marker colour", (230, 60, 60))
            self.set_marker = gui.add_button("Use this marker colour")
            self.record = {b: gui.add_button(f"{i}. Record {b}") for i, b in enumerate(BEHAVIOURS, start=2)}
            self.calibration_feedback = gui.add_markdown("*record each gesture; feedback per class appears here*")
            self.calibration_warnings = gui.add_markdown("")  # what must be redone before the phases
            self.finish = gui.add_button(f"{len(BEHAVIOURS) + 2}. Finish calibration")
        self.set_marker.on_click(guard()(self._on_marker))
        for behaviour, button in self.record.items():
            button.on_click(guard()(functools.partial(self._on_record, behaviour)))
        self.finish.on_click(guard()(self._on_finish))

        with gui.add_folder("Camera and robot", order=8, expand_by_default=False) as self.sources_folder:
            self.camera_kind = gui.add_dropdown("Camera source", CAMERA_KINDS, initial_value=_camera_kind(default_camera))
            self.camera_arg = gui.add_text("Index, file or topic", _camera_argument(default_camera))
            self.robot = gui.add_dropdown("Robot", ROBOTS if default_robot in ROBOTS else (*ROBOTS, default_robot),
                                          initial_value=default_robot)
            self.source_errors = {"Camera source": gui.add_markdown(""), "Robot": gui.add_markdown("")}
            self.apply_sources = gui.add_button("Use for the next participant")
        self.apply_sources.on_click(guard(self.source_errors)(self._on_sources))
        self._feedback: dict[str, str] = {}
        self._allowed: set[str] = set()

    # ----- callbacks -----------------------------------------------------------------
    def _on_stop(self, _: viser.GuiEvent) -> None:
        status = self.controller.status()
        if "stop_phase" not in status.allowed:
            raise ControlError(f"cannot stop phase while the session is {status.state}")
        confirm(self.client, self.controller, "Stop the phase early?",
                f"Phase `{status.current_phase}` has run {_clock(status.phase_elapsed_s)} of "
                f"{_clock(status.phase_length_s)}. It ends now and its survey opens; it cannot be continued.",
                "Stop the phase", lambda: self.controller.stop_phase(self.client.client_id))

    def _on_abort(self, _: viser.GuiEvent) -> None:
        status = self.controller.status()
        if "abort" not in status.allowed:
            raise ControlError(f"cannot abort while the session is {status.state}")
        confirm(self.client, self.controller, "Abort the session?",
                f"The session of `{status.participant_id}` ends now. Everything recorded so far is kept and the "
                "session is marked aborted; it cannot be continued.",
                "Abort the session", lambda: self.controller.abort(self.client.client_id))

    def _on_note(self, _: viser.GuiEvent) -> None:
        self.note_feedback.content = self.controller.add_note(self.client.client_id, self.note.value)
        set_value(self.note, "")

    def _on_register(self, _: viser.GuiEvent) -> None:
        notice = self.client.add_notification("Preparing the session", "building the loop and its calibration",
                                              loading=True, with_close_button=False)
        try:
            self.controller.new_participant(self.client.client_id, self.pid.value, self.consent.value,
                                            PHASE_ORDERS[self.order.value], another_session=bool(self.again.value),
                                            paper_exact=bool(self.paper_exact.value))
        finally:
            notice.remove()

    def _on_marker(self, _: viser.GuiEvent) -> None:
        feedback = self.controller.set_marker_colour(self.client.client_id, tuple(int(c) for c in self.marker.value))
        self._feedback["marker"] = feedback
        self._show_feedback()

    def _on_record(self, gesture: str, _: viser.GuiEvent) -> None:
        self._feedback[gesture] = self.controller.record_gesture(self.client.client_id, gesture)
        self._show_feedback()

    def _on_finish(self, _: viser.GuiEvent) -> None:
        feedback = self.controller.finish_calibration(self.client.client_id)
        self.client.add_notification("Calibration", feedback, auto_close_seconds=6)
        self._feedback["finish"] = feedback
        self._show_feedback()

    def _on_sources(self, _: viser.GuiEvent) -> None:
        kind, arg = self.camera_kind.value, self.camera_arg.value.strip()
        if kind == "synthetic":
            camera = "synthetic"
        elif kind == "webcam index":
            if not arg.isdigit():
                raise InvalidField("Camera source", "a webcam index is a whole number such as 0")
            camera = arg
        elif kind == "ROS 2 topic":
            if not arg.startswith("/") or len(arg) < 2:
                raise InvalidField("Camera source", "a ROS 2 image topic starts with '/', such as /camera/image_raw")
            camera = f"ros2:{arg}"
        else:
            if not arg:
                raise InvalidField("Camera source", "give the path of the video file")
            camera = arg
        self.controller.choose_sources(self.client.client_id, camera, self.robot.value)

    def _show_feedback(self) -> None:
        self.calibration_feedback.content = "\n\n".join(f"- {text}" for text in self._feedback.values())
        warnings = self.controller.calibration_warnings()
        self.calibration_warnings.content = "\n\n".join(f"<span style='color:#b45309'>⚠ {w}</span>" for w in warnings)

    # ----- reflecting the controller ----------------------------------------------------
    def refresh(self, status: ControllerStatus) -> None:
        """Enable exactly the controls the current state allows; a fresh ID each time registration
        opens (never the last session's ID); the phase order rule stays as the experimenter chose it."""
        allowed = status.allowed
        opening = {name for name in ("new_participant",) if name in allowed} - self._allowed
        self._allowed = set(allowed)
        self.register.disabled = "new_participant" not in allowed or status.emergency_stopped
        for handle in (self.set_marker, self.finish, *self.record.values()):
            handle.disabled = "record_gesture" not in allowed
        if "record_gesture" not in allowed:
            self._feedback.clear()
            self.calibration_feedback.content = ""
            self.calibration_warnings.content = ""
        for handle, action in ((self.start, "start_phase"), (self.pause, "pause"), (self.resume, "resume"),
                               (self.stop, "stop_phase"), (self.abort, "abort"), (self.add_note, "add_note"),
                               (self.apply_sources, "choose_sources")):
            handle.disabled = action not in allowed
        self.release.visible = status.emergency_stopped
        self.survey.refresh(status)
        self.calibration_folder.visible = "record_gesture" in allowed
        self.participant_folder.visible = "new_participant" in allowed
        self.sources_folder.visible = "choose_sources" in allowed
        if "new_participant" in opening:
            set_value(self.pid, status.next_participant_id)
            set_value(self.again, False)


class SurveyForm:
    """The survey after each phase (paper IV-B): in the experimenter's browser, and on the
    participant's screen, where it names no condition (only "part 1 of 2") and is never prefilled."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController, order: float,
                 participant: bool = False) -> None:
        gui = client.gui
        self.controller = controller
        self.participant = participant
        with gui.add_folder("Survey", order=order, visible=False) as self.folder:
            self.title = gui.add_markdown("")
            # dropdowns that start at "no answer": an untouched field is never stored as a rating
            self.q1 = gui.add_dropdown("Q1 The robot could recognize my actions", SCALE_CHOICES, initial_value=NO_ANSWER)
            self.q2 = gui.add_dropdown("Q2 The robot could understand my intent", SCALE_CHOICES, initial_value=NO_ANSWER)
            self.q3 = gui.add_text("Q3 Briefly describe your strategy for this phase", "", multiline=True)
            self.errors = {"Q1": gui.add_markdown(""), "Q2": gui.add_markdown(""), "Q3": gui.add_markdown("")}
            self.submit = gui.add_button("Submit survey")
        cid = client.client_id
        self.submit.on_click(guarded(controller, client, self.errors)(
            lambda _: controller.submit_survey(cid, self.q1.value, self.q2.value, self.q3.value)))
        self._open = False

    def refresh(self, status: ControllerStatus) -> None:
        opened = "submit_survey" in status.allowed
        self.folder.visible = opened
        self.submit.disabled = not opened
        if opened and not self._open:
            if self.participant:
                self.title.content = "1 = not true, 6 = very true"
            else:
                self.title.content = (f"**After phase `{status.current_phase}`**: 1 = not true, 6 = very true "
                                      "(paper IV-B)")
            if status.suggested_survey is not None and not self.participant:  # the simulated participant's own answers
                q1, q2, q3 = status.suggested_survey
                set_value(self.q1, str(q1))
                set_value(self.q2, str(q2))
                set_value(self.q3, q3)
                self.title.content += " — prefilled with the simulated participant's answers"
            else:
                set_value(self.q1, NO_ANSWER)
                set_value(self.q2, NO_ANSWER)
                set_value(self.q3, "")
        self._open = opened


class ParticipantView:
    """The participant's screen: a neutral message, the survey after each phase, the emergency stop.
    Nothing else of the session (no condition, camera, robot, PSR or status) is ever sent to it."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController) -> None:
        gui = client.gui
        gui.main_panel.set_width(640)
        self.message = gui.add_markdown("", order=1)
        self.survey = SurveyForm(client, controller, order=2, participant=True)
        self._shown = ""

    def refresh(self, status: ControllerStatus) -> None:
        text = participant_markdown(status)
        if text != self._shown:
            self.message.content = self._shown = text
        self.survey.refresh(status)


def _clock(seconds: float) -> str:
    seconds = max(0.0, seconds)
    return f"{int(seconds // 60):d}:{int(seconds % 60):02d}"


def _camera_kind(camera: str) -> str:
    if camera == "synthetic":
        return "synthetic"
    if camera.startswith("ros2:"):
        return "ROS 2 topic"
    return "webcam index" if camera.isdigit() else "video file"


def _camera_argument(camera: str) -> str:
    """What the "Index, file or topic" field shows for a camera spec."""
    if camera == "synthetic":
        return ""
    return camera[len("ros2:"):] if camera.startswith("ros2:") else camera
