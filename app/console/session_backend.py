"""The console's backend over the real session: ``sessions.session.Session`` around a loop.

One ``Session`` per participant (protocol + loop + SQLite store + Rerun recording). The loop
comes from ``loop_factory``; the default is the embedded one (``sessions.embedded``: the
intent participant through the synthetic camera and the real perception pipeline, the
simulated WAM). The console's state is the session protocol's state, never a copy.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from app.console.backend import ConsoleState, PsrSnapshot, RobotScene, SessionSetup
from app.console.calibration_wizard import CalibrationWizard
from sessions.protocol import Participant, PhaseSpec, Protocol, ProtocolConfig, SurveyAnswers
from sessions.records import FrameRecord, StepRecord
from sessions.session import Session, find_robot_model
from sessions.storage import Store

log = logging.getLogger(__name__)

_STATES = {
    "created": ConsoleState.CALIBRATION, "calibration": ConsoleState.CALIBRATION, "ready": ConsoleState.READY,
    "running": ConsoleState.RUNNING, "paused": ConsoleState.PAUSED, "survey": ConsoleState.SURVEY,
    "completed": ConsoleState.FINISHED, "aborted": ConsoleState.FINISHED,
}
CAMERA_READ_TIMEOUT_S = 0.25  # [s] a lost camera must not hold the loop (and the controls) for long

LoopFactory = Callable[..., Any]


class CameraLost(Exception):
    """The frame source delivered no frame (unplugged, ended, timed out)."""


class WatchedSensor:
    """Wraps the loop's sensor so that a failing camera read becomes :class:`CameraLost`."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        if hasattr(inner, "read_timeout_s"):
            inner.read_timeout_s = min(float(inner.read_timeout_s), CAMERA_READ_TIMEOUT_S)

    def sense(self, truth: str | None) -> Any:
        try:
            return self.inner.sense(truth)
        except Exception as error:
            raise CameraLost(str(error)) from error

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def embedded_loop(seed: int, intent: str, robot: str, camera: str) -> Any:
    """The embedded default loop (sessions.embedded.build_embedded_loop) on ``robot``.

    With a real camera (a webcam index or a video file) the person is real: the loop reads
    that camera through the same pipeline (calibrated by the wizard) and has no simulated
    participant.
    """
    from sessions.embedded import build_embedded_loop

    loop = build_embedded_loop(seed=seed, intent=intent, robot=robot)
    if camera != "synthetic":
        from perception.sources import open_source
        from sessions.sensing import PixelSensor

        loop.sensor = PixelSensor(open_source(camera), loop.sensor.pipeline)
        loop.participant = None
    return loop


