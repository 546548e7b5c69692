"""The camera as a session uses it: frames outside the loop and whether it counts as lost.

Before a phase a screen shows what the camera sees (a preview through the pipeline, not
recorded) and the calibration wizard captures frames and installs the person's calibration;
during a phase the loop reads the camera itself. Whichever notices, the camera counts as lost
from the first missing frame until a frame comes again, and each change is one alert (camera
lost / camera back) published by the session. Takes no lock: the session calls it under its own.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from perception.calibration import Calibration
from sessions.loop import InteractionLoop
from sessions.protocol import ProtocolError
from sessions.records import FrameRecord
from sessions.sensing import CameraLost


class SessionCamera:
    """The loop's camera for one session; ``alert(lost, message)`` publishes each change."""

    def __init__(self, loop: InteractionLoop, alert: Callable[[bool, str], None]) -> None:
        self._loop = loop
        self._alert = alert
        self.lost = False

    def set_lost(self, lost: bool, message: str) -> None:
        """The camera is lost (or back); the alert goes out only when that changes."""
        if lost != self.lost:
            self.lost = lost
            self._alert(lost, message)

    def preview(self, now_s: float) -> FrameRecord | None:
        """One live frame through the pipeline (not recorded), stamped ``now_s``; None without a
        camera or when no frame comes."""
        pixels = self._loop.pixel_sensor
        if pixels is None:
            return None
        try:
            packet = pixels.read()
        except CameraLost as error:
            self.set_lost(True, str(error))
            return None
        self.set_lost(False, "frames arrive again")
        model = self._loop.robot_model
        rest = np.zeros(0) if model is None else np.asarray(model.rest, dtype=float)
        return FrameRecord(frame_index=-1, time_s=now_s, step=0, image=packet.image,
                           perception=pixels.classify(packet.image), truth_label=packet.truth,
                           robot_q_commanded=rest, robot_q_measured=rest)

    def probe(self) -> bool:
        """Does a frame arrive now? Marks the camera back when it returns."""
        healthy = self._loop.sensor.probe()
        if healthy:
            self.set_lost(False, "frames arrive again")
        return healthy

    def capture(self, n: int, gesture: str | None = None) -> list[np.ndarray]:
        """``n`` camera images (BGR); empty without a camera; CameraLost when frames stop coming."""
        pixels = self._loop.pixel_sensor
        if pixels is None:
            return []
        return [pixels.read(gesture).image for _ in range(n)]

    def install(self, calibration: Calibration) -> None:
        """Classify the person with ``calibration`` from the next frame on."""
        pixels = self._loop.pixel_sensor
        if pixels is None:
            raise ProtocolError("this session has no camera: there is no calibration to install")
        pixels.install_calibration(calibration)
