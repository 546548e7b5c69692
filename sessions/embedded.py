"""Ready-made loops: the embedded default (pixels + simulated WAM) and the behaviour-level sweep loop.

``build_embedded_loop`` is what ``shadowpsr session run`` drives (and the console, through
``build_console_loop``): a simulated
participant with an intent is rendered live by perception's synthetic camera, recognised by
the real GesturePipeline (calibrated automatically from a short synthetic calibration clip
of the same person, as each participant is calibrated in IV-B), the robot's gestures play on
the simulated WAM, and the participant reacts to the robot behaviour recognised from the
arm's *measured* joints. Loops with an arm step at EMBODIED_STEP_RATE_HZ (1 Hz, measured:
docs/sessions-loop.md), with Algorithm 1's exploration schedule in seconds; the paper's
8 Hz human-human rate stays for reproduce and the behaviour-level quick arm.

``build_behaviour_loop`` is the same loop without pixels or kinematics (sessions.sensing.
ConfusionSensor, sessions.rig.BehaviourRig), for sweeps over many participants.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TypedDict

import numpy as np

from perception.calibration import Calibration
from perception.frames import FrameSource
from perception.person import PersonAppearance
from psr.controller import Algorithm1Controller
from psr.gradient import GradientPSR
from robot.drivers import RobotDriver
from robot.model import RobotModel
from sessions.exceptions import SessionError
from sessions.loop import ControllerFactory, InteractionLoop, LoopConfig, SimulatedPerson
from sessions.participants import IntentParticipant
from sessions.rig import ArmRig, BehaviourRig
from sessions.sensing import ConfusionSensor, PixelSensor

CALIBRATION_SECONDS = 24.0
"""Length of the synthetic calibration clip: each gesture performed several times (III-A)."""

HUMAN_STEP_RATE_HZ = 8.0
"""The paper's human-human rate (reproduce, and loops with the behaviour-level BehaviourRig)."""
EMBODIED_STEP_RATE_HZ = 1.0
"""Default step rate of every loop with a kinematic arm, chosen by measurement against the
simulated WAM's gesture switches (~1.35 s) and recognition (docs/sessions-loop.md)."""

# Algorithm 1's schedule in seconds of the phase: the controller's step-based defaults
# (decay 0.995 per move, 200-step error windows, >= 200 steps before discovery) read at 8 Hz.
EXPLORATION_DECAY_PER_S = 0.995**8  # alpha multiplier per second of moves
ERROR_WINDOW_S = 25.0  # [s] window of the one-step prediction error
MIN_EXPLORATION_S = 25.0  # [s] before discovery may run
DISCOVERY_TOLERANCE_AT_8HZ = 0.02  # change of the windowed error that counts as settled (200 steps)
MIN_WINDOW_STEPS = 25  # below this the windowed error is too coarse and discovery may see a constant history
MOVE_DWELL_S = 10.0
"""[s] how long a move keeps executing its test (psr.controller rule 6): the person's answer to a
pattern arrives only after the arm shows it (the simulated WAM: 0.8-2.8 s after the command,
docs/sessions-loop.md) and after the time she allows the robot before judging it (2 s before she
has seen it react, sessions.participants.REACTION_PRIOR_S), so a test executed for one step
measures her answer to the previous pattern, not to this one. 10 s: the best of 5, 8, 10, 12
and 15 s on the tuning seeds 1-2 (docs/paper-departures.md)."""
SETTLE_S = 3.0
"""[s] a test's execution counts for its realised success (psr.controller rules 5, 6) once it has
run this long in a row: the arm's latency plus about a second of the person's reaction."""


class ScheduleOptions(TypedDict):
    """Algorithm1Controller's schedule options (psr.controller)."""

    exploration_decay: float
    error_window: int
    min_steps_before_discovery: int
    discovery_tolerance: float
    move_steps: int
    settle_steps: int