class SessionBackend:
    """Drives one ``Session`` at a time for the console (see ``app.console.backend.ConsoleBackend``)."""

    def __init__(self, data_dir: Path, camera: str = "synthetic", robot: str = "wam4", seed: int = 0,
                 phase_seconds: float = 300.0, loop_factory: LoopFactory = embedded_loop) -> None:
        if not phase_seconds > 0:
            raise ValueError(f"phase_seconds must be positive, got {phase_seconds}")
        self.store = Store(data_dir)
        self.data_dir = Path(data_dir)
        self.camera, self.robot, self.seed = camera, robot, int(seed)
        self.phase_seconds = float(phase_seconds)
        self.loop_factory = loop_factory
        self.session: Session | None = None
        self.wizard: CalibrationWizard | None = None
        self._robot_model: Any = None
        self._sessions_run = 0

    @property
    def frame_rate_hz(self) -> float:
        loop = self.session.loop if self.session is not None else None
        return float(loop.config.frame_rate_hz) if loop is not None else 30.0

    # ----- state ---------------------------------------------------------------------
    def state(self) -> ConsoleState:
        return ConsoleState.SETUP if self.session is None else _STATES[self.session.state]

    def current_phase(self) -> str | None:
        phase = None if self.session is None else self.session.protocol.current_phase
        return None if phase is None else phase.name

    def phase_order(self) -> tuple[str, ...]:
        return () if self.session is None else tuple(p.name for p in self.session.protocol.phase_order)

    def phase_elapsed_s(self) -> float:
        return 0.0 if self.session is None else self.session.phase_elapsed_s

    def phase_length_s(self) -> float:
        phase = None if self.session is None else self.session.protocol.current_phase
        return self.phase_seconds if phase is None else float(phase.seconds)

    def participant_id(self) -> str | None:
        return None if self.session is None else self.session.participant.participant_id

    def suggested_participant_id(self) -> str:
        """``sim-NNN`` when the person is simulated (synthetic camera), else "" (the experimenter types it)."""
        if self.camera != "synthetic":
            return ""
        ordinal = self.store.next_ordinal()
        while self.store.participant_ordinal(f"sim-{ordinal:03d}") is not None:
            ordinal += 1
        return f"sim-{ordinal:03d}"

    def next_phase_order(self) -> tuple[str, ...]:
        """The counterbalanced order (sessions.protocol's rule) for the next participant's ordinal."""
        probe = Participant("next", ordinal=self.store.next_ordinal())
        return tuple(p.name for p in ProtocolConfig().order_for(probe))

    # ----- setting up --------------------------------------------------------------------
    def choose_sources(self, camera: str, robot: str) -> None:
        from robot.model import RobotModel

        RobotModel.load(robot)  # a bad robot fails here, not at the next participant
        self.camera, self.robot, self._robot_model = camera, robot, None

    def build_loop(self, setup: SessionSetup) -> Any:
        """The participant's loop (slow for the embedded default; changes no state of the backend)."""
        self._sessions_run += 1
        return self.loop_factory(seed=self.seed + self._sessions_run - 1, intent=setup.phase_order[0],
                                 robot=self.robot, camera=self.camera)

    def new_participant(self, setup: SessionSetup, loop: Any) -> None:
        """Close the previous session and open this participant's, in its calibration."""
        if self.session is not None:
            self.session.close()
        phases = tuple(PhaseSpec(name, name, self.phase_seconds) for name in setup.phase_order)
        simulated = bool(getattr(loop.participant, "simulated", False))
        ordinal = self.store.participant_ordinal(setup.participant_id) or self.store.next_ordinal()
        participant = Participant(setup.participant_id, setup.consent, ordinal, simulated=simulated)
        protocol = Protocol(participant, ProtocolConfig(phases=phases, counterbalance=False))
        loop.sensor = WatchedSensor(loop.sensor)
        self._robot_model = find_robot_model(loop)
        self.session = Session(self.store, protocol, loop, robot_model=self._robot_model,
                               extra_config={"console": True, "camera": self.camera, "robot": self.robot})
        self.session.protocol.begin_calibration()
        self.wizard = CalibrationWizard(loop.sensor.inner, self.frame_rate_hz)

    def set_marker_colour(self, rgb: tuple[int, int, int]) -> str:
        assert self.wizard is not None
        return self.wizard.set_marker_colour(rgb)

    def record_gesture(self, gesture: str) -> str:
        assert self.wizard is not None
        return self.wizard.record(gesture)

    def finish_calibration(self) -> str:
        assert self.session is not None and self.wizard is not None
        path = self.data_dir / "calibrations" / f"{self.session.session_id}.json"
        feedback = self.wizard.finish(path if self.wizard.fitted is not None else None)
        self.session.protocol.finish_calibration()
        return feedback

    # ----- running -----------------------------------------------------------------------
    def start_phase(self) -> None:
        assert self.session is not None
        self.session.start_phase()

    def tick(self) -> tuple[FrameRecord | None, StepRecord | None] | None:
        assert self.session is not None
        try:
            return self.session.tick()
        except CameraLost:
            return None, None

    def preview_frame(self) -> FrameRecord | None:
        """During calibration: one live frame through the pipeline, so the experimenter sees what
        the camera sees (the marker, the hand) before any phase runs."""
        if self.session is None:
            return None
        sensor = self.session.loop.sensor.inner
        camera = getattr(sensor, "camera", None)
        if camera is None or not hasattr(sensor, "pipeline"):
            return None
        try:
            packet = camera.read(CAMERA_READ_TIMEOUT_S)
        except Exception:
            return None
        if packet is None:
            return None
        rest = np.asarray(self._model().rest, dtype=float)
        return FrameRecord(frame_index=-1, time_s=self.session.now_s, step=0, image=packet.image,
                           perception=sensor.pipeline.process(packet.image), truth_label=packet.truth,
                           robot_q_commanded=rest, robot_q_measured=rest)

    def probe_camera(self) -> bool:
        """While paused for a lost camera: does a frame arrive now?"""
        assert self.session is not None
        camera = getattr(self.session.loop.sensor.inner, "camera", None)
        if camera is None:
            return True
        try:
            return camera.read(CAMERA_READ_TIMEOUT_S) is not None
        except Exception:
            return False

    def pause(self) -> None:
        assert self.session is not None
        self.session.pause()

    def resume(self) -> None:
        assert self.session is not None
        self.session.resume()

    def stop_phase(self) -> None:
        assert self.session is not None
        self.session.stop_phase(reason="stopped by the experimenter")

    def suggested_survey(self) -> tuple[int, int, str] | None:
        """A simulated participant's own answers (paper IV-B survey), to prefill the form."""
        if self.session is None:
            return None
        answers = self.session.simulated_answers()
        return None if answers is None else (answers.q1, answers.q2, answers.q3 or "(simulated participant)")

    def submit_survey(self, q1: int, q2: int, q3: str) -> None:
        assert self.session is not None
        self.session.submit_survey(SurveyAnswers(q1, q2, q3, simulated=self.session.participant.simulated))

    def abort(self) -> None:
        assert self.session is not None
        self.session.abort()

    def emergency_stop_now(self) -> None:
        """Stop the arm at once (no lock: the loop may be mid-tick), then end the session."""
        session = self.session
        if session is None:
            return
        if hasattr(session.loop, "emergency_stop"):
            session.loop.emergency_stop()
        if not session.protocol.is_terminal:
            session.abort(reason="emergency stop")

    # ----- what the panels show ----------------------------------------------------------
    def psr_snapshot(self) -> PsrSnapshot | None:
        if self.session is None:
            return None
        controller = self.session.loop.controller
        table: tuple[tuple[str, str, float], ...] = ()
        try:
            from psr.table2 import extension_table
            from psr.tests import format_test

            table = tuple((_text(row.prefix, format_test), _text(row.best_test, format_test),
                           float(row.pseudo_probability)) for row in extension_table(controller.learner))
        except ImportError:
            pass
        return PsrSnapshot(
            stage=str(controller.stage),
            exploration_probability=float(getattr(controller, "exploration_probability_", float("nan"))),
            core_test_predictions=dict(controller.core_test_predictions()),
            table2=table,
        )

    def _model(self) -> Any:
        if self._robot_model is None:
            from robot.model import RobotModel

            self._robot_model = RobotModel.load(self.robot)
        return self._robot_model

    def robot_scene(self) -> RobotScene | None:
        model = self._model()
        return RobotScene(model.model, model.collision_model, model.visual_model, np.asarray(model.rest, dtype=float))

    def overlay(self, frame: FrameRecord) -> np.ndarray:
        from perception.overlay import draw_overlay

        image = frame.image if frame.image is not None else np.zeros((480, 640, 3), np.uint8)
        if frame.perception is None:
            return image
        return draw_overlay(image, frame.perception, frame.truth_label)

    def shadow(self, q: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float], float] | None:
        """(the shadow image, the wall's centre [m], its width [m]) for joints ``q``."""
        from robot.shadow import DEFAULT_WALL, render_shadow

        model = self._model()
        if q.shape != (model.nq,):
            return None
        image = render_shadow(model, q, size=(320, 240), bgr=True)
        return image, tuple(float(c) for c in DEFAULT_WALL.centre), float(DEFAULT_WALL.width_m)

    def close(self) -> None:
        try:
            if self.session is not None:
                self.session.close()
        finally:
            self.store.close()


def _text(test: Any, format_test: Callable[[Any], str]) -> str:
    return test if isinstance(test, str) else format_test(test)


def make_backend(data_dir: Path, camera: str = "synthetic", robot: str = "wam4", seed: int = 0,
                 phase_seconds: float = 300.0) -> SessionBackend:
    """The backend of ``shadowpsr console``: the embedded default unless told otherwise."""
    return SessionBackend(data_dir, camera=camera, robot=robot, seed=seed, phase_seconds=phase_seconds)
