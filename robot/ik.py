"""Damped-least-squares inverse kinematics of the end frame (used to give other arms the WAM's gestures)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robot.exceptions import RobotError
from robot.model import RobotModel


class IKError(RobotError):
    """Inverse kinematics did not reach the target (out of reach or against a joint limit)."""


def pose_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-aligned 6-vector (dx, dy, dz, rx, ry, rz) from ``current`` to ``target`` (both (4, 4))."""
    position = target[:3, 3] - current[:3, 3]
    rotation = pin.log3(target[:3, :3] @ current[:3, :3].T)
    return np.concatenate([position, rotation])


def solve_ik(
    model: RobotModel,
    target: np.ndarray,
    q_start: np.ndarray,
    position_only: bool = False,
    damping: float = 1e-3,
    posture_gain: float = 0.05,
    tolerance: float = 1e-7,
    max_iterations: int = 300,
) -> np.ndarray:
    """Joint vector (nq,) that puts the end frame at ``target`` (4, 4), starting from ``q_start``.

    Damped least squares, dq = J^T (J J^T + damping^2 I)^-1 e, plus a small pull towards
    the model's rest pose in the Jacobian's null space so that redundant arms keep their
    posture. Joint limits are respected by clipping each iterate. Raises IKError when the
    error stays above ``tolerance`` [m, rad].
    """
    target = np.asarray(target, dtype=float)
    q = model.check_configuration(q_start).copy()
    rows = slice(0, 3) if position_only else slice(0, 6)
    error = np.full(6, np.inf)
    for _ in range(max_iterations):
        error = pose_error(model.end_pose(q), target)[rows]
        if np.linalg.norm(error) < tolerance:
            return q
        jacobian = model.jacobian(q)[rows]  # (m, nq)
        gram = jacobian @ jacobian.T + damping**2 * np.eye(jacobian.shape[0])
        step = jacobian.T @ np.linalg.solve(gram, error)
        null_projector = np.eye(model.nq) - np.linalg.pinv(jacobian) @ jacobian
        step += null_projector @ (posture_gain * (model.rest - q))
        q = np.clip(q + step, model.lower, model.upper)
    raise IKError(f"{model.name}: inverse kinematics stopped {np.linalg.norm(error):.2e} from the target")
