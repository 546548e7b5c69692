"""The database's subscription to a session's events (sessions.events).

A :class:`sessions.session.Session` publishes everything once; this subscriber writes it to
the SQLite store (:mod:`sessions.storage`) like any screen would show it: steps, transitions
with the phase marks they imply, surveys, notes and the final status, each written once. It
runs under the session's lock and takes only the store's.
"""

from __future__ import annotations

from sessions.events import Event, Note, SessionClosed, SurveySubmitted
from sessions.protocol import PAUSED, RUNNING, Transition
from sessions.records import StepRecord
from sessions.storage import Store


class StoreWriter:
    """The database's subscription: steps, transitions (and the phase marks they imply),
    surveys and the final status, written once each."""

    def __init__(self, store: Store, session_id: str) -> None:
        self.store = store
        self.session_id = session_id

    def __call__(self, event: Event) -> None:
        store, sid = self.store, self.session_id
        if isinstance(event, StepRecord):
            store.add_step(sid, event)
        elif isinstance(event, Transition):
            store.add_transition(sid, event)
            if event.event == "start_phase" and event.phase is not None:
                store.mark_phase(sid, event.phase, started_s=event.time_s)
            elif event.event == "stop_phase" and event.phase is not None:
                store.mark_phase(sid, event.phase, ended_s=event.time_s, end_reason=event.detail)
            elif event.event == "abort" and event.from_state in (RUNNING, PAUSED) and event.phase is not None:
                store.mark_phase(sid, event.phase, ended_s=event.time_s, end_reason="aborted")
        elif isinstance(event, SurveySubmitted):
            store.add_survey(sid, event.phase, event.answers)
        elif isinstance(event, Note):
            store.add_note(sid, event)
        elif isinstance(event, SessionClosed):
            store.set_status(sid, event.status)