def schedule_options(step_rate_hz: float, move_dwell_s: float = MOVE_DWELL_S, settle_s: float = SETTLE_S) -> ScheduleOptions:
    """Algorithm1Controller options that explore and then exploit on the same time scale at any step rate.

    The decay is per move, converted from EXPLORATION_DECAY_PER_S at one move per step (moves
    of length 2 make alpha fall a little slower); the settling tolerance grows as 1 / sqrt of
    the window's step count, so discovery waits for the same statistical change. Windows and
    the wait before discovery are at least MIN_WINDOW_STEPS steps (this binds below 1 Hz).
    At 8 Hz these are exactly the controller's defaults, except the move's dwell: a move keeps
    executing its test for ``move_dwell_s`` seconds (``move_steps``; 0 s: one execution, the paper)
    and an execution counts for the test's realised success after ``settle_s`` seconds in a row.
    """
    if not step_rate_hz > 0:
        raise SessionError(f"step_rate_hz must be positive, got {step_rate_hz}")
    window = max(MIN_WINDOW_STEPS, int(round(ERROR_WINDOW_S * step_rate_hz)))
    return {
        "exploration_decay": float(EXPLORATION_DECAY_PER_S ** (1.0 / step_rate_hz)),
        "error_window": window,
        "min_steps_before_discovery": max(MIN_WINDOW_STEPS, int(round(MIN_EXPLORATION_S * step_rate_hz))),
        "discovery_tolerance": DISCOVERY_TOLERANCE_AT_8HZ * float(np.sqrt(200.0 / window)),
        "move_steps": max(1, int(round(move_dwell_s * step_rate_hz))),
        "settle_steps": int(round(settle_s * step_rate_hz)),
    }


def default_controller_factory(seed: int, max_length: int = 2, step_rate_hz: float | None = None,
                               paper_exact: bool = False) -> ControllerFactory:
    """A fresh Algorithm 1 controller over the paper's PSR (all tests of length <= 2) per phase.

    ``step_rate_hz`` given: the exploration schedule is the seconds-based one of
    :func:`schedule_options`; else the controller's step-based defaults. ``paper_exact``: the
    rules of Algorithm 1 as written (psr.controller; docs/paper-departures.md).
    """

    def make() -> Algorithm1Controller:
        learner = GradientPSR(n_actions=2, n_observations=2, max_length=max_length)
        if step_rate_hz is None:
            return Algorithm1Controller(learner, seed=seed, paper_exact=paper_exact)
        # paper_exact: the controller itself keeps one-step moves and no settling (rule 6 off)
        return Algorithm1Controller(learner, seed=seed, paper_exact=paper_exact, **schedule_options(step_rate_hz))

    return make


def embodied_config(seed: int = 0, phase: str = "imitate", step_rate_hz: float = EMBODIED_STEP_RATE_HZ,
                    frame_rate_hz: float = 30.0, keep_images: bool = True) -> LoopConfig:
    """LoopConfig for a loop with an arm: EMBODIED_STEP_RATE_HZ unless ``step_rate_hz`` is given."""
    return LoopConfig(step_rate_hz=step_rate_hz, frame_rate_hz=frame_rate_hz, seed=seed, phase=phase, keep_images=keep_images)


def _person(seed: int, intent: str, tendency_to_mimic: float, config: LoopConfig,
            person: SimulatedPerson | None) -> SimulatedPerson:
    if person is not None:
        return person
    return IntentParticipant(intent=intent, tendency_to_mimic=tendency_to_mimic, seed=seed, step_rate_hz=config.step_rate_hz)


def calibrate_synthetic_person(person: PersonAppearance, seed: int, frame_rate_hz: float, size: tuple[int, int],
                               seconds: float = CALIBRATION_SECONDS, cache_dir: Path | None = None) -> Calibration:
    """perception.Calibration fitted on a synthetic clip of ``person`` doing each gesture in turn.

    ``cache_dir`` (e.g. the data folder's ``cache``): the calibration is read from there when it
    was fitted before for exactly these inputs and code (sessions.calibration_cache), else fitted
    and kept there."""
    if cache_dir is not None:
        from sessions.calibration_cache import cached_calibration, calibration_key

        key = calibration_key(person, seed, frame_rate_hz, size, seconds, _fit_synthetic_clip)
        return cached_calibration(cache_dir, key, lambda: _fit_synthetic_clip(person, seed, frame_rate_hz, size, seconds))
    return _fit_synthetic_clip(person, seed, frame_rate_hz, size, seconds)


def _fit_synthetic_clip(person: PersonAppearance, seed: int, frame_rate_hz: float, size: tuple[int, int],
                        seconds: float) -> Calibration:
    """The synthetic calibration clip of ``person`` and the calibration fitted on it (the cache's recipe)."""
    from perception.calibration import fit_calibration
    from perception.synthetic import SyntheticCamera
    from perception.timeline import Timeline

    n_frames = int(round(seconds * frame_rate_hz))
    timeline = Timeline.random(np.random.default_rng([seed, 22]), n_frames, min_frames=int(frame_rate_hz), max_frames=int(3 * frame_rate_hz))
    clip = SyntheticCamera(person, seed=seed * 7919 + 1, width=size[0], height=size[1], fps=frame_rate_hz, timeline=timeline, n_frames=n_frames)
    packets = list(clip)
    return fit_calibration([p.image for p in packets], [p.truth for p in packets])


