"""The console's app logic against a real in-process ViserServer and real websocket clients.

The session behind it is the real one (sessions.session.Session with its SQLite store and
Rerun recording) around the behaviour-level loop, so these tests stay fast; the pixel loop
is exercised by the browser test. The console reaches the session only through its typed
operations and read models.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from viser import _messages
from wire_client import WireClient

from app.console.access import resolve_token, token_matches
from app.console.config import ConsoleConfig
from app.console.controller import SETUP, ConsoleController, ControlError, InvalidField, NotConnected, NotExperimenter
from app.console.panels import robot_scene
from app.console.server import ConsoleServer
from app.console.state import NO_ANSWER
from app.errors import CommandError
from sessions.embedded import build_behaviour_loop, default_controller_factory
from sessions.loop import InteractionLoop, LoopConfig
from sessions.participants import IntentParticipant
from sessions.protocol import ABORTED, CALIBRATION, COMPLETED, PAUSED, READY, RUNNING, SURVEY
from sessions.rig import BehaviourRig
from sessions.sensing import CameraLost, ConfusionSensor, SensedFrame

ORDER = ("imitate", "non-imitate")


def behaviour_loop(seed: int, intent: str, robot: str, camera: str):
    return build_behaviour_loop(seed=seed, intent=intent)


class PluggableSensor:
    """A behaviour-level sensor with a cable that can be pulled: no frame while unplugged."""

    def __init__(self, seed: int) -> None:
        self.inner = ConfusionSensor(seed=seed)
        self.plugged = True

    def sense(self, truth: str | None) -> SensedFrame:
        if not self.plugged:
            raise CameraLost("camera 'test' delivered no frame")
        return self.inner.sense(truth)

    def probe(self) -> bool:
        return self.plugged


PLUGGED: list[PluggableSensor] = []  # the sensors of the loops pluggable_loop built


def pluggable_loop(seed: int, intent: str, robot: str, camera: str) -> InteractionLoop:
    config = LoopConfig(seed=seed, phase=intent, keep_images=False)
    sensor = PluggableSensor(seed)
    PLUGGED.append(sensor)
    return InteractionLoop(config, IntentParticipant(intent, seed=seed), default_controller_factory(seed, step_rate_hz=8.0),
                           sensor, BehaviourRig())


@pytest.fixture
def controller(tmp_path: Path):
    made = ConsoleController(tmp_path / "data", loop_factory=behaviour_loop, phase_seconds=60.0)
    yield made
    made.close()


@pytest.fixture
def make_console(tmp_path: Path):
    consoles: list[ConsoleServer] = []

    def make(token: str | None = None, loop_factory=behaviour_loop, phase_seconds: float = 60.0) -> ConsoleServer:
        data = tmp_path / f"data{len(consoles)}"
        console = ConsoleServer(ConsoleConfig(port=0, token=token),
                                ConsoleController(data, loop_factory=loop_factory, phase_seconds=phase_seconds))
        console.start()
        consoles.append(console)
        return console

    yield make
    for console in consoles:
        console.stop()


def wait_until(predicate, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        time.sleep(0.05)


def run_first_phase(console: ConsoleServer, participant: str, steps: int, consent: str = "full-video"):
    """As the experimenter: register, calibrate, start the first phase and let ``steps`` steps run."""
    controller, cid = console.controller, console.controller.experimenter_id
    controller.new_participant(cid, participant, consent, ORDER)
    controller.finish_calibration(cid)
    controller.start_phase(cid)
    wait_until(lambda: console.controller.live.snapshot()[4].steps >= steps)
    return controller, cid


SESSION_MESSAGES = {"GuiImageMessage", "GuiPanelMessage", "GridMessage", "MeshMessage", "ImageMessage"}


def test_a_client_without_the_token_gets_nothing_of_the_session(make_console) -> None:
    console = make_console(token="correct-horse-battery")
    experimenter = WireClient(console.port)
    experimenter.wait_for(lambda m: (m.get("props") or {}).get("label") == "Access token")
    experimenter.set_value("Access token", "correct-horse-battery")
    experimenter.click("Enter")
    experimenter.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    experimenter.set_value("Participant ID", "P-secret-01")
    experimenter.click("Register participant")
    wait_until(lambda: console.controller.state == CALIBRATION)

    stranger = WireClient(console.port)
    stranger.receive_for(1.5)
    types = {m["type"] for m in stranger.messages}
    assert not types & SESSION_MESSAGES, types & SESSION_MESSAGES
    assert "P-secret-01" not in stranger.texts()
    assert "Register participant" not in stranger.texts()
    stranger.set_value("Access token", "wrong-token-guess")
    stranger.click("Enter")
    stranger.wait_for(lambda m: "wrong token" in str(m.get("updates", "")))
    assert not {m["type"] for m in stranger.messages} & SESSION_MESSAGES

    stranger.set_value("Access token", "correct-horse-battery")
    stranger.click("Enter")
    stranger.wait_for(lambda m: "P-secret-01" in str(m.get("updates", "")) + str(m.get("props", "")))
    assert "GuiImageMessage" in {m["type"] for m in stranger.messages}
    assert "Register participant" not in stranger.texts()  # the second browser observes
    for client in (experimenter, stranger):
        client.close()


def test_token_rule_loopback_and_network_addresses() -> None:
    assert resolve_token("127.0.0.1", None) is None
    assert resolve_token("::1", None) is None
    generated = resolve_token("0.0.0.0", None)
    assert generated is not None and len(generated) >= 12
    assert resolve_token("0.0.0.0", None) != generated
    assert resolve_token("192.168.1.20", "given-token-1") == "given-token-1"
    with pytest.raises(CommandError):
        resolve_token("0.0.0.0", "short")
    assert token_matches("given-token-1", " given-token-1 ")
    assert not token_matches("given-token-1", "given-token-2")


def test_only_the_experimenter_changes_the_session(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    observer = WireClient(console.port)
    observer.wait_for(lambda m: m["type"] == "GuiImageMessage")
    observer.receive_for(0.5)
    assert "Register participant" not in observer.texts()
    # The observer replays the experimenter's button: it is not in the observer's scope.
    uuid = experimenter.uuid_of("Register participant")
    experimenter.set_value("Participant ID", "P02")
    observer.send(_messages.GuiUpdateMessage(uuid, {"value": True}))
    observer.receive_for(0.5)
    assert console.controller.state == SETUP
    observer_id = next(c for c in console.verified_clients() if not console.controller.is_experimenter(c.client.client_id))
    with pytest.raises(NotExperimenter):
        console.controller.new_participant(observer_id.client.client_id, "P02", "full-video", ORDER)

    # The experimenter leaves: the role is free and the observer can take it, deliberately (a dialog).
    experimenter.close()
    observer.wait_for(lambda m: m.get("updates", {}).get("visible") is True and m.get("uuid") == observer.uuid_of(
        "Take the experimenter role…"))
    observer.click("Take the experimenter role…")
    observer.wait_for(lambda m: m["type"] == "GuiModalMessage" and "Take the experimenter role" in m.get("title", ""))
    assert console.controller.experimenter_id is None  # nothing yet: the dialog asks first
    observer.click("Take the role")
    observer.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    observer.set_value("Participant ID", "P02")
    observer.click("Register participant")
    wait_until(lambda: console.controller.state == CALIBRATION)
    observer.close()


def _try_all(controller: ConsoleController, client: int) -> None:
    """Every action the current state does not allow is refused with a reason."""
    probes = {
        "pause": lambda: controller.pause(client),
        "resume": lambda: controller.resume(client),
        "stop_phase": lambda: controller.stop_phase(client),
        "start_phase": lambda: controller.start_phase(client),
        "abort": lambda: controller.abort(client),
        "finish_calibration": lambda: controller.finish_calibration(client),
        "record_gesture": lambda: controller.record_gesture(client, "Nod"),
        "submit_survey": lambda: controller.submit_survey(client, 4, 4, "a strategy"),
        "new_participant": lambda: controller.new_participant(client, "P99", "full-video", ORDER),
    }
    allowed = controller.status().allowed
    for name, probe in probes.items():
        if name not in allowed:
            with pytest.raises(ControlError, match="cannot"):
                probe()


def test_every_transition_of_the_session_controls(controller: ConsoleController) -> None:
    assert controller.claim_experimenter(1) and not controller.claim_experimenter(2)
    assert controller.state == SETUP
    _try_all(controller, 1)
    with pytest.raises(InvalidField, match="Participant ID"):
        controller.new_participant(1, "../etc", "full-video", ORDER)
    with pytest.raises(InvalidField, match="Phase order"):
        controller.new_participant(1, "P01", "full-video", ("imitate", "imitate"))
    with pytest.raises(NotExperimenter):
        controller.new_participant(2, "P01", "full-video", ORDER)
    controller.new_participant(1, "P01", "full-video", ORDER)
    assert controller.state == CALIBRATION
    _try_all(controller, 1)
    assert "no camera" in controller.record_gesture(1, "Nod")  # behaviour-level sensing
    controller.finish_calibration(1)
    assert controller.state == READY
    _try_all(controller, 1)
    controller.start_phase(1)
    assert controller.state == RUNNING and controller.status().current_phase == "imitate"
    _try_all(controller, 1)
    for _ in range(40):
        controller.tick()
    controller.pause(1)
    assert controller.state == PAUSED and controller.status().paused_by == "experimenter"
    assert not controller.tick().ran  # a paused phase does not advance
    _try_all(controller, 1)
    controller.resume(1)
    controller.stop_phase(1)
    assert controller.state == SURVEY
    _try_all(controller, 1)
    with pytest.raises(InvalidField, match="Q1"):
        controller.submit_survey(1, 7, 3, "copied it")
    with pytest.raises(InvalidField, match="Q3"):
        controller.submit_survey(1, 5, 3, "  ")
    with pytest.raises(InvalidField, match="Q2"):  # a rating left at "no answer" is never stored as one
        controller.submit_survey(1, "5", NO_ANSWER, "copied it")
    assert controller.status().suggested_survey is not None  # the simulated participant's own answers
    controller.submit_survey(1, 5, 4, "I led and it followed")
    assert controller.state == READY and controller.status().current_phase == "non-imitate"
    # The second phase ends by itself when its time is up.
    controller.start_phase(1)
    while controller.state == RUNNING:
        controller.tick()
    assert controller.state == SURVEY
    assert controller.status().phase_elapsed_s >= 60.0 - 1e-6
    controller.submit_survey(1, 3, 2, "did the opposite")
    assert controller.state == COMPLETED
    assert controller.session is not None
    session_id = controller.session.session_id
    events = [t["event"] for t in controller.store.transitions(session_id)]
    assert events == ["begin_calibration", "finish_calibration", "start_phase", "pause", "resume", "stop_phase",
                      "submit_survey", "start_phase", "stop_phase", "submit_survey"]
    assert controller.store.session(session_id).status == "completed"
    assert [s["q1"] for s in controller.store.surveys(session_id)] == [5, 3]
    # A next participant, then an abort.
    controller.new_participant(1, "P02", "no-video", ORDER[::-1])
    assert controller.status().current_phase is None and controller.status().phase_order == ORDER[::-1]
    controller.abort(1)
    assert controller.state == ABORTED
    assert controller.store.session(controller.session.session_id).status == "aborted"


def test_emergency_stop_stops_the_robot_and_ends_the_session(controller: ConsoleController) -> None:
    controller.claim_experimenter(1)
    controller.new_participant(1, "P03", "full-video", ORDER)
    controller.finish_calibration(1)
    controller.start_phase(1)
    for _ in range(10):
        controller.tick()
    with pytest.raises(NotConnected):
        controller.emergency_stop(2)  # not a screen of this console
    controller.emergency_stop(1)
    session = controller.session
    assert session is not None and session.robot_stopped
    assert controller.state == ABORTED and controller.status().emergency_stopped
    assert controller.store.session(session.session_id).status == "aborted"
    with pytest.raises(ControlError, match="emergency stop"):
        controller.new_participant(1, "P04", "full-video", ORDER)
    controller.release_emergency_stop(1)
    controller.new_participant(1, "P04", "full-video", ORDER)
    assert controller.state == CALIBRATION
    abort = next(t for t in controller.store.transitions(session.session_id) if t["event"] == "abort")
    assert abort["detail"] == "emergency stop (experimenter, client 1)"


def test_camera_lost_pauses_the_phase_and_frames_resume_it(make_console) -> None:
    console = make_console(loop_factory=pluggable_loop)
    client = WireClient(console.port)
    client.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    controller, cid = run_first_phase(console, "P05", steps=3)
    sensor = PLUGGED[-1]
    sensor.plugged = False
    wait_until(lambda: controller.status().paused_by == "camera")
    assert controller.status().camera_lost
    client.wait_for(lambda m: "Camera lost" in str(m.get("updates", "")))
    steps_when_lost = console.controller.live.snapshot()[4].steps
    time.sleep(0.3)
    assert console.controller.live.snapshot()[4].steps == steps_when_lost  # nothing advances while lost
    sensor.plugged = True
    wait_until(lambda: controller.state == RUNNING)
    wait_until(lambda: console.controller.live.snapshot()[4].steps > steps_when_lost)
    assert not controller.status().camera_lost
    client.close()


def test_invalid_input_and_callback_errors_are_shown_not_fatal(make_console, monkeypatch) -> None:
    console = make_console()
    client = WireClient(console.port)
    client.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    client.set_value("Participant ID", "Jane Doe/1")
    client.click("Register participant")
    client.wait_for(lambda m: "no spaces, slashes" in str(m.get("updates", "")))
    assert console.controller.state == SETUP

    client.set_value("Participant ID", "P06")
    client.click("Register participant")
    wait_until(lambda: console.controller.state == CALIBRATION)

    def broken(gesture: str) -> str:
        raise RuntimeError("recorder exploded")

    assert console.controller.wizard is not None
    monkeypatch.setattr(console.controller.wizard, "record", broken)
    client.click("2. Record Nod")
    client.wait_for(lambda m: m["type"] == "NotificationShowMessage" and "recorder exploded" in str(m.get("props")))
    assert "recorder exploded" in (console.controller.status().last_error or "")
    client.click("5. Finish calibration")  # the server still serves
    wait_until(lambda: console.controller.state == READY)
    client.close()


def test_a_second_browser_answers_the_survey_for_the_participant(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(lambda m: (m.get("props") or {}).get("label") == "Register participant")
    participant = WireClient(console.port)
    participant.wait_for(lambda m: (m.get("props") or {}).get("label") == "Use this screen for the participant")
    controller, cid = run_first_phase(console, "P07", steps=2, consent="landmarks")
    participant.click("Use this screen for the participant")
    participant.wait_for(lambda m: (m.get("props") or {}).get("label") == "Submit survey")
    participant_id = controller.participant_screen_id
    assert participant_id is not None and participant_id != cid
    with pytest.raises(NotExperimenter):
        controller.stop_phase(participant_id)  # the participant's screen only answers the survey
    controller.stop_phase(cid)
    participant.wait_for(lambda m: "A few questions (part 1 of 2)" in str(m.get("updates", "")))
    participant.set_value("Q1 The robot could recognize my actions", "5")
    participant.set_value("Q3 Briefly describe your strategy for this phase", "I nodded and it nodded back")
    participant.click("Submit survey")  # Q2 still shows "no answer": refused, the survey stays open
    participant.wait_for(lambda m: "choose an answer" in str(m))
    assert controller.state == SURVEY
    participant.set_value("Q2 The robot could understand my intent", "3")
    participant.click("Submit survey")
    wait_until(lambda: controller.state == READY)
    assert console.controller.session is not None
    answers = console.controller.store.surveys(console.controller.session.session_id)
    assert answers[0]["q1"] == 5 and answers[0]["q3"] == "I nodded and it nodded back"
    for client in (experimenter, participant):
        client.close()


def test_camera_and_robot_choice(controller: ConsoleController) -> None:
    controller.claim_experimenter(1)
    with pytest.raises(InvalidField, match="unknown robot"):
        controller.choose_sources(1, "synthetic", "no-such-arm")
    assert controller.robot == "wam4"
    controller.choose_sources(1, "synthetic", "ur5")
    scene = robot_scene(controller.robot)
    assert controller.robot == "ur5" and scene is not None and scene.model.nq == 6
    controller.new_participant(1, "P08", "full-video", ORDER)
    with pytest.raises(ControlError, match="cannot choose sources"):
        controller.choose_sources(1, "0", "wam4")  # not while a participant's session is open


def test_registration_chooses_the_order_rule_and_the_paper_exact_controller(tmp_path: Path) -> None:
    asked: list[dict[str, object]] = []

    def loop_with_options(seed: int, intent: str, robot: str, camera: str, **options: object) -> InteractionLoop:
        asked.append({"intent": intent, **options})
        return build_behaviour_loop(seed=seed, intent=intent, paper_exact=bool(options.get("paper_exact", False)))

    made = ConsoleController(tmp_path / "data", loop_factory=loop_with_options, phase_seconds=60.0)
    try:
        made.claim_experimenter(1)
        made.new_participant(1, "P01", "full-video", "counterbalanced")  # ordinal 1: the paper's order
        assert made.status().phase_order == ORDER and asked[-1] == {"intent": "imitate"}
        made.abort(1)
        made.new_participant(1, "P02", "full-video", "counterbalanced", paper_exact=True)  # ordinal 2: reversed
        assert made.status().phase_order == ORDER[::-1] and asked[-1] == {"intent": "non-imitate", "paper_exact": True}
        assert made.session is not None and made.session._loop.controller.paper_exact
        made.abort(1)
        made.new_participant(1, "P03", "full-video", "paper")
        assert made.status().phase_order == ORDER
        made.abort(1)
        with pytest.raises(InvalidField, match="Phase order"):
            made.new_participant(1, "P04", "full-video", "shuffled")
        rows = made.store.sessions()
        assert [(r.config["phase_order_rule"], r.config["paper_exact"]) for r in rows] == \
            [("counterbalanced", False), ("counterbalanced", True), ("paper", False)]
    finally:
        made.close()
