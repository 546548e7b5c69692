"""The arm in 3D for a session's Rerun recording: its geometry once, each link's pose per frame, its shadow.

The geometry is the robot model's own (:class:`robot.model.RobotModel`: the URDF as Pinocchio
loaded it, locked joints folded in), so the replay shows the arm that was driven. Each visual
object is logged once, static, below the entity of the link that carries it
(``entities.arm_link(link)/<object>``), placed in that link's frame; per camera frame only the
world pose of each moving link is logged, from the measured joint angles (forward kinematics,
robot.model), as columns at each flush of the recording. Links fixed to the world get their
pose once, static.

The shadow on the wall is what the person watched (paper Fig. 4: the puppet is the arm's
shadow): :func:`robot.shadow.render_shadow` draws it, and a static pinhole camera in front of
the wall, at the wall's distance and with a focal length that makes the image span the wall's
width, lays that image on the wall plane in the 3D view.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
import rerun as rr

from robot.model import RobotModel
from robot.shadow import DEFAULT_LIGHT, DEFAULT_WALL, Wall, render_shadow
from sessions import entities as E

if TYPE_CHECKING:
    import pinocchio

log = logging.getLogger(__name__)

SHADOW_SIZE = (320, 240)  # (width, height) [px] of the recorded shadow image
WALL_CAMERA_DISTANCE_M = 0.6  # [m] from the wall to the pinhole that lays the shadow image on it


@dataclass(frozen=True)
class _Part:
    """One visual object: the link that carries it, its pose in that link's frame, its shape."""

    link: str
    name: str
    in_link: np.ndarray  # (4, 4) pose in the link's frame
    shape: rr.AsComponents


def _rgba(colour: np.ndarray) -> list[int]:
    return [int(round(255 * float(min(max(c, 0.0), 1.0)))) for c in np.asarray(colour, dtype=float)[:4]]


def _shape(geometry_object: pinocchio.GeometryObject) -> rr.AsComponents | None:
    """The Rerun archetype of one Pinocchio visual object (primitive or mesh) in its own frame; None if unknown."""
    shape = geometry_object.geometry
    colour = [_rgba(geometry_object.meshColor)]
    kind = type(shape).__name__
    if kind == "Box":
        return rr.Boxes3D(half_sizes=[np.asarray(shape.halfSide, dtype=float)], colors=colour, fill_mode="solid")
    if kind == "Cylinder":
        return rr.Cylinders3D(lengths=[2 * float(shape.halfLength)], radii=[float(shape.radius)], colors=colour,
                              fill_mode="solid")
    if kind == "Capsule":  # Rerun's capsule runs from z = 0 to z = length; Pinocchio's is centred
        half = float(shape.halfLength)
        return rr.Capsules3D(lengths=[2 * half], radii=[float(shape.radius)], translations=[[0.0, 0.0, -half]],
                             colors=colour)
    if kind == "Sphere":
        radius = float(shape.radius)
        return rr.Ellipsoids3D(half_sizes=[[radius] * 3], colors=colour, fill_mode="solid")
    if hasattr(shape, "vertices") and hasattr(shape, "tri_indices"):
        scale = np.asarray(geometry_object.meshScale, dtype=float)
        vertices = np.asarray(shape.vertices(), dtype=np.float32) * scale  # (n_vertices, 3) [m]
        triangles = np.array([[t[0], t[1], t[2]] for t in (shape.tri_indices(i) for i in range(shape.num_tris))],
                             dtype=np.uint32)  # (n_triangles, 3)
        return rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles, albedo_factor=colour[0])
    return None


