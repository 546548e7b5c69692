"""Pure Denavit-Hartenberg forward kinematics of the Barrett WAM (the reference for the URDF).

The table is the published one (standard / Spong convention, metres and radians; Barrett's
libbarrett configuration and the WAM User's Manual). The project's URDFs in
``robot/descriptions/`` are drawn from it by :mod:`robot.wam_description`; this module
recomputes the same frames with plain matrix products so a test can compare Pinocchio's
kinematics of the URDF against the table itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BASE_TO_JOINT1_Z = 0.346  # [m] base link to the joint-1 frame
WAM4_TOOL_LENGTH = 0.35  # [m] 4-DOF "blank outer link" of the WAM User's Manual (libbarrett: 0.36)
WAM7_TOOL_LENGTH = 0.0  # [m] the 7-DOF end point is the joint-7 frame (d7 already holds 0.06)


@dataclass(frozen=True)
class DHRow:
    """One row of a standard DH table: T = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""

    a: float  # [m]
    alpha: float  # [rad]
    d: float  # [m]


# Rows 1-4 are shared by both arms; 5-7 are the 7-DOF wrist (d7 = 0.06 from the manual).
WAM_ARM_ROWS: tuple[DHRow, ...] = (
    DHRow(0.0, -np.pi / 2, 0.0),
    DHRow(0.0, np.pi / 2, 0.0),
    DHRow(0.045, -np.pi / 2, 0.55),
    DHRow(-0.045, np.pi / 2, 0.0),
)
WAM_WRIST_ROWS: tuple[DHRow, ...] = (
    DHRow(0.0, -np.pi / 2, 0.30),
    DHRow(0.0, np.pi / 2, 0.0),
    DHRow(0.0, 0.0, 0.06),
)

WAM4_ROWS: tuple[DHRow, ...] = WAM_ARM_ROWS
WAM7_ROWS: tuple[DHRow, ...] = WAM_ARM_ROWS + WAM_WRIST_ROWS


def dh_transform(row: DHRow, theta: float) -> np.ndarray:
    """Homogeneous transform (4, 4) of one standard DH row at joint angle ``theta`` [rad]."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(row.alpha), np.sin(row.alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, row.a * ct],
            [st, ct * ca, -ct * sa, row.a * st],
            [0.0, sa, ca, row.d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_frames(
    rows: tuple[DHRow, ...], q: np.ndarray, tool_length: float, base_z: float = BASE_TO_JOINT1_Z
) -> list[np.ndarray]:
    """World transforms of DH frames 0..n and the tool frame: a list of n + 2 arrays (4, 4).

    Frame 0 sits ``base_z`` above the base link; the tool frame is frame n moved by
    ``tool_length`` along its z axis.
    """
    q = np.asarray(q, dtype=float)  # (n,) [rad]
    if q.shape != (len(rows),):
        raise ValueError(f"q has shape {q.shape}, expected ({len(rows)},)")
    transform = np.eye(4)
    transform[2, 3] = base_z
    frames = [transform.copy()]
    for row, theta in zip(rows, q):
        transform = transform @ dh_transform(row, float(theta))
        frames.append(transform.copy())
    tool = np.eye(4)
    tool[2, 3] = tool_length
    frames.append(transform @ tool)
    return frames


def wam4_end_point(q: np.ndarray) -> np.ndarray:
    """End point (3,) [m] of the 4-DOF WAM from the DH table (tool length 0.35 m)."""
    return dh_frames(WAM4_ROWS, q, WAM4_TOOL_LENGTH)[-1][:3, 3]


def wam7_end_point(q: np.ndarray) -> np.ndarray:
    """End point (3,) [m] of the 7-DOF WAM from the DH table (the joint-7 frame)."""
    return dh_frames(WAM7_ROWS, q, WAM7_TOOL_LENGTH)[-1][:3, 3]
