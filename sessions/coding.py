"""Imitation coding of paper III-B: behaviours {Nod, Talk, None} -> binary actions and observations.

The robot is the agent. Its behaviour X_t gives the action and the person's behaviour Y_t
the observation:

    A_t = 0 if X_t == Y_{t-1} else 1      (the robot imitated the person's last behaviour)
    O_t = 0 if Y_t == X_t     else 1      (the person matched the robot)

Before the first step the person is taken to be at rest: Y_{-1} = "None" (``INITIAL_BEHAVIOUR``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence

import numpy as np

from sessions.exceptions import SessionError
from sessions.records import BEHAVIOURS

INITIAL_BEHAVIOUR = "None"
"""Y_{-1}: the person's behaviour assumed before the first step (hands at rest)."""


class CodingError(SessionError):
    """A behaviour outside {Nod, Talk, None} or an action outside {0, 1}."""


def check_behaviour(name: str, what: str = "behaviour") -> str:
    """``name`` if it is one of BEHAVIOURS; otherwise a one-line error naming it."""
    if name not in BEHAVIOURS:
        raise CodingError(f"{what} {name!r} is not one of {', '.join(BEHAVIOURS)}")
    return name


def code_step(x_t: str, y_prev: str | None, y_t: str) -> tuple[int, int]:
    """(A_t, O_t) of one step (III-B); ``y_prev`` None means the first step (Y_{-1} = "None")."""
    check_behaviour(x_t, "robot behaviour")
    check_behaviour(y_t, "person behaviour")
    previous = INITIAL_BEHAVIOUR if y_prev is None else check_behaviour(y_prev, "previous person behaviour")
    return int(x_t != previous), int(y_t != x_t)


def code_sequence(xs: Sequence[str], ys: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Code two whole behaviour streams: (actions (T,), observations (T,)) as int arrays."""
    if len(xs) != len(ys):
        raise CodingError(f"behaviour streams differ in length: {len(xs)} robot vs {len(ys)} person")
    actions = np.zeros(len(xs), dtype=np.int64)  # (T,)
    observations = np.zeros(len(xs), dtype=np.int64)  # (T,)
    previous: str | None = None
    for t, (x_t, y_t) in enumerate(zip(xs, ys)):
        actions[t], observations[t] = code_step(x_t, previous, y_t)
        previous = y_t
    return actions, observations


def person_behaviour(frame_labels: Iterable[str | None], previous: str | None = None) -> str:
    """Y_t from the per-frame labels of one step: the majority label.

    Rule (documented for the study's methods section):
    - frames with no hand found (label None) do not vote; labels outside BEHAVIOURS are an error;
    - a tie between the most frequent labels goes to the label seen LAST among the tied ones
      (the most recent evidence; the recogniser lags the hand, so later frames are closer to
      what the person is doing at the end of the step);
    - a step with no voting frame keeps the previous step's behaviour (``previous``), and is
      "None" (hands at rest) when there is no previous step.
    """
    votes = [check_behaviour(label, "frame label") for label in frame_labels if label is not None]
    if not votes:
        return INITIAL_BEHAVIOUR if previous is None else check_behaviour(previous, "previous behaviour")
    counts = Counter(votes)
    best = max(counts.values())
    tied = {label for label, count in counts.items() if count == best}
    for label in reversed(votes):
        if label in tied:
            return label
    raise AssertionError("unreachable: a tied label is always among the votes")


def robot_behaviour_for(
    action: int,
    y_prev: str | None,
    rng: np.random.Generator,
    current: str | None = None,
) -> str:
    """X_{t+1} that realises action A_{t+1} given the person's last behaviour Y_t = ``y_prev``.

    Action 0 (imitate): X_{t+1} = Y_t. Action 1 (do something else), the documented rule:
    if the robot's current behaviour ``current`` already differs from Y_t the robot keeps it
    (a run of non-matching behaviour, the [1 1] state of Fig. 2, without needless switching);
    otherwise it picks uniformly, with the seeded ``rng``, one of the two behaviours other
    than Y_t.
    """
    if action not in (0, 1):
        raise CodingError(f"action must be 0 or 1, got {action!r}")
    previous = INITIAL_BEHAVIOUR if y_prev is None else check_behaviour(y_prev, "previous person behaviour")
    if action == 0:
        return previous
    if current is not None and check_behaviour(current, "current robot behaviour") != previous:
        return current
    others = [name for name in BEHAVIOURS if name != previous]
    return others[int(rng.integers(len(others)))]