class ArmScene:
    """A robot model's static geometry and its per-frame link poses, as Rerun data."""

    def __init__(self, model: RobotModel, wall: Wall = DEFAULT_WALL,
                 light: tuple[float, float, float] = DEFAULT_LIGHT) -> None:
        self.model = model
        self.wall = wall
        self.light = light
        frames = model.model.frames
        links = set(model.link_names)
        parts: list[_Part] = []
        for geometry_object in model.visual_model.geometryObjects:
            frame = frames[geometry_object.parentFrame]
            shape = _shape(geometry_object)
            if frame.name not in links or shape is None:
                log.debug("visual object %s of %s is not shown in the replay", geometry_object.name, model.name)
                continue
            in_link = (frame.placement.inverse() * geometry_object.placement).homogeneous
            parts.append(_Part(frame.name, geometry_object.name, np.asarray(in_link, dtype=float), shape))
        self.parts = tuple(parts)
        carrying = [link for link in model.link_names if any(p.link == link for p in parts)]
        self.fixed_links = tuple(link for link in carrying if frames[model.model.getFrameId(link)].parentJoint == 0)
        self.moving_links = tuple(link for link in carrying if link not in self.fixed_links)

    # ---- static ---------------------------------------------------------------------------
    def log_static(self, stream: rr.RecordingStream) -> None:
        """The geometry, the fixed links' poses and the wall camera, once."""
        for part in self.parts:
            entity = f"{E.arm_link(part.link)}/{part.name}"
            stream.log(entity, _transform(part.in_link), static=True)
            stream.log(entity, part.shape, static=True)
        rest = self.model.forward_kinematics(np.asarray(self.model.rest, dtype=float))
        for link in self.fixed_links:
            stream.log(E.arm_link(link), _transform(rest[link]), static=True)
        stream.log(E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        position, rotation, focal_px = self.wall_camera()
        stream.log(E.WALL_CAMERA, rr.Transform3D(translation=position, mat3x3=rotation), static=True)
        stream.log(E.WALL_CAMERA, rr.TransformAxes3D(axis_length=0.0), static=True)  # no axes drawn at the pinhole
        stream.log(E.WALL_CAMERA, rr.Pinhole(focal_length=focal_px, width=SHADOW_SIZE[0], height=SHADOW_SIZE[1],
                                             image_plane_distance=WALL_CAMERA_DISTANCE_M, color=[0, 0, 0, 0],
                                             line_width=0.0), static=True)

    def wall_camera(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(position [m], rotation (3, 3) camera -> world, focal length [px]) of the pinhole facing the wall.

        Rerun's pinhole looks along its +z with +x right and +y down (RDF): right is the wall's
        right, down its -up, forward its -normal; at the wall's distance the image spans
        ``wall.width_m``, so focal = width_px * distance / width_m."""
        normal, right, up = self.wall.axes()
        position = np.asarray(self.wall.centre, dtype=float) + WALL_CAMERA_DISTANCE_M * normal
        rotation = np.column_stack([right, -up, -normal])
        return position, rotation, SHADOW_SIZE[0] * WALL_CAMERA_DISTANCE_M / self.wall.width_m

    # ---- per frame ------------------------------------------------------------------------
    def pose_columns(self, q_rows: np.ndarray) -> dict[str, rr.ComponentColumnList]:
        """World pose of every moving link at each row of ``q_rows`` (n, nq) [rad], as Transform3D columns."""
        n = len(q_rows)
        translations = {link: np.empty((n, 3)) for link in self.moving_links}
        rotations = {link: np.empty((n, 3, 3)) for link in self.moving_links}
        for i, q in enumerate(q_rows):
            poses = self.model.forward_kinematics(q)
            for link in self.moving_links:
                translations[link][i] = poses[link][:3, 3]
                rotations[link][i] = poses[link][:3, :3]
        return {E.arm_link(link): rr.Transform3D.columns(translation=translations[link], mat3x3=rotations[link])
                for link in self.moving_links}

    def shadow_jpeg(self, q: np.ndarray, quality: int = 80) -> bytes | None:
        """The arm's shadow on the wall at joints ``q`` [rad] as JPEG (None if it cannot be drawn)."""
        try:
            image = render_shadow(self.model, q, light=self.light, wall=self.wall, size=SHADOW_SIZE, bgr=True)
        except Exception:  # the shadow is not worth losing a recording over
            log.exception("the shadow could not be drawn")
            return None
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
        return jpeg.tobytes() if ok else None


def _transform(pose: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3])
