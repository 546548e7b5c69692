"""Which behaviour measured joints show: the robot behaviour the person (or simulated participant) sees.

The gestures are end-point strokes in the wall plane (robot/gesture_library.py): Nod is
mostly vertical, Talk mostly horizontal, None still. A quadratic in time fitted to the end
point's wall-plane path over the window averages out measurement noise; the stroke is the
fitted path's extent along its principal direction, and its angle from horizontal decides.
"""

from __future__ import annotations

import numpy as np

from robot.exceptions import RobotConfigError
from robot.gesture_library import NOD, NONE, TALK
from robot.model import RobotModel

MIN_STROKE_M = 0.004  # [m] smaller fitted end-point motion over the window reads as None
NOD_ANGLE_RAD = np.pi / 4  # strokes steeper than this read as Nod
RECOMMENDED_WINDOW_S = 2.0  # [s] at the default 0.2 Hz cycle rate


def end_point_path(q_history: np.ndarray, model: RobotModel) -> np.ndarray:
    """World end points (m, 3) [m] of a joint history (m, nq)."""
    return np.array([model.end_point(q) for q in q_history])


def recognise_behaviour(q_history: np.ndarray, dt: float, model: RobotModel) -> str:
    """"Nod", "Talk" or "None" for a measured joint history (m, nq) sampled every ``dt`` [s].

    Use a window of about RECOMMENDED_WINDOW_S; fewer than 3 samples read as None.
    """
    q_history = np.asarray(q_history, dtype=float)
    if q_history.ndim != 2 or q_history.shape[1] != model.nq:
        raise RobotConfigError(f"q_history has shape {q_history.shape}, expected (m, {model.nq})")
    if not np.isfinite(dt) or dt <= 0:
        raise RobotConfigError(f"dt must be a positive number of seconds, got {dt}")
    if len(q_history) < 3:
        return NONE
    path = end_point_path(q_history, model)[:, 1:]  # (m, 2) world (y, z): the wall plane
    times = np.arange(len(path)) * dt
    times = times - times.mean()
    design = np.column_stack([np.ones_like(times), times, times**2])
    coefficients, *_ = np.linalg.lstsq(design, path, rcond=None)
    fitted = design @ coefficients  # (m, 2) noise-free stroke
    centred = fitted - fitted.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    principal = axes[0]  # (2,) unit direction in (y, z)
    extent = np.ptp(centred @ principal)
    if extent < MIN_STROKE_M:
        return NONE
    angle = np.arctan2(abs(principal[1]), abs(principal[0]))
    return NOD if angle > NOD_ANGLE_RAD else TALK
