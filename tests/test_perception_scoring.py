"""Known-answer checks of the frame scores benchmarks/perception_factors.py prints (perception.evaluation)."""

from __future__ import annotations

import numpy as np

from perception.evaluation import SCORE_SKIP_FRAMES, PersonEvaluation


def _evaluation(predicted: list[str | None], hidden: list[bool], partly_out: list[bool]) -> PersonEvaluation:
    truth = ["Nod"] * len(predicted)  # one gesture throughout: only the first frames go unscored
    return PersonEvaluation(person=None, calibration=None, truth=truth, predicted=predicted,  # type: ignore[arg-type]
                            hidden=np.array(hidden), states=["ok"] * len(predicted), partly_out=np.array(partly_out))


def test_visible_frames_drop_a_wholly_hidden_hand_and_its_refill_but_keep_a_cut_hand() -> None:
    n = 40
    hidden = [20 <= i < 23 for i in range(n)]  # the hand wholly out of the frame for 3 frames
    partly_out = [30 <= i < 33 for i in range(n)]  # then cut by the frame edge for 3 frames
    predicted: list[str | None] = ["Nod"] * n
    for i in range(20, 23 + SCORE_SKIP_FRAMES - 1):  # nothing read while hidden and while the window refills
        predicted[i] = None
    for i in range(30, 33):
        predicted[i] = None  # the cut hand is not read either
    result = _evaluation(predicted, hidden, partly_out)
    scored = result.scored_mask()
    assert scored.sum() == n - SCORE_SKIP_FRAMES
    visible = result.visible_mask()
    left_out = np.flatnonzero(scored & ~visible)
    assert left_out.tolist() == list(range(20, 23 + SCORE_SKIP_FRAMES - 1))  # hidden, then the refill
    assert visible[30:33].all()  # a hand cut by the edge is still scored as visible
    assert not result.in_view_mask()[30:33].any()  # but not as wholly in view
    assert result.visible_accuracy() == (visible.sum() - 3) / visible.sum()  # only the cut frames are wrong
    assert result.in_view_accuracy() == 1.0
    assert result.frame_accuracy() == (scored.sum() - 3 - len(left_out)) / scored.sum()


def test_visible_accuracy_is_one_when_no_frame_is_visible() -> None:
    n = 12
    result = _evaluation([None] * n, [True] * n, [False] * n)
    assert not result.visible_mask().any()
    assert result.visible_accuracy() == 1.0
    assert result.frame_accuracy() == 0.0
