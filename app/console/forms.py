"""The experimenter's controls, built only in the experimenter's browser.

Each callback is thin: it reads the form values and hands them, with the acting client's
id, to the ``ConsoleController``; ``guarded`` turns whatever goes wrong into a message next
to the field or a notification, so a bad value or a bug never kills the server.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import viser

from app.console.controller import ConsoleController, ControllerStatus, ControlError, InvalidField
from sessions.protocol import CONSENT_TIERS
from sessions.records import BEHAVIOURS

log = logging.getLogger(__name__)

PHASE_ORDERS = {"imitate, then non-imitate": ("imitate", "non-imitate"),
                "non-imitate, then imitate": ("non-imitate", "imitate")}
CAMERA_KINDS = ("synthetic", "webcam index", "video file")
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


class ExperimenterForms:
    """Safety, session setup, participant, calibration, phase and survey controls for one client."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController, default_camera: str,
                 default_robot: str) -> None:
        self.client = client
        self.controller = controller
        gui = client.gui
        cid = client.client_id
        guard = functools.partial(guarded, controller, client)

        self.estop = gui.add_button("EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP, order=2)
        self.release = gui.add_button("Release emergency stop", order=3, visible=False)
        self.estop.on_click(guard()(lambda _: controller.emergency_stop(cid)))
        self.release.on_click(guard()(lambda _: controller.release_emergency_stop(cid)))

        with gui.add_folder("Phase", order=4):
            self.start = gui.add_button("Start phase", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.resume = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY)
            self.stop = gui.add_button("Stop phase (go to survey)", icon=viser.Icon.PLAYER_STOP)
            self.abort = gui.add_button("Abort session", color="gray")
        self.start.on_click(guard()(lambda _: controller.start_phase(cid)))
        self.pause.on_click(guard()(lambda _: controller.pause(cid)))
        self.resume.on_click(guard()(lambda _: controller.resume(cid)))
        self.stop.on_click(guard()(lambda _: controller.stop_phase(cid)))
        self.abort.on_click(guard()(lambda _: controller.abort(cid)))

        self.survey = SurveyForm(client, controller, order=5)

        with gui.add_folder("New participant", order=6) as self.participant_folder:
            self.pid = gui.add_text("Participant ID", "", hint="a pseudonym, e.g. P07")
            self.consent = gui.add_dropdown("Consent tier", CONSENT_TIERS, initial_value=CONSENT_TIERS[0])
            self.order = gui.add_dropdown("Phase order", tuple(PHASE_ORDERS))
            self.participant_errors = {"Participant ID": gui.add_markdown(""), "Consent tier": gui.add_markdown(""),
                                       "Phase order": gui.add_markdown("")}
            self.register = gui.add_button("Register participant")
        self.register.on_click(guard(self.participant_errors)(self._on_register))

        with gui.add_folder("Calibration", order=7) as self.calibration_folder:
            self.marker = gui.add_rgb("1. Wrist marker colour", (230, 60, 60))
            self.set_marker = gui.add_button("Use this marker colour")
            self.record = {b: gui.add_button(f"2. Record {b}") for b in BEHAVIOURS}
            self.calibration_feedback = gui.add_markdown("*record each gesture; feedback per class appears here*")
            self.finish = gui.add_button("3. Finish calibration")
        self.set_marker.on_click(guard()(self._on_marker))
        for behaviour, button in self.record.items():
            button.on_click(guard()(functools.partial(self._on_record, behaviour)))
        self.finish.on_click(guard()(self._on_finish))

        with gui.add_folder("Camera and robot", order=8, expand_by_default=False) as self.sources_folder:
            self.camera_kind = gui.add_dropdown("Camera source", CAMERA_KINDS, initial_value=_camera_kind(default_camera))
            self.camera_arg = gui.add_text("Index or file", "" if default_camera == "synthetic" else default_camera)
            self.robot = gui.add_dropdown("Robot", ROBOTS if default_robot in ROBOTS else (*ROBOTS, default_robot),
                                          initial_value=default_robot)
            self.source_errors = {"Camera source": gui.add_markdown(""), "Robot": gui.add_markdown("")}
            self.apply_sources = gui.add_button("Use for the next participant")
        self.apply_sources.on_click(guard(self.source_errors)(self._on_sources))
        self._feedback: dict[str, str] = {}
        self._allowed: set[str] = set()

    # ----- callbacks -----------------------------------------------------------------
    def _on_register(self, _: viser.GuiEvent) -> None:
        notice = self.client.add_notification("Preparing the session", "building the loop and its calibration",
                                              loading=True, with_close_button=False)
        try:
            self.controller.new_participant(self.client.client_id, self.pid.value, self.consent.value,
                                            PHASE_ORDERS[self.order.value])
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

    def _on_sources(self, _: viser.GuiEvent) -> None:
        kind, arg = self.camera_kind.value, self.camera_arg.value.strip()
        if kind == "synthetic":
            camera = "synthetic"
        elif kind == "webcam index":
            if not arg.isdigit():
                raise InvalidField("Camera source", "a webcam index is a whole number such as 0")
            camera = arg
        else:
            if not arg:
                raise InvalidField("Camera source", "give the path of the video file")
            camera = arg
        self.controller.choose_sources(self.client.client_id, camera, self.robot.value)

    def _show_feedback(self) -> None:
        self.calibration_feedback.content = "\n\n".join(f"- {text}" for text in self._feedback.values())

    # ----- reflecting the controller ----------------------------------------------------
    def refresh(self, status: ControllerStatus) -> None:
        """Enable exactly the controls the current state allows; prefill what the session suggests."""
        allowed = status.allowed
        opening = {name for name in ("new_participant",) if name in allowed} - self._allowed
        self._allowed = set(allowed)
        self.register.disabled = "new_participant" not in allowed or status.emergency_stopped
        for handle in (self.set_marker, self.finish, *self.record.values()):
            handle.disabled = "record_gesture" not in allowed
        if "record_gesture" not in allowed:
            self._feedback.clear()
            self.calibration_feedback.content = ""
        for handle, action in ((self.start, "start_phase"), (self.pause, "pause"), (self.resume, "resume"),
                               (self.stop, "stop_phase"), (self.abort, "abort"),
                               (self.apply_sources, "choose_sources")):
            handle.disabled = action not in allowed
        self.release.visible = status.emergency_stopped
        self.survey.refresh(status)
        self.calibration_folder.visible = "record_gesture" in allowed
        self.participant_folder.visible = "new_participant" in allowed
        self.sources_folder.visible = "choose_sources" in allowed
        if "new_participant" in opening:
            if not self.pid.value:
                set_value(self.pid, status.next_participant_id)
            for label, phases in PHASE_ORDERS.items():
                if phases == status.next_phase_order:
                    set_value(self.order, label)  # the counterbalancing rule's order for the next ordinal


class SurveyForm:
    """The survey after each phase (paper IV-B): in the experimenter's browser, and in a
    second browser for the participant if one was opened."""

    def __init__(self, client: viser.ClientHandle, controller: ConsoleController, order: float) -> None:
        gui = client.gui
        self.controller = controller
        with gui.add_folder("Survey", order=order, visible=False) as self.folder:
            self.title = gui.add_markdown("")
            self.q1 = gui.add_slider("Q1 The robot could recognize my actions", 1, 6, 1, 4)
            self.q2 = gui.add_slider("Q2 The robot could understand my intent", 1, 6, 1, 4)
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
            self.title.content = (f"**After phase `{status.current_phase}`**: 1 = not true, 6 = very true "
                                  "(paper IV-B)")
            if status.suggested_survey is not None:  # the simulated participant's own answers
                q1, q2, q3 = status.suggested_survey
                set_value(self.q1, q1)
                set_value(self.q2, q2)
                set_value(self.q3, q3)
                self.title.content += " — prefilled with the simulated participant's answers"
            else:
                set_value(self.q1, 4)
                set_value(self.q2, 4)
                set_value(self.q3, "")
        self._open = opened


def _camera_kind(camera: str) -> str:
    if camera == "synthetic":
        return "synthetic"
    return "webcam index" if camera.isdigit() else "video file"