def build_arm_rig(robot: str, seed: int = 0, window_s: float | None = None,
                  driver: RobotDriver | None = None) -> tuple[ArmRig, RobotModel]:
    """robot.GesturePlayer -> ``driver`` (default a connected robot.SimulatedDriver) for ``robot``,
    recognised by robot.recognise_behaviour over the last ``window_s`` seconds (default
    robot.recognition.RECOMMENDED_WINDOW_S)."""
    from robot.drivers import SimulatedDriver
    from robot.gestures import GesturePlayer
    from robot.recognition import RECOMMENDED_WINDOW_S, recognise_behaviour

    model = RobotModel.load(robot)
    if driver is None:
        driver = SimulatedDriver(model, seed=seed)
        driver.connect()

    def recognise(measured: np.ndarray, dt: float) -> str:
        return recognise_behaviour(measured, dt, model)

    return ArmRig(GesturePlayer(model), driver, recognise, window_s=window_s or RECOMMENDED_WINDOW_S), model


def build_embedded_loop(
    seed: int = 0,
    intent: str = "imitate",
    robot: str = "wam4",
    *,
    config: LoopConfig | None = None,
    tendency_to_mimic: float = 0.0,
    person: SimulatedPerson | None = None,
    controller_factory: ControllerFactory | None = None,
    paper_exact: bool = False,
    camera_size: tuple[int, int] = (640, 480),
    calibration_seconds: float = CALIBRATION_SECONDS,
    read_timeout_s: float = 2.0,
    driver: RobotDriver | None = None,
    render_ahead: bool = False,
    calibration_cache: Path | None = None,
) -> InteractionLoop:
    """The embedded default loop (see the module docstring).

    ``driver``: a connected hardware driver for ``robot`` (e.g. robot.ros2_driver's) instead of
    the simulated one: the simulated participant then reacts to the real arm's measured
    joints; run it in real time (speed="realtime").
    ``config`` defaults to embodied_config(seed, intent) (EMBODIED_STEP_RATE_HZ);
    ``controller_factory`` to a fresh Algorithm 1 controller over GradientPSR(max_length=2)
    each phase, scheduled in seconds at the config's step rate (``paper_exact``: Algorithm 1
    as written, docs/paper-departures.md); ``person`` to an IntentParticipant(intent,
    tendency_to_mimic, seed). ``render_ahead``: the synthetic camera renders in a second
    process while the pipeline classifies (sessions.render_ahead: the same frames, bit for bit;
    worth it with two cores and a loop run as fast as it goes). ``calibration_cache``: a folder
    where the simulated participant's calibration is kept (calibrate_synthetic_person).
    """
    from perception.pipeline import GesturePipeline
    from perception.synthetic import SyntheticCamera

    config = config or embodied_config(seed, intent)
    if config.seed != seed:
        config = replace(config, seed=seed)
    appearance = PersonAppearance.random(np.random.default_rng([seed, 21]))
    calibration = calibrate_synthetic_person(appearance, seed, config.frame_rate_hz, camera_size, calibration_seconds,
                                             calibration_cache)
    synthetic = SyntheticCamera(appearance, seed=seed * 7919 + 2, width=camera_size[0], height=camera_size[1], fps=config.frame_rate_hz)
    camera: FrameSource = synthetic
    if render_ahead:
        from sessions.render_ahead import RenderAheadCamera

        camera = RenderAheadCamera(synthetic)
    rig, _ = build_arm_rig(robot, seed=seed, driver=driver)
    return InteractionLoop(
        config,
        _person(seed, intent, tendency_to_mimic, config, person),
        controller_factory or default_controller_factory(seed, step_rate_hz=config.step_rate_hz, paper_exact=paper_exact),
        PixelSensor(camera, GesturePipeline(calibration), read_timeout_s=read_timeout_s),
        rig,
    )


