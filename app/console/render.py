"""Pure rendering of the panels' content: images and Markdown built once, sent to every browser.

No viser here: the publisher renders each piece once per update and hands the same bytes
or text to every verified client's handle.
"""

from __future__ import annotations

import cv2
import numpy as np

from app.console.controller import SETUP, ControllerStatus
from app.console.live import ErrorTally
from sessions.protocol import ABORTED, COMPLETED, PAUSED, RUNNING, SURVEY
from sessions.records import BEHAVIOURS, StepRecord
from sessions.views import PsrSnapshot

# BGR colours of the behaviours in the strip.
BEHAVIOUR_COLOURS: dict[str, tuple[int, int, int]] = {
    "Nod": (90, 170, 60),  # green
    "Talk": (40, 140, 235),  # orange
    "None": (120, 120, 120),  # grey
}


def encode_jpeg(image_bgr: np.ndarray, quality: int = 75) -> bytes:
    """JPEG bytes of a BGR image (what viser's image element displays)."""
    ok, data = cv2.imencode(".jpg", image_bgr, [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return data.tobytes()


def fit_width(image: np.ndarray, width: int) -> np.ndarray:
    """``image`` scaled down to ``width`` pixels wide (kept as is when already narrower)."""
    if image.shape[1] <= width:
        return image
    height = round(image.shape[0] * width / image.shape[1])
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def camera_placeholder(text: str, width: int = 320, height: int = 240) -> np.ndarray:
    """A dark image with a centred message, shown before frames arrive or when the camera is lost."""
    image = np.full((height, width, 3), 30, np.uint8)
    size = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)[0]
    cv2.putText(image, text, ((width - size[0]) // 2, height // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                (220, 220, 220), 1, cv2.LINE_AA)
    return image


def behaviour_strip(steps: tuple[StepRecord, ...], n_columns: int, width: int = 640) -> np.ndarray:
    """The person's (Y) and the robot's (X) behaviour over the last steps, with the coded a/o pairs.

    One column per step, newest on the right; rows: person, robot, then the pair "a o"
    (paper III-B: a = 0 when the robot did what the person did last, o = 0 when the person
    did what the robot did).
    """
    label_w, row_h, pair_h, legend_h = 62, 26, 36, 22
    height = 2 * row_h + pair_h + legend_h + 6
    image = np.full((height, width, 3), 250, np.uint8)
    col_w = (width - label_w) / n_columns
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(image, "person", (4, row_h - 8), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "robot", (4, 2 * row_h - 8), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "a", (4, 2 * row_h + 16), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "o", (4, 2 * row_h + 32), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    recent = steps[-n_columns:]
    offset = n_columns - len(recent)
    for i, step in enumerate(recent):
        x0 = int(label_w + (offset + i) * col_w)
        x1 = max(x0 + 1, int(label_w + (offset + i + 1) * col_w) - 1)
        for row, behaviour in enumerate((step.person_behaviour, step.robot_behaviour)):
            colour = BEHAVIOUR_COLOURS.get(behaviour, (0, 0, 0))
            cv2.rectangle(image, (x0, row * row_h + 2), (x1, (row + 1) * row_h - 2), colour, -1)
        pair_colour = (40, 40, 40) if step.action == step.observation else (30, 30, 200)
        cx = (x0 + x1) // 2
        cv2.putText(image, str(step.action), (cx - 5, 2 * row_h + 16), font, 0.5, pair_colour, 1, cv2.LINE_AA)
        cv2.putText(image, str(step.observation), (cx - 5, 2 * row_h + 32), font, 0.5, pair_colour, 1,
                    cv2.LINE_AA)
    x = label_w
    y = height - 6
    for behaviour in BEHAVIOURS:
        cv2.rectangle(image, (x, y - 11), (x + 14, y), BEHAVIOUR_COLOURS[behaviour], -1)
        cv2.putText(image, behaviour, (x + 18, y), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        x += 84
    cv2.putText(image, "red: a != o   newest ->", (width - 215, y), font, 0.45, (90, 90, 90), 1, cv2.LINE_AA)
    return image


def _rate(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def psr_markdown(psr: PsrSnapshot, tally: ErrorTally, matches: int, max_tests: int = 12) -> str:
    """The PSR panel: stage, exploration probability, core tests, Table II, one-step error."""
    lines = [
        f"**Stage** `{psr.stage}` &nbsp; **exploration p** `{psr.exploration_probability:.3f}`",
        "",
        f"**One-step error** PSR `{_rate(tally.psr_rate)}` vs naive `{_rate(tally.naive_rate)}` "
        f"over {tally.steps} steps; robot matched person {matches}/{tally.steps}",
        "",
        "| Table II prefix | most likely test | Pr |",
        "|---|---|---|",
    ]
    if psr.table2:
        lines += [f"| `{prefix}` | `{test}` | {p:.2f} |" for prefix, test, p in psr.table2]
    else:
        lines.append("| – | (no steps yet) | |")
    tests = sorted(psr.core_test_predictions.items(), key=lambda item: -item[1])[:max_tests]
    shown = f"the {len(tests)} most likely" if len(tests) < len(psr.core_test_predictions) else "all"
    lines += ["", f"**Core tests**: {len(psr.core_test_predictions)}; Pr(q | h) now, {shown}:", "",
              "| test | Pr | test | Pr |", "|---|---|---|---|"]
    for i in range(0, len(tests), 2):
        pair = tests[i:i + 2]
        cells = [f"`{name}` | {value:.2f}" for name, value in pair]
        if len(cells) == 1:
            cells.append(" | ")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _clock(seconds: float) -> str:
    seconds = max(0.0, seconds)
    return f"{int(seconds // 60):d}:{int(seconds % 60):02d}"


PAUSE_REASONS = {"experimenter": "by the experimenter", "camera": "camera lost", "error": "after an error",
                 "no experimenter": "no experimenter connected"}


def state_words(status: ControllerStatus) -> str:
    """The console's state in words that cannot be mistaken: how an ended session ended, why a phase is paused."""
    if status.state == SETUP:
        return "**NO SESSION** (register a participant)"
    if status.state == COMPLETED:
        return "**COMPLETED** (every phase and survey done)"
    if status.state == ABORTED:
        why = status.end_detail or "aborted"
        return f"**ABORTED** ({why}; kept, marked aborted)"
    if status.state == PAUSED:
        return f"**PAUSED** ({PAUSE_REASONS.get(status.paused_by or '', status.paused_by or 'paused')})"
    return f"**{status.state.upper()}**"


def status_markdown(status: ControllerStatus, steps: int, role: str) -> str:
    """Session status, the phase's and session's clocks and the recent events, plus this browser's role.

    Between phases the phase clock and step count are 0 (nothing of the last phase lingers)."""
    phase = status.current_phase or "–"
    order = " → ".join(f"**{p}**" if p == status.current_phase else p for p in status.phase_order) or "–"
    between = status.state not in (RUNNING, PAUSED, SURVEY)
    elapsed = 0.0 if between else status.phase_elapsed_s
    shown_steps = 0 if between else steps
    remaining = status.phase_length_s - elapsed
    lines = [
        state_words(status) + f" &nbsp; participant `{status.participant_id or '–'}` &nbsp; you: *{role}*",
        "",
        f"phase `{phase}` ({order}) &nbsp; phase clock {_clock(elapsed)} / "
        f"{_clock(status.phase_length_s)} (left {_clock(remaining)}) &nbsp; step {shown_steps} &nbsp; "
        f"session clock {_clock(status.session_clock_s)}",
    ]
    lines += ["", f"<small>camera `{status.camera}` &nbsp; robot `{status.robot}` ({status.robot_driver})</small>"]
    if status.last_error:
        lines += ["", f"⚠ last error: {status.last_error}"]
    if status.events:
        lines += ["", "<small>" + "<br>".join(f"{_clock(t)} {m}" for t, m in status.events[-4:]) + "</small>"]
    if status.recent_sessions and status.state in (SETUP, COMPLETED, ABORTED):
        lines += ["", "<small>ended sessions: " + "; ".join(f"`{sid}` {state}" for sid, state in status.recent_sessions)
                  + "</small>"]
    return "\n".join(lines)


def banner_markdown(status: ControllerStatus) -> str:
    """A prominent banner for the emergency stop, a lost camera and a missing experimenter ("" when all is well)."""
    parts = []
    if status.emergency_stopped:
        parts.append("## EMERGENCY STOP: the robot is stopped")
    if status.camera_lost:
        parts.append("## ⚠ Camera lost: " + ("phase paused, resumes when frames return" if status.state == PAUSED
                                             else "no frames; a phase cannot start"))
    if status.state == PAUSED and status.paused_by == "no experimenter":
        parts.append("## ⚠ No experimenter connected: phase paused (take the role to resume)")
    return "\n\n".join(parts)


SHORTCUTS_EXPERIMENTER = ("**Keys** &nbsp; `S` start phase · `P` pause / resume · `X` stop phase early · "
                          "`N` note (Enter keeps it) · `Esc` EMERGENCY STOP, from anywhere on the page")
SHORTCUTS_OBSERVER = "**Keys** &nbsp; `Esc` EMERGENCY STOP, from anywhere on the page"


def participant_markdown(status: ControllerStatus) -> str:
    """The participant's screen: only what the participant should see (no condition, no data)."""
    if status.emergency_stopped:
        return "## The robot has been stopped\n\nPlease stay where you are; the experimenter will come to you."
    if status.state == SURVEY:
        return (f"## A few questions (part {status.phase_number} of {len(status.phase_order)})\n\n"
                "Please answer about the part you have just done, then press *Submit survey*.")
    if status.state == COMPLETED:
        return "## Thank you!\n\nThat was the last part. The experimenter will be with you in a moment."
    return "## Please wait\n\nThe experimenter will tell you when to continue."


def label_markdown(label: str | None, probabilities: np.ndarray | None, truth: str | None) -> str:
    """The recognised gesture large with its probability; for a simulated person, the truth small.

    The full p(Nod, Talk, None) is drawn on the camera image by perception's overlay.
    """
    if label is None:
        text = "### gesture: – <small>(no hand classified)</small>"
    else:
        confidence = "" if probabilities is None else f" <small>p = {float(np.max(probabilities)):.2f}</small>"
        text = f"### gesture: {label}{confidence}"
    if truth is not None:
        text += f" <small>(simulated: {truth})</small>"
    return text
