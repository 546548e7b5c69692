"""Drawing what the pipeline saw on a frame: w, h, f1, f2, the hand contour, the label (Fig. 1a).

An unsure frame shows "unsure" (amber) with its reason and the classifier's guess in
brackets, and its contour dashed in amber, so nobody takes the guess for a reading.
"""

from __future__ import annotations

import cv2
import numpy as np

from perception.hand import STATE_OK, STATE_UNSURE
from perception.labels import GESTURES
from perception.pipeline import PerceptionResult

CONTOUR_BGR = (0, 255, 0)
WRIST_BGR = (255, 0, 255)
CENTRE_BGR = (0, 255, 255)
TIP_BGR = (0, 0, 255)
TEXT_BGR = (255, 255, 255)
UNSURE_BGR = (0, 170, 255)
LABEL_BGR = {"Nod": (255, 160, 0), "Talk": (0, 200, 255), "None": (200, 200, 200)}


def draw_overlay(image: np.ndarray, result: PerceptionResult, truth: str | None = None) -> np.ndarray:
    """A copy of the BGR ``image`` with the hand model, the label and p(Nod, Talk, None) drawn on it."""
    canvas = image.copy()
    unsure = result.state == STATE_UNSURE
    if result.contour is not None and len(result.contour) >= 2:
        if unsure:
            points = result.contour.reshape(-1, 2)
            step = max(2, len(points) // 60)
            for start in range(0, len(points) - step, 2 * step):
                cv2.polylines(canvas, [points[start : start + step + 1].reshape(-1, 1, 2)], False, UNSURE_BGR, 1, cv2.LINE_AA)
        else:
            cv2.polylines(canvas, [result.contour.reshape(-1, 1, 2)], True, CONTOUR_BGR, 1, cv2.LINE_AA)
    markers = {"w": (result.wrist, WRIST_BGR), "h": (result.hand_centre, CENTRE_BGR),
               "f1": (result.fingertip1, TIP_BGR), "f2": (result.fingertip2, TIP_BGR)}
    if result.wrist is not None and result.hand_centre is not None:
        cv2.line(canvas, _pt(result.wrist), _pt(result.hand_centre), CENTRE_BGR, 1, cv2.LINE_AA)
    for tip in (result.fingertip1, result.fingertip2):
        if tip is not None and result.hand_centre is not None:
            cv2.line(canvas, _pt(result.hand_centre), _pt(tip), TIP_BGR, 1, cv2.LINE_AA)
    for name, (point, colour) in markers.items():
        if point is None:
            continue
        cv2.circle(canvas, _pt(point), 4, colour, -1, cv2.LINE_AA)
        cv2.circle(canvas, _pt(point), 5, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(canvas, name, (_pt(point)[0] + 6, _pt(point)[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    colour, 1, cv2.LINE_AA)
    _draw_panel(canvas, result, truth)
    return canvas


def _draw_panel(canvas: np.ndarray, result: PerceptionResult, truth: str | None) -> None:
    """Label, state and probability bars in the top-left corner."""
    x0, y0, width = 8, 8, 190
    height = (92 if truth is None else 110) + (14 if result.reason else 0)
    region = canvas[y0 : y0 + height, x0 : x0 + width]
    region[:] = (region * 0.35).astype(np.uint8)
    if result.state == STATE_UNSURE:
        label, colour = "unsure", UNSURE_BGR
    else:
        label = result.label if result.label is not None else "-"
        colour = LABEL_BGR.get(label, TEXT_BGR)
    cv2.putText(canvas, label, (x0 + 6, y0 + 24), cv2.FONT_HERSHEY_SIMPLEX, 0.75, colour, 2, cv2.LINE_AA)
    if result.state == STATE_OK:
        state = f"ok, n={result.window_frames}"
    elif result.state == STATE_UNSURE:
        state = f"({result.guess})" if result.guess else ""
    else:
        state = result.state
    cv2.putText(canvas, state, (x0 + 106 if label == "unsure" else x0 + 80, y0 + 22), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                TEXT_BGR, 1, cv2.LINE_AA)
    for row, gesture in enumerate(GESTURES):
        y = y0 + 40 + 16 * row
        cv2.putText(canvas, gesture, (x0 + 6, y + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_BGR, 1, cv2.LINE_AA)
        bar = int(round(100 * float(result.probabilities[row])))
        cv2.rectangle(canvas, (x0 + 50, y), (x0 + 50 + bar, y + 10), LABEL_BGR[gesture], -1)
        cv2.rectangle(canvas, (x0 + 50, y), (x0 + 150, y + 10), TEXT_BGR, 1)
    line = y0 + 102
    if result.reason:
        cv2.putText(canvas, result.reason[:34], (x0 + 6, line), cv2.FONT_HERSHEY_SIMPLEX, 0.36, UNSURE_BGR, 1, cv2.LINE_AA)
        line += 14
    if truth is not None:
        cv2.putText(canvas, f"truth: {truth}", (x0 + 6, line), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_BGR, 1, cv2.LINE_AA)


def _pt(point: tuple[float, float]) -> tuple[int, int]:
    return (int(round(point[0])), int(round(point[1])))
