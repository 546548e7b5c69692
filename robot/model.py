"""A robot arm as Pinocchio sees it: kinematics, Jacobians, limits and the visual model.

``RobotModel.load`` knows the project's own WAM descriptions (``wam4``, ``wam7``), two arms
that example-robot-data ships (``panda``, ``ur5``) and any URDF path. Every array handed
out is read-only so that no caller can move a limit by accident.
"""

from __future__ import annotations

import importlib.metadata
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from robot.exceptions import RobotConfigError, RobotDescriptionError

DESCRIPTIONS = Path(__file__).resolve().parent / "descriptions"
EXAMPLE_ROBOTS_SUBDIR = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"


@dataclass(frozen=True)
class BuiltinRobot:
    """Where a named robot's URDF lives and how the project poses it."""

    urdf: str  # file name under descriptions/ (ours) or a path under example-robot-data/robots
    end_frame: str  # the frame whose origin is the end point (the puppet's head)
    rest: tuple[float, ...]  # [rad] rest pose: the arm reaches sideways, parallel to the wall
    ours: bool
    locked: tuple[tuple[str, float], ...] = ()  # joints held fixed (gripper fingers) [m or rad]


BUILTIN_ROBOTS: dict[str, BuiltinRobot] = {
    "wam4": BuiltinRobot("wam4.urdf", "wam_tool", (np.pi / 2, 0.35, 0.0, 1.5), True),
    "wam7": BuiltinRobot("wam7.urdf", "wam_tool", (np.pi / 2, 0.35, 0.0, 1.5, 0.0, 0.0, 0.0), True),
    "panda": BuiltinRobot(
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        (1.524, -0.351, 0.036, -1.685, 0.032, 2.605, -0.805),  # hand along +y, fingers in the wall plane
        False,
        (("panda_finger_joint1", 0.035), ("panda_finger_joint2", 0.035)),
    ),
    "ur5": BuiltinRobot("ur_description/urdf/ur5_robot.urdf", "tool0", (1.269, -1.629, 1.34, -2.852, -1.269, 0.0), False),
}


_SHARED: dict[str, RobotModel] = {}
_SHARED_LOCK = threading.Lock()


def example_robots_folder() -> Path:
    """The ``robots`` folder of the installed example-robot-data wheel (its URDFs and meshes)."""
    try:
        distribution = importlib.metadata.distribution("example-robot-data")
        # An installed wheel's distribution locates files as paths; typeshed says only SimplePath.
        candidate = Path(cast(Path, distribution.locate_file(EXAMPLE_ROBOTS_SUBDIR)))
        if candidate.is_dir():
            return candidate
    except importlib.metadata.PackageNotFoundError:
        pass
    for entry in sys.path:
        candidate = Path(entry) / EXAMPLE_ROBOTS_SUBDIR
        if candidate.is_dir():
            return candidate
    raise RobotDescriptionError("example-robot-data is not installed (pip install example-robot-data)")


def read_only(array: np.ndarray) -> np.ndarray:
    """A read-only float copy of ``array``."""
    out = np.array(array, dtype=float, copy=True)
    out.flags.writeable = False
    return out


