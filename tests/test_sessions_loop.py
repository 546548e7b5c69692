"""The closed interaction loop: cadence, coding, phases, listeners, determinism, real pixels."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from sessions.coding import code_step, person_behaviour
from psr.controller import Algorithm1Controller
from psr.gradient import GradientPSR
from sessions.embedded import (
    EMBODIED_STEP_RATE_HZ, MOVE_DWELL_S, SETTLE_S, build_behaviour_loop, default_controller_factory, schedule_options,
)
from sessions.exceptions import SessionError
from sessions.loop import InteractionLoop, LoopConfig, LoopStopped
from sessions.participants import IntentParticipant
from sessions.records import FrameRecord, StepRecord
from sessions.rig import BehaviourRig
from sessions.sensing import PixelSensor


def _run_frames(loop: InteractionLoop, n: int) -> tuple[list[FrameRecord], list[StepRecord]]:
    """Tick ``n`` frames; every FrameRecord and StepRecord the loop made, in order."""
    frames: list[FrameRecord] = []
    steps: list[StepRecord] = []
    for _ in range(n):
        frame, step = loop.tick()
        frames.append(frame)
        if step is not None:
            steps.append(step)
    return frames, steps


def test_step_cadence_and_coding_of_every_step() -> None:
    loop = build_behaviour_loop(seed=3, intent="imitate")
    frames, steps = _run_frames(loop, 300)
    # 30 fps and 8 Hz: exactly 8 steps per 30 frames, every frame in exactly one step
    assert len(frames) == 300 and len(steps) == 80
    assert sum(len(s.frame_labels) for s in steps) == 300
    assert Counter(len(s.frame_labels) for s in steps[:8]) == Counter({4: 6, 3: 2})
    previous = None
    for s in steps:
        assert s.person_behaviour == person_behaviour(s.frame_labels, previous=previous)
        assert (s.action, s.observation) == code_step(s.robot_behaviour, previous, s.person_behaviour)
        assert len(s.predicted_observation) == 2 and abs(sum(s.predicted_observation) - 1) < 1e-6
        assert s.simulated_participant and s.phase == "imitate"
        previous = s.person_behaviour
    assert [s.step for s in steps] == list(range(80))
    assert steps[0].naive_observation is None and steps[1].naive_observation == steps[0].observation


def test_phases_restart_with_a_fresh_controller_and_emergency_stop() -> None:
    loop = build_behaviour_loop(seed=1, intent="imitate")
    loop.run_steps(50)
    first = loop.controller
    assert first.n_steps_ == 50
    loop.set_phase("non-imitate")
    assert loop.controller is not first and loop.controller.n_steps_ == 0
    assert loop.person is not None and loop.person.intent == "non-imitate"
    steps = loop.run_steps(5)
    assert [s.step for s in steps] == [0, 1, 2, 3, 4] and steps[0].phase == "non-imitate"
    loop.emergency_stop()
    with pytest.raises(LoopStopped):
        loop.tick()
    with pytest.raises(SessionError):
        LoopConfig(step_rate_hz=60.0, frame_rate_hz=30.0)
    with pytest.raises(SessionError):
        loop.run_steps(1, speed="warp")


def test_headless_run_replicates_a_realtime_run() -> None:
    config = LoopConfig(step_rate_hz=8.0, frame_rate_hz=30.0, seed=4, phase="imitate")
    fast = build_behaviour_loop(seed=4, intent="imitate", config=config).run_steps(6, speed="max")
    slow_loop = build_behaviour_loop(seed=4, intent="imitate", config=config)
    slow = slow_loop.run_steps(6, speed="realtime")
    assert fast == slow
    assert slow_loop.time_s == pytest.approx(23 / 30)


def test_intent_changes_what_the_robot_learns_to_do() -> None:
    """Hypothesis 1 in miniature: behaviour-level loop, one participant, 3 minutes per phase."""
    rates = {}
    loop = build_behaviour_loop(seed=3, intent="imitate")
    for phase in ("imitate", "non-imitate"):
        if phase != loop.phase:
            loop.set_phase(phase)
        steps = loop.run_steps(1440)
        rates[phase] = np.mean([s.action == 0 for s in steps[720:]])
    assert rates["imitate"] > rates["non-imitate"]


@pytest.fixture(scope="module")
def synthetic_person():  # type: ignore[no-untyped-def]
    """A synthetic person and the calibration fitted on a clip of them (320 x 240, 16 s)."""
    from perception.person import PersonAppearance

    from sessions.embedded import calibrate_synthetic_person

    person = PersonAppearance.random(np.random.default_rng(8))
    return person, calibrate_synthetic_person(person, seed=8, frame_rate_hz=30.0, size=(320, 240), seconds=16.0)


def test_short_closed_loop_with_real_pixels(synthetic_person) -> None:  # type: ignore[no-untyped-def]
    from perception.pipeline import GesturePipeline
    from perception.synthetic import SyntheticCamera

    person, calibration = synthetic_person
    camera = SyntheticCamera(person, seed=9, width=320, height=240)
    participant = IntentParticipant("imitate", seed=8)
    loop = InteractionLoop(
        LoopConfig(seed=8, phase="imitate"), participant, default_controller_factory(8), PixelSensor(camera, GesturePipeline(calibration)), BehaviourRig()
    )
    frames, steps = _run_frames(loop, 300)  # 80 steps, 10 s
    assert len(frames) == 300 and frames[0].image.shape == (240, 320, 3)
    labelled = [f for f in frames[10:] if f.perception.label is not None]
    accuracy = np.mean([f.perception.label == f.truth_label for f in labelled])
    assert len(labelled) > 0.5 * len(frames) and accuracy > 0.6
    assert len({s.person_behaviour for s in steps}) >= 2  # the participant's gestures came through


def test_arm_rig_shows_a_held_gesture_on_the_simulated_wam() -> None:
    from sessions.embedded import build_arm_rig

    rig, model = build_arm_rig("wam4")
    rig.set_behaviour("Nod")
    for frame in range(120):  # 4 s: the WAM's gestures cycle at 0.2 Hz and blend in
        q_commanded, q_measured = rig.advance(1 / 30, frame / 30)
    assert q_commanded.shape == (model.nq,) and q_measured.shape == (model.nq,)
    assert rig.measured_behaviour() == "Nod"
    rig.set_behaviour("Talk")  # the nod fades out and the talk blends in: seen within 6 s
    seen = []
    for frame in range(120, 300):
        rig.advance(1 / 30, frame / 30)
        seen.append(rig.measured_behaviour())
    assert seen[-1] == "Talk" and seen[0] == "Nod"


def test_embedded_default_loop_runs_pixels_perception_and_the_wam() -> None:
    from sessions.embedded import build_embedded_loop

    loop = build_embedded_loop(seed=2, intent="imitate", camera_size=(320, 240), calibration_seconds=16.0)
    assert loop.config.step_rate_hz == EMBODIED_STEP_RATE_HZ  # the arm's rate, not the human-human 8 Hz
    frames, steps = _run_frames(loop, 150)  # 5 s
    assert len(steps) == int(5 * EMBODIED_STEP_RATE_HZ)
    assert len(frames) == 150 and frames[-1].image.shape == (240, 320, 3)
    assert loop.robot_model is not None and frames[-1].robot_q_measured.shape == (loop.robot_model.nq,)
    assert all(s.measured_robot_behaviour in ("Nod", "Talk", "None") for s in steps)
    assert {s.person_behaviour for s in steps} - {"None"}  # the participant's gestures were recognised
    assert loop.calibration is not None and loop.calibration.examples["Nod"] >= 10
    loop.emergency_stop()
    assert loop.stopped


def test_live_loop_for_a_real_person_reads_a_frame_source(synthetic_person) -> None:  # type: ignore[no-untyped-def]
    from perception.synthetic import SyntheticCamera
    from perception.timeline import Timeline

    from sessions.embedded import build_live_loop

    person, calibration = synthetic_person
    timeline = Timeline.from_labels(["Talk"] * 90 + ["Nod"] * 90)
    source = SyntheticCamera(person, seed=10, width=320, height=240, timeline=timeline, n_frames=180)
    loop = build_live_loop(source, calibration, seed=10, config=LoopConfig(seed=10, step_rate_hz=8.0))
    steps = loop.run_steps(40)
    assert not any(s.simulated_participant for s in steps)
    assert Counter(s.person_behaviour for s in steps[4:22]).most_common(1)[0][0] == "Talk"
    assert Counter(s.person_behaviour for s in steps[28:]).most_common(1)[0][0] == "Nod"


def test_loops_with_an_arm_step_at_the_embodied_rate_and_schedule_in_seconds() -> None:
    arm = build_behaviour_loop(seed=1, intent="imitate", robot="wam4")
    quick = build_behaviour_loop(seed=1, intent="imitate")
    assert arm.config.step_rate_hz == EMBODIED_STEP_RATE_HZ < quick.config.step_rate_hz == 8.0
    fast, slow = schedule_options(8.0), schedule_options(EMBODIED_STEP_RATE_HZ)
    # at 8 Hz the seconds-based schedule is exactly the controller's step-based defaults
    defaults = Algorithm1Controller(GradientPSR(n_actions=2, n_observations=2, max_length=2))
    assert fast["exploration_decay"] == pytest.approx(defaults.exploration_decay)
    assert (fast["error_window"], fast["min_steps_before_discovery"]) == (defaults.error_window, defaults.min_steps_before_discovery)
    assert fast["discovery_tolerance"] == pytest.approx(defaults.discovery_tolerance)
    # alpha after one minute of moves is the same at both rates
    assert fast["exploration_decay"] ** (60 * 8.0) == pytest.approx(slow["exploration_decay"] ** (60 * EMBODIED_STEP_RATE_HZ))
    assert slow["error_window"] / EMBODIED_STEP_RATE_HZ == fast["error_window"] / 8.0
    # moves dwell and settle for the same seconds at both rates (psr.controller rule 6)
    assert slow["move_steps"] / EMBODIED_STEP_RATE_HZ == fast["move_steps"] / 8.0 == MOVE_DWELL_S
    assert slow["settle_steps"] / EMBODIED_STEP_RATE_HZ == fast["settle_steps"] / 8.0 == SETTLE_S
    assert arm.controller.move_steps == slow["move_steps"] and arm.controller.settle_steps == slow["settle_steps"]
    literal = default_controller_factory(1, step_rate_hz=EMBODIED_STEP_RATE_HZ, paper_exact=True)()
    assert (literal.move_steps, literal.settle_steps, literal.exploitation_score) == (1, 0, "model")
    assert literal.exploration_decay == pytest.approx(slow["exploration_decay"])
    arm.set_phase("non-imitate")  # the factory builds the next phase's controller with the same schedule
    assert arm.controller.exploration_decay == pytest.approx(slow["exploration_decay"])


def test_emergency_stop_from_another_thread_ends_a_running_loop() -> None:
    import threading
    import time

    loop = build_behaviour_loop(seed=5, intent="imitate", robot="wam4")
    done: list[list[StepRecord]] = []
    runner = threading.Thread(target=lambda: done.append(loop.run_steps(10**6)))
    runner.start()
    time.sleep(0.5)
    loop.emergency_stop()
    runner.join(timeout=10)
    assert not runner.is_alive() and 0 < len(done[0]) < 10**6
    with pytest.raises(LoopStopped):
        loop.run_steps(1)
