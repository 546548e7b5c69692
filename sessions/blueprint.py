"""The Rerun layout a session's recording opens with: what a reviewer sees first (paper Fig. 4,
the behaviour strip of Fig. 5, the PSR's predictions), on the session's own timeline."""

from __future__ import annotations

import rerun.blueprint as rrb

from sessions import entities as E

PERSON_EYE = ((1.7, -1.1, 1.25), (-0.3, 0.25, 0.55))  # [m] the 3D view from the person's side: eye, target


def review_blueprint() -> rrb.Blueprint:
    """The layout for reviewing a session on one timeline (the session clock): the arm in 3D with
    its shadow on the wall and the camera with the overlay on the left; the behaviour strip and
    protocol state as lanes, the PSR's predictions and core tests, and the protocol events,
    surveys and notes on the right."""
    eye, target = PERSON_EYE
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin=E.WORLD, name="arm and its shadow (the person's side)",
                                  eye_controls=rrb.EyeControls3D(position=eye, look_target=target, eye_up=(0, 0, 1))),
                rrb.Spatial2DView(origin=E.CAMERA, name="camera with overlay"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.StateTimelineView(origin="/", contents=[f"/{E.STRIP}/**", f"/{E.PROTOCOL_STATE}"],
                                      name="behaviour strip (person Y, robot X, a o) and protocol state"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=E.PSR, name="PSR predictions and core tests"),
                    rrb.TimeSeriesView(origin=E.PERCEPTION, name="gesture probabilities"),
                    rrb.TimeSeriesView(origin=E.CONTROLLER, name="controller"),
                    rrb.TimeSeriesView(origin=E.LOOP, name="a/o stream"),
                    rrb.TimeSeriesView(origin=E.ROBOT, name="robot joints [rad]"),
                ),
                rrb.TextLogView(origin="/", contents=[f"/{E.PROTOCOL}", "/survey/**", f"/{E.NOTES}", f"/{E.ALERTS}"],
                                name="protocol, surveys, notes, alerts"),
                row_shares=[2, 3, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=E.TIMELINE_TIME),
        collapse_panels=True,
    )
