"""The robot's shadow on the wall: what the person sees of the puppet.

Each visual primitive (or mesh) of the arm is represented by points on its surface; a point
light projects them onto the wall plane and the convex hull of each part's projection is
filled. The union of the parts is the silhouette. Points are prepared once per model, so a
frame costs a forward-kinematics pass and a few dozen small polygon fills (a few ms).
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt
import pinocchio as pin
from scipy.spatial import ConvexHull

from robot.exceptions import RobotConfigError
from robot.model import RobotModel

WALL_GREY = 236  # lit wall
SHADOW_GREY = 28  # umbra


@dataclass(frozen=True)
class Wall:
    """The wall plane and the rectangle of it that the image shows.

    The viewer stands on the side the normal points to, looking at the wall; the image's
    right is (-normal) x up. ``centre`` is the middle of the image on the wall.
    """

    centre: tuple[float, float, float] = (-0.7, 0.45, 0.62)  # [m]
    normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width_m: float = 1.7  # [m] width of the wall shown across the image

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit (normal, right, up) vectors of the wall."""
        normal = np.asarray(self.normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        up = np.asarray(self.up, dtype=float)
        up = up - normal * (up @ normal)
        up = up / np.linalg.norm(up)
        return normal, np.cross(-normal, up), up


def wall_placement(wall: Wall, size: tuple[int, int]) -> tuple[tuple[float, float, float, float], tuple[float, float, float], float, float]:
    """Where a 3D view puts the shadow image on the wall: (quaternion w, x, y, z; centre [m]; width, height [m]).

    The quaternion turns a plane whose local x runs along the image's columns and whose local
    +y runs down its rows (as viser lays out images) onto the wall, facing the viewer.
    """
    _, right, up = wall.axes()
    down = -up
    rotation = np.column_stack([right, down, np.cross(right, down)])
    quaternion = pin.Quaternion(rotation)
    height = wall.width_m * size[1] / size[0]
    centre_x, centre_y, centre_z = (float(v) for v in wall.centre)
    return (quaternion.w, quaternion.x, quaternion.y, quaternion.z), (centre_x, centre_y, centre_z), wall.width_m, height


DEFAULT_LIGHT: tuple[float, float, float] = (2.6, 0.35, 1.05)  # [m] behind the person, across the table
DEFAULT_WALL = Wall()


def geometry_points(geometry_object: pin.GeometryObject) -> np.ndarray:
    """Points (k, 3) on the surface of one visual object, in its own frame [m]."""
    shape = geometry_object.geometry
    kind = type(shape).__name__
    ring = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    if kind == "Box":
        half: npt.NDArray[np.float64] = np.asarray(shape.halfSide)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return corners * half
    if kind in ("Cylinder", "Capsule"):
        radius, half_length = float(shape.radius), float(shape.halfLength)
        circle = np.stack([radius * np.cos(ring), radius * np.sin(ring)], axis=1)
        ends = [np.column_stack([circle, np.full(len(ring), z)]) for z in (-half_length, half_length)]
        points = np.vstack(ends)
        if kind == "Capsule":
            points = np.vstack([points, [[0, 0, half_length + radius], [0, 0, -half_length - radius]]])
        return points
    if kind == "Sphere":
        return fibonacci_sphere(48) * float(shape.radius)
    if hasattr(shape, "vertices"):
        vertices: npt.NDArray[np.float64] = np.asarray(shape.vertices(), dtype=float) * np.asarray(geometry_object.meshScale)
        if len(vertices) > 8:
            vertices = vertices[ConvexHull(vertices).vertices]
        if len(vertices) > 80:
            vertices = vertices[np.linspace(0, len(vertices) - 1, 80).astype(int)]
        return vertices
    return np.zeros((1, 3))


def fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` nearly uniform unit vectors (count, 3)."""
    index = np.arange(count) + 0.5
    polar = np.arccos(1 - 2 * index / count)
    azimuth = np.pi * (1 + 5**0.5) * index
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])


@dataclass
class ShadowCaster:
    """Per-model surface points and a geometry data buffer, reused frame after frame."""

    model: RobotModel
    points: list[np.ndarray] = field(default_factory=list)  # per visual object (k_i, 3)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.points = [geometry_points(g) for g in self.model.visual_model.geometryObjects]
        self.data = self.model.model.createData()
        self.geometry_data = pin.GeometryData(self.model.visual_model)

    def world_points(self, q: np.ndarray) -> list[np.ndarray]:
        """The surface points of every visual object in the world at configuration ``q``."""
        q = self.model.check_configuration(q)
        with self.lock:
            pin.forwardKinematics(self.model.model, self.data, q)
            pin.updateGeometryPlacements(self.model.model, self.data, self.model.visual_model, self.geometry_data)
            placements = [(p.rotation.copy(), p.translation.copy()) for p in self.geometry_data.oMg]
        return [pts @ rotation.T + translation for pts, (rotation, translation) in zip(self.points, placements)]


_CASTERS: weakref.WeakKeyDictionary[RobotModel, ShadowCaster] = weakref.WeakKeyDictionary()
_CASTERS_LOCK = threading.Lock()


def caster_for(model: RobotModel) -> ShadowCaster:
    """The cached :class:`ShadowCaster` of ``model``."""
    with _CASTERS_LOCK:
        caster = _CASTERS.get(model)
        if caster is None:
            caster = ShadowCaster(model)
            _CASTERS[model] = caster
        return caster


def project_to_wall(points: np.ndarray, light: np.ndarray, wall: Wall) -> np.ndarray:
    """Wall coordinates (k, 2) [m] (right, up from the wall centre) of the shadows of ``points``.

    Points that are not between the light and the wall cast no shadow and come back as NaN.
    """
    normal, right, up = wall.axes()
    centre = np.asarray(wall.centre, dtype=float)
    rays = points - light  # (k, 3)
    along = rays @ normal  # (k,)
    light_height = (light - centre) @ normal  # distance of the light from the wall [m]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = -light_height / along  # hit = light + scale * ray
    hits = light + scale[:, None] * rays
    valid = (along < 0) & (scale >= 1.0) & np.isfinite(scale)
    offsets = hits - centre
    uv = np.column_stack([offsets @ right, offsets @ up])
    uv[~valid] = np.nan
    return uv


def render_shadow(
    model: RobotModel,
    q: np.ndarray,
    light: tuple[float, float, float] | np.ndarray = DEFAULT_LIGHT,
    wall: Wall = DEFAULT_WALL,
    size: tuple[int, int] = (320, 240),
    bgr: bool = False,
) -> np.ndarray:
    """The arm's shadow as an image: (H, W) uint8 grey, or (H, W, 3) BGR uint8 when ``bgr``.

    ``size`` is (width, height) in pixels; the image spans ``wall.width_m`` metres of the wall.
    """
    width, height = int(size[0]), int(size[1])
    if width < 8 or height < 8:
        raise RobotConfigError(f"shadow image size {size} is too small (at least 8 x 8 pixels)")
    light = np.asarray(light, dtype=float)
    if light.shape != (3,):
        raise RobotConfigError(f"light must be a point (x, y, z), got shape {light.shape}")
    normal = wall.axes()[0]
    if (light - np.asarray(wall.centre, dtype=float)) @ normal <= 0:
        raise RobotConfigError("the light must be on the viewer's side of the wall (along the wall normal)")
    pixels_per_metre = width / wall.width_m
    shift = 4  # sub-pixel bits for cv2's fills
    parts = caster_for(model).world_points(q)
    uv = project_to_wall(np.vstack(parts), light, wall)  # (total, 2) [m]
    pixels = np.empty_like(uv)
    pixels[:, 0] = (uv[:, 0] + wall.width_m / 2) * pixels_per_metre
    pixels[:, 1] = height / 2 - uv[:, 1] * pixels_per_metre
    valid = np.all(np.isfinite(pixels), axis=1)
    pixels = np.clip(np.nan_to_num(pixels) * (1 << shift), -1e6, 1e6).astype(np.int32)
    image = np.full((height, width), WALL_GREY, dtype=np.uint8)
    start = 0
    for part in parts:
        stop = start + len(part)
        keep = pixels[start:stop][valid[start:stop]]
        start = stop
        if len(keep) >= 3:
            cv2.fillConvexPoly(image, cv2.convexHull(keep), SHADOW_GREY, lineType=cv2.LINE_AA, shift=shift)
    if bgr:
        tint = np.array([0.93, 0.98, 1.0])  # a warm lamp-lit wall
        tinted: npt.NDArray[np.uint8] = (image[:, :, None] * tint).astype(np.uint8)
        return tinted
    return image
