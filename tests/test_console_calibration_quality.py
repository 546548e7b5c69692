"""The console's calibration wizard shows the calibration quality report and never installs a worse one silently.

Real pixel loop (the embedded default: a simulated person in front of the synthetic camera),
real session and store; the wizard is driven through the console controller as the browser
drives it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from app.console.controller import ConsoleController
from sessions.protocol import CALIBRATION, READY

ORDER = ("imitate", "non-imitate")


def _quick_embedded_loop(seed: int, intent: str, robot: str, camera: str):
    from sessions.embedded import CONSOLE_READ_TIMEOUT_S, build_embedded_loop

    return build_embedded_loop(seed=seed, intent=intent, robot=robot, calibration_seconds=12.0,
                               read_timeout_s=CONSOLE_READ_TIMEOUT_S)


@pytest.fixture
def controller(tmp_path: Path):
    made = ConsoleController(tmp_path / "data", loop_factory=_quick_embedded_loop, phase_seconds=60.0)
    assert made.claim_experimenter(1)
    yield made
    made.close()


def test_a_wrong_marker_colour_and_a_mislabelled_segment_give_the_clis_warnings(controller: ConsoleController) -> None:
    controller.new_participant(1, "P-cal-01", "full-video", ORDER)
    assert controller.state == CALIBRATION
    in_use = controller.session.calibration
    assert in_use is not None and in_use.quality is not None
    feedback = controller.set_marker_colour(1, (230, 60, 60))  # red: not this person's band
    assert "not the band" in feedback or "found in 0/" in feedback
    wizard = controller.wizard
    assert wizard is not None
    # a mislabelled segment: the person shows Talk while the wizard records "Nod"
    wizard.frames["Nod"] = controller.session.capture_frames(90, "Talk")
    for gesture in ("Talk", "None"):
        feedback = controller.record_gesture(1, gesture)
    assert "cross-validated accuracy on the calibration clip" in feedback  # the CLI's report line
    warnings = controller.calibration_warnings()
    assert any("marker colour given" in w for w in warnings), warnings  # replaced by the band's own, said so
    assert any(w.startswith("Nod: only") and "record the Nod segment" in w for w in warnings), warnings
    assert any("worse than the one in use" in w for w in warnings), warnings
    assert wizard.fitted is not None and wizard.fitted.quality.worse_than(in_use.quality)
    # Finish keeps the working calibration and says so; the calibration stays open
    feedback = controller.finish_calibration(1)
    assert feedback.startswith("kept the calibration in use")
    assert controller.session.calibration is in_use and controller.state == CALIBRATION
    # recorded again, correctly: it installs
    wizard.frames.pop("Nod")
    controller.record_gesture(1, "Nod")
    assert not any(w.startswith("Nod: only") for w in controller.calibration_warnings())
    fitted = wizard.fitted
    assert fitted is not None and fitted.quality.class_accuracy["Nod"] >= 0.9
    feedback = controller.finish_calibration(1)
    assert "calibration installed" in feedback and not feedback.startswith("worse")
    assert controller.session.calibration is fitted and controller.state == READY
