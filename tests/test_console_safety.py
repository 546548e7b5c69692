"""The console for a real study: a stop on every screen, no phase unwatched, deliberate roles, a blind
participant screen, confirmations, fresh IDs, camera checks, clear states, late joiners, notes,
the token gate per address, and a running console's session exported while it records.

Real in-process ViserServer, real websocket clients (tests/wire_client.py: what a browser on the
network receives), the real Session (SQLite + Rerun) around behaviour-level loops.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pytest
from test_console_app import ORDER, PLUGGED, behaviour_loop, pluggable_loop, run_first_phase, wait_until
from wire_client import WireClient

from app.cli import main
from app.console.access import TokenGate, is_loopback_only, resolve_token
from app.console.config import ConsoleConfig
from app.console.controller import ConsoleController, ControlError, InvalidField
from app.console.server import ConsoleServer
from sessions import entities as E
from sessions.embedded import build_behaviour_loop
from sessions.protocol import ABORTED, PAUSED, READY, RUNNING, SURVEY
from sessions.recovery import entity_row_counts, has_footer, verify_recording
from sessions.storage import Store

SESSION_MESSAGES = {"GuiImageMessage", "GuiPanelMessage", "GridMessage", "MeshMessage", "ImageMessage"}


def arm_loop(seed: int, intent: str, robot: str, camera: str):
    """Behaviour-level sensing with the simulated WAM: real frame streams and arm poses, fast steps."""
    return build_behaviour_loop(seed=seed, intent=intent, robot="wam4")


@pytest.fixture
def make_console(tmp_path: Path):
    consoles: list[ConsoleServer] = []

    def make(token: str | None = None, loop_factory=behaviour_loop, phase_seconds: float = 60.0) -> ConsoleServer:
        controller = ConsoleController(tmp_path / f"data{len(consoles)}", loop_factory=loop_factory,
                                       phase_seconds=phase_seconds)
        console = ConsoleServer(ConsoleConfig(port=0, token=token), controller)
        console.start()
        consoles.append(console)
        return console

    yield make
    for console in consoles:
        console.stop()


def texts_of(messages: list[dict]) -> str:
    """The text in these messages (what a person would read), as WireClient.texts gives for all."""
    parts = []
    for m in messages:
        props = m.get("props") or {}
        parts += [props[k] for k in ("_markdown", "label", "_html", "title", "body") if isinstance(props.get(k), str)]
        parts += [v for v in (m.get("updates") or {}).values() if isinstance(v, str)]
    return "\n".join(parts)


def _label(label: str):
    return lambda m: (m.get("props") or {}).get("label") == label


def _shown(text: str):
    return lambda m: text in str(m.get("updates", "")) + str(m.get("props", ""))


def test_an_observer_stops_the_robot_from_its_own_screen(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    observer = WireClient(console.port)
    observer.wait_for(_label("EMERGENCY STOP (Esc)"))
    assert "Register participant" not in observer.texts()
    controller, _ = run_first_phase(console, "P-estop", steps=3)
    session = controller.session
    assert session is not None
    observer.click("EMERGENCY STOP (Esc)")
    wait_until(lambda: controller.state == ABORTED)  # the session's end is published before the console's flag is set
    wait_until(lambda: controller.status().emergency_stopped)
    assert session.robot_stopped and controller.status().emergency_stopped
    observer.wait_for(_shown("EMERGENCY STOP: the robot is stopped"))
    abort = next(t for t in controller.store.transitions(session.session_id) if t["event"] == "abort")
    observer_id = next(c for c in controller.roles.viewers if c != controller.experimenter_id)
    assert abort["detail"] == f"emergency stop (observer, client {observer_id})"
    for client in (experimenter, observer):
        client.close()


def test_the_phase_pauses_without_an_experimenter_and_the_role_is_taken_deliberately(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    observer = WireClient(console.port)
    observer.wait_for(_label("EMERGENCY STOP (Esc)"))
    controller, _ = run_first_phase(console, "P-left", steps=2)
    experimenter.close()  # the experimenter's browser goes away mid-phase
    wait_until(lambda: controller.state == PAUSED)
    assert controller.status().paused_by == "no experimenter" and controller.experimenter_id is None
    steps = controller.live.snapshot()[4].steps
    time.sleep(0.5)
    assert controller.live.snapshot()[4].steps == steps  # nothing runs unwatched
    late = WireClient(console.port)  # a screen joining now does not get the role by connecting
    late.wait_for(_label("EMERGENCY STOP (Esc)"))
    late.receive_for(0.5)
    assert controller.experimenter_id is None and "Register participant" not in late.texts()
    observer.wait_for(_shown("No experimenter connected"))
    observer.click("Take the experimenter role…")
    observer.wait_for(lambda m: m["type"] == "GuiModalMessage")
    observer.wait_for(_label("Cancel"))
    observer.click("Cancel")
    observer.receive_for(0.5)
    assert controller.experimenter_id is None
    observer.click("Take the experimenter role…")
    observer.messages.clear()  # the second dialog's buttons are new
    observer.wait_for(_label("Take the role"))
    observer.click("Take the role")
    wait_until(lambda: controller.experimenter_id is not None)
    assert controller.state == PAUSED  # the new experimenter resumes by hand
    observer.wait_for(_label("Resume (P)"))
    controller.resume(controller.experimenter_id)
    wait_until(lambda: controller.live.snapshot()[4].steps > steps)
    session = controller.session
    assert session is not None
    notes = [n["text"] for n in controller.store.notes(session.session_id) if n["kind"] == "role"]
    assert any("disconnected; the phase was paused" in n for n in notes)
    assert any("took the experimenter role (confirmed)" in n for n in notes)
    for client in (observer, late):
        client.close()


def test_the_participant_screen_shows_only_the_survey_or_please_wait(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    participant = WireClient(console.port)
    participant.wait_for(_label("Use this screen for the participant"))
    controller, cid = run_first_phase(console, "P-blind", steps=2)
    participant.click("Use this screen for the participant")
    participant.wait_for(_shown("Please wait"))
    first = len(participant.messages)  # from here on it is the participant's screen
    participant.receive_for(1.5)  # mid-phase: nothing of the session reaches it
    kinds = {m["type"] for m in participant.messages[first:]}
    assert not kinds & SESSION_MESSAGES, kinds & SESSION_MESSAGES

    def after_switch() -> str:
        return texts_of(participant.messages[first:])

    for secret in ("imitate", "P-blind", "Table II", "simulated", "gesture", "RUNNING"):
        assert secret not in after_switch(), secret
    controller.stop_phase(cid)
    participant.wait_for(_shown("A few questions (part 1 of 2)"))
    participant.receive_for(0.5)
    assert "imitate" not in after_switch() and "prefilled" not in after_switch()
    assert "EMERGENCY STOP (Esc)" in participant.texts()
    participant.set_value("Q3 Briefly describe your strategy for this phase", "I copied it")
    participant.set_value("Q1 The robot could recognize my actions", "6")
    participant.set_value("Q2 The robot could understand my intent", "5")
    participant.click("Submit survey")
    wait_until(lambda: controller.state == READY)
    participant.wait_for(_shown("Please wait"))
    for client in (experimenter, participant):
        client.close()


def test_stopping_early_and_aborting_ask_first(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    controller, _ = run_first_phase(console, "P-confirm", steps=2)
    experimenter.wait_for(_label("Stop phase early… (X)"))
    experimenter.click("Stop phase early… (X)")
    modal = experimenter.wait_for(lambda m: m["type"] == "GuiModalMessage")
    assert modal["title"] == "Stop the phase early?"
    experimenter.wait_for(_shown("It ends now and its survey opens"))
    experimenter.wait_for(_label("Cancel"))
    time.sleep(0.3)
    assert controller.state == RUNNING  # nothing happened yet
    experimenter.click("Cancel")
    experimenter.wait_for(lambda m: m["type"] == "GuiCloseModalMessage")
    assert controller.state == RUNNING
    experimenter.click("Abort session…")
    experimenter.messages.clear()
    experimenter.wait_for(lambda m: m["type"] == "GuiModalMessage" and m.get("title") == "Abort the session?")
    experimenter.wait_for(_label("Abort the session"))
    time.sleep(0.3)
    assert controller.state == RUNNING
    experimenter.click("Abort the session")
    wait_until(lambda: controller.state == ABORTED)
    experimenter.wait_for(_shown("**ABORTED** (aborted by the experimenter"))
    experimenter.close()


def test_each_new_session_gets_a_fresh_participant_id(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    controller, cid = run_first_phase(console, "P-fresh", steps=1)
    controller.abort(cid)
    uuid = experimenter.uuid_of("Participant ID")
    experimenter.wait_for(lambda m: m.get("uuid") == uuid and (m.get("updates") or {}).get("value") == "sim-002")
    with pytest.raises(InvalidField, match="already has 1 session"):
        controller.new_participant(cid, "P-fresh", "full-video", ORDER)
    experimenter.set_value("Participant ID", "P-fresh")
    experimenter.click("Register participant")
    experimenter.wait_for(_shown("already has 1 session(s) (aborted)"))
    assert controller.state == ABORTED
    controller.new_participant(cid, "P-fresh", "full-video", ORDER, another_session=True)  # a deliberate choice
    assert controller.state == "calibration"
    experimenter.close()


def test_no_phase_starts_without_camera_frames(make_console) -> None:
    console = make_console(loop_factory=pluggable_loop)
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    controller, cid = console.controller, console.controller.experimenter_id
    controller.new_participant(cid, "P-cam", "full-video", ORDER)
    controller.finish_calibration(cid)
    PLUGGED[-1].plugged = False
    with pytest.raises(ControlError, match="camera delivers no frames"):
        controller.start_phase(cid)
    assert controller.state == READY and controller.status().camera_lost
    experimenter.wait_for(_shown("no frames; a phase cannot start"))
    PLUGGED[-1].plugged = True
    controller.start_phase(cid)
    assert controller.state == RUNNING and not controller.status().camera_lost
    experimenter.close()


def test_clocks_reset_between_phases_and_a_late_joiner_sees_the_state_at_once(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    controller, cid = run_first_phase(console, "P-late", steps=8)
    controller.pause(cid)
    late = WireClient(console.port)  # joins while nothing changes
    late.wait_for(_shown("Table II prefix"), timeout=5)  # the PSR as it is, not an empty panel
    late.wait_for(_shown("(by the experimenter)"), timeout=5)
    controller.resume(cid)
    controller.stop_phase(cid)
    status = controller.status()
    assert status.state == SURVEY and status.phase_elapsed_s > 0 and status.steps_in_phase > 0
    controller.submit_survey(cid, 4, 4, "led")
    status = controller.status()
    assert status.state == READY and status.phase_elapsed_s == 0 and status.steps_in_phase == 0
    assert controller.live.snapshot()[4].steps == 0 and controller.live.snapshot()[0] is None
    experimenter.wait_for(_shown("phase clock 0:00 / 1:00"))
    for client in (experimenter, late):
        client.close()


def test_notes_from_the_console(make_console) -> None:
    console = make_console()
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    controller, cid = run_first_phase(console, "P-notes", steps=2)
    experimenter.set_value("Note", "participant laughed")
    experimenter.click("Add note (N, Enter)")
    experimenter.wait_for(_shown("note kept at"))
    with pytest.raises(InvalidField, match="Note"):
        controller.add_note(cid, "   ")
    session = controller.session
    assert session is not None
    notes = controller.store.notes(session.session_id)
    assert [n["text"] for n in notes if n["kind"] == "note"] == ["participant laughed"]
    assert notes[-1]["author"] == f"experimenter, client {cid}" and notes[-1]["time_s"] > 0
    experimenter.close()


def _stored_steps(data_dir: Path, session_id: str) -> int:
    """Steps of this session another process would read from the database now."""
    store = Store(data_dir, create=False)
    try:
        return store.step_count(session_id)
    finally:
        store.close()


def test_a_session_recorded_by_a_running_console_exports_as_a_readable_recording(make_console, tmp_path: Path,
                                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    console = make_console(loop_factory=arm_loop)
    experimenter = WireClient(console.port)
    experimenter.wait_for(_label("Register participant"))
    # a step seen live is in the database and the recording within their flush intervals (0.25 s,
    # 0.2 s): one step later (1 s at the arm's step rate) both hold the step before it
    controller, cid = run_first_phase(console, "P-live", steps=3)
    session = controller.session
    assert session is not None and not has_footer(session.recording_path)
    wait_until(lambda: _stored_steps(controller.data_dir, session.session_id) >= 2)  # however loaded the machine
    data = ["--data-dir", str(controller.data_dir)]
    assert main(["sessions", "export", session.session_id, "-o", str(tmp_path / "live"), *data]) == 0
    err = capsys.readouterr().err
    assert "is still running" in err
    exported = tmp_path / "live" / "recording.rrd"
    assert verify_recording(exported)[0]
    counts = entity_row_counts(exported)
    steps_exported = len((tmp_path / "live" / "steps.csv").read_text().strip().splitlines()) - 1
    assert counts[E.LOOP_ACTION] == steps_exported >= 2
    assert counts[E.ROBOT_Q_MEASURED] == counts[E.arm_link("wam_tool")] > 0
    assert main(["replay", session.session_id, "--check", *data]) == 0
    assert "still running" in capsys.readouterr().out
    assert controller.state == RUNNING  # the console went on recording meanwhile
    experimenter.close()


def test_the_token_rule_and_the_lockout_per_address(make_console, caplog: pytest.LogCaptureFixture) -> None:
    assert resolve_token("127.0.0.1", None) is None and resolve_token("::1", None) is None
    assert is_loopback_only("127.0.0.1") and not is_loopback_only("127.0.0.2") and not is_loopback_only("0.0.0.0")
    assert resolve_token("127.0.0.2", None) is not None  # the rest of 127/8 gets a token too
    clock = [0.0]
    gate = TokenGate("correct-horse-battery", max_attempts=3, lockout_s=60.0, clock=lambda: clock[0])
    for _ in range(3):
        assert not gate.check("10.0.0.5", "guess")
    assert gate.locked("10.0.0.5") and not gate.check("10.0.0.5", "correct-horse-battery")
    assert gate.check("10.0.0.6", "correct-horse-battery")  # another address is not locked
    clock[0] = 61.0
    assert gate.check("10.0.0.5", "correct-horse-battery")

    console = make_console(token="correct-horse-battery")
    caplog.set_level(logging.WARNING, logger="app.console.access")
    for attempt in range(5):  # five wrong tokens over three connections: the count follows the address
        if attempt in (0, 2, 4):
            client = WireClient(console.port)
            client.wait_for(_label("Access token"))
        client.set_value("Access token", f"wrong-{attempt}")
        client.click("Enter")
        client.wait_for(_shown("wrong token" if attempt < 4 else "too many wrong tokens"))
        if attempt in (1, 3, 4):
            client.close()
    retry = WireClient(console.port)
    retry.wait_for(_shown("too many wrong tokens from this address"))
    retry.set_value("Access token", "correct-horse-battery")
    retry.click("Enter")
    retry.receive_for(1.0)
    assert not {m["type"] for m in retry.messages} & SESSION_MESSAGES  # locked out, even with the right token
    assert sum("wrong access token from 127.0.0.1" in r.getMessage() for r in caplog.records) == 5
    assert any("locked out" in r.getMessage() for r in caplog.records)
    retry.close()
