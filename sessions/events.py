"""A session's one event stream: everything that happens, in order, to every subscriber alike.

The events are the loop's records (:class:`~sessions.records.FrameRecord` per camera frame,
:class:`~sessions.records.StepRecord` per step), protocol transitions
(:class:`~sessions.protocol.Transition`), survey answers (:class:`SurveySubmitted`), alerts
(:class:`Alert`: the camera lost or back, a failure inside the loop, the robot driver stopping the arm), notes on the session's
timeline (:class:`Note`: the experimenter's, and the console's record of who held which role)
and the end (:class:`SessionClosed`). Storage (SQLite), the Rerun recording, the command line's progress
and the console each subscribe once and pick the kinds they keep; each event is made once,
by the session, and goes forward to the subscribers in the order they subscribed.

Subscribers run on the thread that holds the session's lock (the one that caused the
event): they must be quick and take no lock other than their own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sessions.protocol import ProtocolError, SurveyAnswers, Transition
from sessions.records import FrameRecord, StepRecord

ALERT_KINDS: tuple[str, ...] = ("camera lost", "camera back", "loop error", "disk full", "robot stopped")
NOTE_KINDS: tuple[str, ...] = ("note", "role")
"""note: the experimenter's free text ("participant laughed"); role: who took or left which role,
who pressed the emergency stop (kept with the session, as the console saw it)."""
NOTE_MAX_CHARS = 2000


def note_text(text: object, kind: str) -> str:
    """The text of a new note of ``kind``, stripped; an unknown kind, empty or over-long text ->
    ProtocolError saying which."""
    if kind not in NOTE_KINDS:
        raise ProtocolError(f"note kind {kind!r} unknown; use one of {', '.join(NOTE_KINDS)}")
    text = text.strip() if isinstance(text, str) else ""
    if not text:
        raise ProtocolError("a note needs some text")
    if len(text) > NOTE_MAX_CHARS:
        raise ProtocolError(f"a note has at most {NOTE_MAX_CHARS} characters, this one {len(text)}")
    return text


@dataclass(frozen=True)
class SurveySubmitted:
    """The answers of one phase's survey (IV-B), as stored."""

    phase: str
    answers: SurveyAnswers
    time_s: float  # [s] session clock


@dataclass(frozen=True)
class Alert:
    """Something the experimenter must know about now."""

    kind: str  # one of ALERT_KINDS
    message: str
    time_s: float  # [s] session clock


@dataclass(frozen=True)
class Note:
    """A stamp on the session's timeline: an experimenter's note or a role change."""

    seq: int  # 0, 1, 2, ... within the session
    kind: str  # one of NOTE_KINDS
    author: str  # who wrote it, e.g. "experimenter, client 3"
    text: str
    time_s: float  # [s] session clock
    wall_time: float  # [s] UNIX time


@dataclass(frozen=True)
class SessionClosed:
    """The session reached its end: "completed" or "aborted"."""

    status: str
    time_s: float  # [s] session clock


Event = FrameRecord | StepRecord | Transition | SurveySubmitted | Alert | Note | SessionClosed
Subscriber = Callable[[Event], None]


class EventStream:
    """Publish each event once to every subscriber, in subscription order."""

    def __init__(self) -> None:
        self._subscribers: list[Subscriber] = []

    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]:
        """Receive every later event; returns the function that unsubscribes."""
        self._subscribers.append(subscriber)
        return lambda: self._subscribers.remove(subscriber) if subscriber in self._subscribers else None

    def publish(self, event: Event) -> None:
        for subscriber in tuple(self._subscribers):
            subscriber(event)
