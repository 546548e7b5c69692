"""Draw the project's own Barrett WAM URDFs (4-DOF and 7-DOF) from the published DH table.

Why generated: the joint origins, inertial frames and primitive shapes all follow from the
DH table of :mod:`robot.dh`, the reference limits and the libbarrett inertial data; writing
them by hand invites convention slips. ``python -m robot.wam_description`` rewrites
``robot/descriptions/wam4.urdf`` and ``wam7.urdf``; a test checks the committed files match.

Conventions: URDF link i is DH frame i-1 turned by joint i (its z axis is joint i's axis);
DH frame i is link i's frame times Tz(d) Tx(a) Rx(alpha). Shapes are placed in the world at
the zero pose (arm straight up) and converted into each link's frame. The end piece is a
puppet head (skull, ear, upper and lower jaw with an open mouth between them) whose
profile faces +x at the zero pose, so that with joint 1 at +pi/2 it faces along the wall.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.dh import BASE_TO_JOINT1_Z, WAM4_ROWS, WAM4_TOOL_LENGTH, WAM7_ROWS, WAM7_TOOL_LENGTH, DHRow

DESCRIPTIONS = Path(__file__).resolve().parent / "descriptions"

# Mechanical stops [rad] (WAM User's Manual Table 6 = libbarrett autotension).
JOINT_LIMITS: tuple[tuple[float, float], ...] = (
    (-2.6, 2.6), (-2.0, 2.0), (-2.8, 2.8), (-0.9, 3.1), (-4.76, 1.24), (-1.6, 1.6), (-3.0, 3.0),
)
# URDF needs velocity and effort attributes; no official per-joint figure is published, so
# these are nominal (the software limits that gestures obey live in robot/safety.py).
URDF_VELOCITY = 1.0  # [rad/s]
URDF_EFFORT = (60.0, 60.0, 45.0, 30.0, 10.0, 10.0, 3.0)  # [N m] nominal, not from a data sheet

# libbarrett "inertial specifications Sept 2008": mass [kg], COM in DH frame i [m], Ixx Iyy Izz.
INERTIA_ARM = (
    (10.7677, (-0.00443, 0.12189, -0.00066), (0.13488033, 0.11328369, 0.09046330)),
    (3.8749, (-0.00237, 0.03106, 0.01542), (0.02140958, 0.01377875, 0.01558906)),
    (1.8023, (-0.03826, 0.20751, 0.00003), (0.05911077, 0.00324550, 0.05927043)),
)
INERTIA_LINK4_WAM4 = (1.0651, (0.01095, -0.00003, 0.14054), (0.01848577, 0.01891658, 0.00197517))
INERTIA_LINK4_WAM7 = (2.17266212, (0.00553408, 0.00006822, 0.11927695), (0.01067491, 0.01058659, 0.00282036))
INERTIA_WRIST = (
    (0.35655692, (0.00005483, 0.02886286, 0.00148493), (0.00037112, 0.00019434, 0.00038209)),
    (0.40915886, (-0.00005923, -0.01686123, 0.02419052), (0.00054889, 0.00023846, 0.00045133)),
    (0.07548270, (0.00014836, 0.00007252, -0.00335185), (0.00003911, 0.00003877, 0.00007614)),
)
BASE_MASS = 9.97  # [kg]
HEAD_MASS = 0.15  # [kg] our puppet head (light foam shell)

MATERIALS = {"wam_silver": (0.82, 0.83, 0.85), "wam_dark": (0.18, 0.18, 0.2), "puppet": (0.93, 0.62, 0.25)}


@dataclass(frozen=True)
class Shape:
    """A primitive placed in the world at the zero pose: kind box|cylinder|sphere."""

    kind: str
    size: tuple[float, ...]  # box (x, y, z); cylinder (radius, length); sphere (radius,) [m]
    position: tuple[float, float, float]  # [m]
    rotation: np.ndarray  # (3, 3) world orientation of the shape
    material: str


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


ALONG_Z = np.eye(3)
ALONG_Y = rot_x(np.pi / 2)  # a URDF cylinder's z axis turned onto world y
ALONG_X = rot_y(np.pi / 2)


def homogeneous(rotation: np.ndarray, position: Sequence[float] | np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = position
    return transform


def dh_fixed_part(row: DHRow) -> np.ndarray:
    """Tz(d) Tx(a) Rx(alpha): the part of a DH row that does not move with the joint."""
    return homogeneous(rot_x(row.alpha), (row.a, 0.0, row.d))


def rpy_of(rotation: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = np.arctan2(-rotation[2, 0], np.hypot(rotation[0, 0], rotation[1, 0]))
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return float(roll), float(pitch), float(yaw)


def origin_xml(transform: np.ndarray) -> str:
    xyz = " ".join(f"{v:.17g}" for v in transform[:3, 3] + 0.0)
    rpy = " ".join(f"{v:.17g}" for v in np.asarray(rpy_of(transform[:3, :3])) + 0.0)
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def head_shapes(tool_z: float) -> list[Shape]:
    """The puppet head around the tool point (0, 0, tool_z) at the zero pose.

    The forearm points up (+z); the head's crown is on -x and its jaws lean towards +x, so
    at the rest pose (arm bent towards +x, then turned by joint 1) the profile shows a
    skull with an ear, a long upper jaw and a lower jaw with an open mouth between them.
    """
    t = np.array([0.0, 0.0, tool_z])
    upper_tilt, lower_tilt = -0.25, 0.2  # [rad] jaw directions away from the forearm axis (towards +x)
    upper_axis = rot_y(upper_tilt) @ np.array([0.0, 0.0, 1.0])
    lower_axis = rot_y(lower_tilt) @ np.array([0.0, 0.0, 1.0])
    return [
        Shape("sphere", (0.095,), tuple(t + [-0.01, 0.0, 0.05]), ALONG_Z, "puppet"),
        Shape("box", (0.15, 0.03, 0.065), tuple(t + [-0.12, 0.0, -0.04]), rot_y(-0.95), "puppet"),
        Shape("box", (0.075, 0.09, 0.23), tuple(t + [-0.045, 0, 0.07] + 0.12 * upper_axis), rot_y(upper_tilt), "puppet"),
        Shape("box", (0.045, 0.08, 0.16), tuple(t + [0.05, 0, 0.06] + 0.08 * lower_axis), rot_y(lower_tilt), "puppet"),
    ]


def arm_shapes(n_dof: int) -> dict[int, list[Shape]]:
    """Primitive shapes per link index (0 = base, n_dof + 1 = tool/head) at the zero pose."""
    z0 = BASE_TO_JOINT1_Z
    elbow_z = z0 + 0.55
    shapes: dict[int, list[Shape]] = {
        0: [
            Shape("box", (0.30, 0.26, 0.20), (-0.03, 0.0, 0.10), ALONG_Z, "wam_dark"),
            Shape("cylinder", (0.10, 0.10), (0.0, 0.0, 0.25), ALONG_Z, "wam_silver"),
        ],
        1: [
            Shape("cylinder", (0.095, 0.26), (0.0, 0.0, z0), ALONG_Y, "wam_silver"),
            Shape("box", (0.15, 0.17, 0.06), (0.0, 0.0, z0 - 0.05), ALONG_Z, "wam_silver"),
        ],
        2: [
            Shape("sphere", (0.08,), (0.0, 0.0, z0), ALONG_Z, "wam_dark"),
            Shape("cylinder", (0.07, 0.10), (0.0, 0.0, z0 + 0.07), ALONG_Z, "wam_dark"),
        ],
        3: [
            Shape("cylinder", (0.06, 0.44), (0.02, 0.0, z0 + 0.34), ALONG_Z, "wam_silver"),
            Shape("cylinder", (0.065, 0.13), (0.045, 0.0, elbow_z), ALONG_Y, "wam_dark"),
        ],
    }
    if n_dof == 4:
        tool_z = elbow_z + WAM4_TOOL_LENGTH
        shapes[4] = [
            Shape("sphere", (0.06,), (0.0, 0.0, elbow_z), ALONG_Z, "wam_dark"),
            Shape("cylinder", (0.0445, 0.272), (0.0, 0.0, elbow_z + 0.03 + 0.136), ALONG_Z, "wam_silver"),
            Shape("cylinder", (0.05, 0.03), (0.0, 0.0, tool_z - 0.04), ALONG_Z, "wam_dark"),
        ]
    else:
        wrist_z = elbow_z + 0.30
        tool_z = wrist_z + 0.06
        shapes[4] = [
            Shape("sphere", (0.06,), (0.0, 0.0, elbow_z), ALONG_Z, "wam_dark"),
            Shape("cylinder", (0.0445, 0.22), (0.0, 0.0, elbow_z + 0.03 + 0.11), ALONG_Z, "wam_silver"),
        ]
        shapes[5] = [Shape("cylinder", (0.045, 0.09), (0.0, 0.0, wrist_z), ALONG_Y, "wam_dark")]
        shapes[6] = [Shape("sphere", (0.045,), (0.0, 0.0, wrist_z), ALONG_Z, "wam_silver")]
        shapes[7] = [Shape("cylinder", (0.04, 0.03), (0.0, 0.0, tool_z - 0.03), ALONG_Z, "wam_dark")]
    shapes[n_dof + 1] = head_shapes(tool_z)
    return shapes


def geometry_xml(shape: Shape) -> str:
    if shape.kind == "box":
        return '<box size="{:.6g} {:.6g} {:.6g}"/>'.format(*shape.size)
    if shape.kind == "cylinder":
        return '<cylinder radius="{:.6g}" length="{:.6g}"/>'.format(*shape.size)
    return '<sphere radius="{:.6g}"/>'.format(*shape.size)


def inertial_xml(mass: float, centre: np.ndarray, rotation: np.ndarray, diagonal: Sequence[float] | np.ndarray) -> str:
    ixx, iyy, izz = diagonal
    return (
        f"    <inertial>\n      {origin_xml(homogeneous(rotation, centre))}\n"
        f'      <mass value="{mass:.9g}"/>\n'
        f'      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>\n'
        "    </inertial>\n"
    )


def link_xml(name: str, link_in_world: np.ndarray, shapes: list[Shape], inertial: str) -> str:
    world_to_link = np.linalg.inv(link_in_world)
    parts = [f'  <link name="{name}">\n', inertial]
    for shape in shapes:
        placement = world_to_link @ homogeneous(shape.rotation, shape.position)
        for tag in ("visual", "collision"):
            material = f'\n      <material name="{shape.material}"/>' if tag == "visual" else ""
            parts.append(
                f"    <{tag}>\n      {origin_xml(placement)}\n"
                f"      <geometry>{geometry_xml(shape)}</geometry>{material}\n    </{tag}>\n"
            )
    parts.append("  </link>\n")
    return "".join(parts)


def wam_urdf(n_dof: int) -> str:
    """The URDF text of the 4-DOF (``n_dof=4``) or 7-DOF (``n_dof=7``) WAM."""
    if n_dof not in (4, 7):
        raise ValueError(f"n_dof must be 4 or 7, got {n_dof}")
    rows = WAM4_ROWS if n_dof == 4 else WAM7_ROWS
    tool_length = WAM4_TOOL_LENGTH if n_dof == 4 else WAM7_TOOL_LENGTH
    inertia = list(INERTIA_ARM) + [INERTIA_LINK4_WAM4 if n_dof == 4 else INERTIA_LINK4_WAM7]
    if n_dof == 7:
        inertia += list(INERTIA_WRIST)
    shapes = arm_shapes(n_dof)
    tool_note = "0.35 m blank outer link (WAM User's Manual)" if n_dof == 4 else "joint-7 frame (d7 = 0.06 m)"
    out = [
        '<?xml version="1.0"?>\n',
        f"<!-- shadowpsr's own {n_dof}-DOF Barrett WAM, drawn with primitives from the published DH table.\n"
        f"     Generated by `python -m robot.wam_description`; end point: {tool_note}. -->\n",
        f'<robot name="wam{n_dof}">\n',
    ]
    for name, rgb in MATERIALS.items():
        out.append(f'  <material name="{name}"><color rgba="{rgb[0]} {rgb[1]} {rgb[2]} 1"/></material>\n')
    base_inertial = inertial_xml(BASE_MASS, np.array([-0.03, 0.0, 0.12]), np.eye(3), (0.12, 0.12, 0.12))
    out.append(link_xml("wam_base", np.eye(4), shapes[0], base_inertial))
    link_in_world = homogeneous(np.eye(3), (0.0, 0.0, BASE_TO_JOINT1_Z))
    joint_origin = link_in_world.copy()
    parent = "wam_base"
    for index, row in enumerate(rows, start=1):
        name = f"wam_link{index}"
        lower, upper = JOINT_LIMITS[index - 1]
        out.append(
            f'  <joint name="wam_joint{index}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{name}"/>\n    {origin_xml(joint_origin)}\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{lower}" upper="{upper}" velocity="{URDF_VELOCITY}" effort="{URDF_EFFORT[index - 1]}"/>\n'
            "  </joint>\n"
        )
        fixed = dh_fixed_part(row)
        mass, centre, diagonal = inertia[index - 1]
        centre_in_link = (fixed @ np.append(centre, 1.0))[:3]
        out.append(link_xml(name, link_in_world, shapes[index], inertial_xml(mass, centre_in_link, fixed[:3, :3], diagonal)))
        link_in_world = link_in_world @ fixed
        joint_origin = fixed
        parent = name
    tool = homogeneous(np.eye(3), (0.0, 0.0, tool_length))
    head_inertial = inertial_xml(HEAD_MASS, np.array([0.0, 0.0, 0.06]), np.eye(3), (2e-4, 2e-4, 1e-4))
    out.append(
        '  <joint name="wam_tool_joint" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="wam_tool"/>\n    {origin_xml(joint_origin @ tool)}\n'
        "  </joint>\n"
    )
    out.append(link_xml("wam_tool", link_in_world @ tool, shapes[n_dof + 1], head_inertial))
    out.append("</robot>\n")
    return "".join(out)


def write_descriptions(folder: Path = DESCRIPTIONS) -> list[Path]:
    """Write wam4.urdf and wam7.urdf into ``folder`` (atomically); returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for n_dof in (4, 7):
        target = folder / f"wam{n_dof}.urdf"
        handle, temporary = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            stream.write(wam_urdf(n_dof))
        os.replace(temporary, target)
        written.append(target)
    return written


if __name__ == "__main__":  # pragma: no cover
    for path in write_descriptions():
        print(path)