class RobotModel:
    """Pinocchio model, geometry and limits of one arm, with FK and Jacobians by frame name."""

    def __init__(
        self,
        name: str,
        urdf_xml: str,
        package_dirs: list[str],
        end_frame: str | None = None,
        rest: np.ndarray | None = None,
        locked: tuple[tuple[str, float], ...] = (),
        source: str = "<xml>",
    ) -> None:
        try:
            model = pin.buildModelFromXML(urdf_xml)
            visual = pin.buildGeomFromUrdfString(model, urdf_xml, pin.GeometryType.VISUAL, package_dirs=package_dirs)
            collision = pin.buildGeomFromUrdfString(model, urdf_xml, pin.GeometryType.COLLISION, package_dirs=package_dirs)
        except (RuntimeError, ValueError) as error:
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise RobotDescriptionError(f"{source}: not a usable URDF ({first_line})") from None
        if model.nq == 0:
            raise RobotDescriptionError(f"{source}: the URDF has no movable joint")
        if locked:
            reference = pin.neutral(model)
            ids = []
            for joint_name, value in locked:
                joint_id = model.getJointId(joint_name)
                reference[model.joints[joint_id].idx_q] = value
                ids.append(joint_id)
            model, (visual, collision) = pin.buildReducedModel(model, [visual, collision], ids, reference)
        if model.nq != model.nv:
            raise RobotDescriptionError(f"{source}: continuous and multi-DOF joints are not supported (only revolute and prismatic)")
        self.name = name
        self.builtin = False  # True for the named robots, whose rest poses the project chose
        self.urdf_xml = urdf_xml
        self.model = model
        self.visual_model = visual
        self.collision_model = collision
        self._lock = threading.Lock()
        self._data = model.createData()
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.link_names: tuple[str, ...] = tuple(
            frame.name for frame in model.frames if frame.type == pin.FrameType.BODY
        )
        if end_frame is None:
            end_frame = self.link_names[-1]
        if not model.existFrame(end_frame):
            raise RobotDescriptionError(f"{source}: no frame named {end_frame!r}")
        self.end_frame = end_frame
        self._end_id = model.getFrameId(end_frame)
        self._link_ids = [model.getFrameId(link) for link in self.link_names]
        self.lower = read_only(model.lowerPositionLimit)  # (nq,) [rad]
        self.upper = read_only(model.upperPositionLimit)  # (nq,) [rad]
        self.velocity_limit = read_only(model.velocityLimit)  # (nq,) [rad/s] as the URDF states
        if rest is None:  # an arbitrary URDF: the middle of each joint's range (finite limits)
            middle = (self.lower + self.upper) / 2
            rest = np.where(np.isfinite(middle), middle, 0.0)
        rest = np.asarray(rest, dtype=float)
        if rest.shape != (model.nq,):
            raise RobotConfigError(f"{name}: rest pose has {rest.size} values, the model has {model.nq} joints")
        self.rest = read_only(rest)  # (nq,) [rad]

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def load(cls, spec: str, shared: bool = True) -> RobotModel:
        """Load ``"wam4"``, ``"wam7"``, ``"panda"``, ``"ur5"`` or a path to a ``.urdf`` file.

        Named robots are loaded once and shared (``shared=False`` builds a fresh object):
        a model is read-only apart from its lock-guarded Pinocchio data, and the meshes of
        the example-robot-data arms take a second to load.
        """
        if spec in BUILTIN_ROBOTS and shared:
            with _SHARED_LOCK:
                if spec not in _SHARED:
                    _SHARED[spec] = cls.load(spec, shared=False)
                return _SHARED[spec]
        if spec in BUILTIN_ROBOTS:
            builtin = BUILTIN_ROBOTS[spec]
            folder = DESCRIPTIONS if builtin.ours else example_robots_folder()
            path = folder / builtin.urdf
            package_dirs = [str(folder.parent.parent)]  # share/, so package://example-robot-data/... resolves
            model = cls(spec, path.read_text(), package_dirs, builtin.end_frame, np.array(builtin.rest), builtin.locked, str(path))
            model.builtin = True
            return model
        path = Path(spec)
        if path.suffix.lower() != ".urdf":
            names = ", ".join(BUILTIN_ROBOTS)
            raise RobotDescriptionError(f"unknown robot {spec!r}: expected one of {names} or a path to a .urdf file")
        if not path.is_file():
            raise RobotDescriptionError(f"{path}: no such URDF file")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise RobotDescriptionError(f"{path}: cannot be read ({error})") from None
        package_dirs = [str(folder) for folder in path.resolve().parents]  # package://NAME/... under any ancestor
        try:
            package_dirs.append(str(example_robots_folder().parent.parent))
        except RobotDescriptionError:
            pass
        return cls(path.stem, text, package_dirs, source=str(path))

    # ---- kinematics ----------------------------------------------------------------------
    @property
    def nq(self) -> int:
        """Number of joints (= configuration size)."""
        return int(self.model.nq)

    def check_configuration(self, q: np.ndarray) -> np.ndarray:
        """``q`` as a float array (nq,), or RobotConfigError naming the shape problem."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise RobotConfigError(f"{self.name}: joint vector has shape {q.shape}, expected ({self.nq},)")
        if not np.all(np.isfinite(q)):
            raise RobotConfigError(f"{self.name}: joint vector contains NaN or inf")
        return q

    def forward_kinematics(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World pose (4, 4) of every link and of the end frame, keyed by frame name."""
        q = self.check_configuration(q)
        with self._lock:
            pin.framesForwardKinematics(self.model, self._data, q)
            poses = {name: self._data.oMf[i].homogeneous.copy() for name, i in zip(self.link_names, self._link_ids)}
            poses[self.end_frame] = self._data.oMf[self._end_id].homogeneous.copy()
        return poses

    def link_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (n_links, 3) [m] of the link frames, in ``link_names`` order."""
        poses = self.forward_kinematics(q)
        return np.array([poses[name][:3, 3] for name in self.link_names])

    def end_pose(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the end frame."""
        q = self.check_configuration(q)
        with self._lock:
            pin.framesForwardKinematics(self.model, self._data, q)
            pose: npt.NDArray[np.float64] = self._data.oMf[self._end_id].homogeneous.copy()
            return pose

    def end_point(self, q: np.ndarray) -> np.ndarray:
        """World position (3,) [m] of the end point."""
        return self.end_pose(q)[:3, 3]

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Frame Jacobian (6, nq): rows (vx, vy, vz, wx, wy, wz) in world-aligned axes at the frame origin."""
        q = self.check_configuration(q)
        frame_id = self._end_id if frame is None else self._frame_id(frame)
        with self._lock:
            pin.computeJointJacobians(self.model, self._data, q)
            pin.framesForwardKinematics(self.model, self._data, q)
            jacobian: npt.NDArray[np.float64] = pin.getFrameJacobian(
                self.model, self._data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()
            return jacobian

    def _frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            raise RobotConfigError(f"{self.name}: no frame named {frame!r}")
        frame_id: int = self.model.getFrameId(frame)
        return frame_id

    def __repr__(self) -> str:
        return f"RobotModel({self.name!r}, nq={self.nq}, end_frame={self.end_frame!r})"