def build_behaviour_loop(
    seed: int = 0,
    intent: str = "imitate",
    *,
    config: LoopConfig | None = None,
    tendency_to_mimic: float = 0.0,
    person: SimulatedPerson | None = None,
    controller_factory: ControllerFactory | None = None,
    paper_exact: bool = False,
    perception_accuracy: float = 0.9,
    robot_latency_frames: int = 4,
    robot: str | None = None,
) -> InteractionLoop:
    """The same loop without pixels for large sweeps (sessions.sensing.ConfusionSensor).

    ``robot`` None: a behaviour-level arm (BehaviourRig: the commanded behaviour is seen
    ``robot_latency_frames`` frames late, an arm as quick as the step rate); a robot name
    (e.g. "wam4"): the real gesture player, simulated driver and recognition (ArmRig), so the
    participant sees what the simulated arm can actually show; its default step rate is then
    EMBODIED_STEP_RATE_HZ (HUMAN_STEP_RATE_HZ without an arm) and the controller is scheduled
    in seconds at the config's step rate.
    """
    if config is None:
        config = LoopConfig(seed=seed, phase=intent, keep_images=False) if robot is None else embodied_config(seed, intent, keep_images=False)
    if not 0.0 <= perception_accuracy <= 1.0:
        raise SessionError(f"perception_accuracy must be in [0, 1], got {perception_accuracy}")
    return InteractionLoop(
        config,
        _person(seed, intent, tendency_to_mimic, config, person),
        controller_factory or default_controller_factory(seed, step_rate_hz=config.step_rate_hz, paper_exact=paper_exact),
        ConfusionSensor(accuracy=perception_accuracy, seed=seed),  # lag and no-hand rate: defaults
        BehaviourRig(latency_frames=robot_latency_frames) if robot is None else build_arm_rig(robot, seed=seed)[0],
    )


def build_live_loop(
    source: FrameSource | str,
    calibration: Calibration,
    robot: str = "wam4",
    *,
    seed: int = 0,
    config: LoopConfig | None = None,
    controller_factory: ControllerFactory | None = None,
    paper_exact: bool = False,
    driver: RobotDriver | None = None,
    read_timeout_s: float = 2.0,
) -> InteractionLoop:
    """A loop for a real person: frames from ``source`` (a perception FrameSource, or a spec
    for perception.sources.open_source such as "0" or "video.mp4"), classified with the
    person's ``calibration``; the robot is the simulated WAM unless a connected hardware
    ``driver`` (robot.drivers.RobotDriver) is given. Run it with speed="max" (the camera paces it).
    ``config`` defaults to embodied_config(seed) (EMBODIED_STEP_RATE_HZ)."""
    from perception.pipeline import GesturePipeline
    from perception.sources import open_source

    camera = open_source(source) if isinstance(source, str) else source
    rig, _ = build_arm_rig(robot, seed=seed, driver=driver)
    config = config or embodied_config(seed)
    return InteractionLoop(
        config,
        None,
        controller_factory or default_controller_factory(seed, step_rate_hz=config.step_rate_hz, paper_exact=paper_exact),
        PixelSensor(camera, GesturePipeline(calibration), read_timeout_s=read_timeout_s),
        rig,
    )


CONSOLE_READ_TIMEOUT_S = 0.25
"""[s] the console's camera wait: a lost camera must not hold the loop (and the controls) long."""


def build_console_loop(seed: int, intent: str, robot: str, camera: str, driver: RobotDriver | None = None,
                       paper_exact: bool = False) -> InteractionLoop:
    """The console's loop for one participant: the embedded default on ``robot`` with the
    synthetic camera ("synthetic"), else a real person in front of ``camera`` (a webcam index,
    a video file or ``ros2:/TOPIC``), classified first with the embedded default's calibration
    until the calibration wizard installs the person's own. ``driver``: a connected hardware
    driver for ``robot`` (default: the simulated arm). ``paper_exact``: Algorithm 1 as written."""
    if camera == "synthetic":
        return build_embedded_loop(seed=seed, intent=intent, robot=robot, read_timeout_s=CONSOLE_READ_TIMEOUT_S,
                                   driver=driver, paper_exact=paper_exact)
    config = embodied_config(seed, intent)
    appearance = PersonAppearance.random(np.random.default_rng([seed, 21]))
    calibration = calibrate_synthetic_person(appearance, seed, config.frame_rate_hz, (640, 480))
    return build_live_loop(camera, calibration, robot, seed=seed, config=config, read_timeout_s=CONSOLE_READ_TIMEOUT_S,
                           driver=driver, paper_exact=paper_exact)
