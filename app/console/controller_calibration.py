"""The calibration wizard's steps as the experimenter takes them (paper III-A).

The wizard (app.console.calibration_wizard) records and fits; here each step is checked
(who acts, whether the calibration is open, the form's values) under the controller's lock,
and what the camera or the fit refuses becomes a message for the browser. Finishing
installs the calibration and closes the protocol's calibration, unless the wizard holds a
worse calibration back.
"""

from __future__ import annotations

from collections.abc import Callable

from app.console.calibration_wizard import CalibrationWizard
from app.console.controller_core import ControllerCore
from app.console.state import ControlError, InvalidField
from app.errors import USER_ERRORS
from sessions.records import BEHAVIOURS


class CalibrationSteps(ControllerCore):
    """The marker colour, the recorded gestures, finishing, and the wizard's warnings."""

    def set_marker_colour(self, client_id: int, rgb: tuple[int, ...]) -> str:
        """Calibration step 1: the wrist marker's colour; returns the feedback to show."""
        with self._lock:
            self._require(client_id, "set_marker_colour")
            if len(rgb) != 3 or not all(0 <= int(c) <= 255 for c in rgb):
                raise InvalidField("Marker colour", "give red, green and blue from 0 to 255")
            assert self.wizard is not None  # open with the calibration
            feedback = self._wizard_step(lambda wizard: wizard.set_marker_colour((int(rgb[0]), int(rgb[1]), int(rgb[2]))))
            self._done(f"calibration: marker colour {tuple(int(c) for c in rgb)}")
            return feedback

    def record_gesture(self, client_id: int, gesture: str) -> str:
        """Calibration steps 2-4: record examples of one gesture; returns the per-class feedback."""
        with self._lock:
            self._require(client_id, "record_gesture")
            if gesture not in BEHAVIOURS:
                raise InvalidField("Gesture", f"choose one of {', '.join(BEHAVIOURS)}")
            feedback = self._wizard_step(lambda wizard: wizard.record(gesture))
            self._done(f"calibration: recorded {gesture}")
            return feedback

    def finish_calibration(self, client_id: int) -> str:
        with self._lock:
            self._require(client_id, "finish_calibration")
            session = self._open_session()
            path = self.data_dir / "calibrations" / f"{session.session_id}.json"
            feedback = self._wizard_step(lambda wizard: wizard.finish(path))
            if self.wizard is not None and self.wizard.holding_back:  # the new one is worse: the calibration stays open
                self._done("calibration: the new calibration is worse than the one in use; not installed")
                return feedback
            session.finish_calibration()
            self._done("calibration done")
            return feedback

    def calibration_warnings(self) -> tuple[str, ...]:
        """What the calibration wizard warns about now (shown in the wizard's warning slot)."""
        wizard = self.wizard
        return () if wizard is None else tuple(wizard.warnings)

    def _wizard_step(self, step: Callable[[CalibrationWizard], str]) -> str:
        if self.wizard is None:
            raise ControlError("no calibration is open")
        try:
            return step(self.wizard)
        except USER_ERRORS as error:  # the camera stopped, the frames cannot be fitted
            raise ControlError(f"calibration: {error}") from None
