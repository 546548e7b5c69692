"""The embedded default's own participants are read: what the console shows a new user first.

Each participant is built exactly as the console builds it (calibrated from its clip in one
room, read in another). Participant 0 is the console's first; a perception change that loses
it fails here. Participant 7 is an open case (its band and sleeve defeat the recogniser).
"""

from __future__ import annotations

import pytest

from sessions.perception_check import read_embedded_participant


@pytest.mark.parametrize("seed", [0, 2, 8])
def test_the_consoles_participants_are_read(seed: int) -> None:
    accuracy, _ = read_embedded_participant(seed, hold=45, skip=10)
    assert accuracy >= 0.9, f"participant {seed}: frame accuracy {accuracy:.2f}"


@pytest.mark.xfail(reason="open (issue 11): participant 7 reads no frame in the room it is run in", strict=False)
def test_participant_7_is_read() -> None:
    accuracy, _ = read_embedded_participant(7, hold=45, skip=10)
    assert accuracy >= 0.9, f"participant 7: frame accuracy {accuracy:.2f}"
