"""The robot model: our WAM URDFs against the published DH table, Jacobians, limits, loading errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.dh import WAM4_ROWS, WAM4_TOOL_LENGTH, WAM7_ROWS, WAM7_TOOL_LENGTH, dh_frames, dh_transform, DHRow
from robot.exceptions import RobotDescriptionError, RobotConfigError
from robot.ik import IKError, solve_ik
from robot.model import RobotModel
from robot.wam_description import DESCRIPTIONS, wam_urdf


@pytest.fixture(scope="module")
def wam4() -> RobotModel:
    return RobotModel.load("wam4")


@pytest.fixture(scope="module")
def wam7() -> RobotModel:
    return RobotModel.load("wam7")


def test_dh_transform_known_answer() -> None:
    # a = 1, alpha = 0, d = 0 at theta = pi/2: the frame moves 1 m along y and turns 90 degrees.
    transform = dh_transform(DHRow(1.0, 0.0, 0.0), np.pi / 2)
    np.testing.assert_allclose(transform[:3, 3], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(transform[:3, 0], [0.0, 1.0, 0.0], atol=1e-15)
    # the zero pose is straight up: 0.346 + 0.55 + 0.35 m
    np.testing.assert_allclose(dh_frames(WAM4_ROWS, np.zeros(4), WAM4_TOOL_LENGTH)[-1][:3, 3], [0, 0, 1.246], atol=1e-15)


@pytest.mark.parametrize("name, rows, tool", [("wam4", WAM4_ROWS, WAM4_TOOL_LENGTH), ("wam7", WAM7_ROWS, WAM7_TOOL_LENGTH)])
def test_forward_kinematics_matches_dh_table(name: str, rows, tool: float) -> None:
    model = RobotModel.load(name)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(100):
        q = rng.uniform(model.lower, model.upper)
        frames = dh_frames(rows, q, tool)
        poses = model.forward_kinematics(q)
        worst = max(worst, np.abs(poses[model.end_frame][:3, 3] - frames[-1][:3, 3]).max())
        np.testing.assert_allclose(poses[model.end_frame][:3, :3], frames[-1][:3, :3], atol=1e-9)
        # each joint sits at the origin of DH frame i-1 and turns about its z axis
        for index in range(1, len(rows) + 1):
            joint_frame = poses[f"wam_link{index}"]
            np.testing.assert_allclose(joint_frame[:3, 3], frames[index - 1][:3, 3], atol=1e-9)
            np.testing.assert_allclose(joint_frame[:3, 2], frames[index - 1][:3, 2], atol=1e-9)
    assert worst <= 1e-9


def test_committed_urdfs_are_the_generated_ones() -> None:
    for n_dof in (4, 7):
        assert (DESCRIPTIONS / f"wam{n_dof}.urdf").read_text() == wam_urdf(n_dof)


def finite_difference_jacobian(model: RobotModel, q: np.ndarray, step: float = 1e-6) -> np.ndarray:
    columns = []
    for j in range(model.nq):
        dq = np.zeros(model.nq)
        dq[j] = step
        plus, minus = model.end_pose(q + dq), model.end_pose(q - dq)
        linear = (plus[:3, 3] - minus[:3, 3]) / (2 * step)
        angular = pin.log3(plus[:3, :3] @ minus[:3, :3].T) / (2 * step)
        columns.append(np.concatenate([linear, angular]))
    return np.array(columns).T


@pytest.mark.parametrize("name", ["wam4", "wam7", "ur5"])
def test_jacobian_matches_finite_differences(name: str) -> None:
    model = RobotModel.load(name)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(np.maximum(model.lower, -3), np.minimum(model.upper, 3))
        np.testing.assert_allclose(model.jacobian(q), finite_difference_jacobian(model, q), atol=1e-7)


@pytest.mark.parametrize("name", ["wam7", "ur5"])
def test_ik_reaches_poses_the_arm_can_take(name: str) -> None:
    model = RobotModel.load(name)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q_goal = np.clip(model.rest + rng.normal(0.0, 0.2, model.nq), model.lower, model.upper)
        target = model.end_pose(q_goal)
        q = solve_ik(model, target, model.rest)
        np.testing.assert_allclose(model.end_pose(q), target, atol=1e-6)
    far = model.end_pose(model.rest)
    far[:3, 3] += [5.0, 0.0, 0.0]
    with pytest.raises(IKError, match="from the target"):
        solve_ik(model, far, model.rest, max_iterations=50)


def test_limits_and_rest_are_read_only(wam4: RobotModel) -> None:
    np.testing.assert_array_equal(wam4.lower, [-2.6, -2.0, -2.8, -0.9])
    np.testing.assert_array_equal(wam4.upper, [2.6, 2.0, 2.8, 3.1])
    for array in (wam4.lower, wam4.upper, wam4.velocity_limit, wam4.rest):
        with pytest.raises(ValueError):
            array[0] = 0.0


def test_wam7_limits(wam7: RobotModel) -> None:
    np.testing.assert_array_equal(wam7.lower, [-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
    np.testing.assert_array_equal(wam7.upper, [2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0])


def test_example_robot_data_arms_load() -> None:
    panda = RobotModel.load("panda")
    assert panda.nq == 7 and panda.end_frame == "panda_hand_tcp"  # fingers locked
    assert panda.visual_model.ngeoms > 7
    ur5 = RobotModel.load("ur5")
    assert ur5.nq == 6 and "tool0" in ur5.forward_kinematics(ur5.rest)


def test_a_urdf_path_loads(tmp_path) -> None:
    path = tmp_path / "copy.urdf"
    path.write_text(wam_urdf(4))
    model = RobotModel.load(str(path))
    assert model.name == "copy" and model.nq == 4


def test_bad_specs_raise_one_line_errors(tmp_path) -> None:
    with pytest.raises(RobotDescriptionError, match="unknown robot 'kuka'"):
        RobotModel.load("kuka")
    with pytest.raises(RobotDescriptionError, match="no such URDF file"):
        RobotModel.load(str(tmp_path / "missing.urdf"))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'/><joint")
    with pytest.raises(RobotDescriptionError) as caught:
        RobotModel.load(str(broken))
    assert "\n" not in str(caught.value)


def test_wrong_joint_vector_is_refused(wam4: RobotModel) -> None:
    with pytest.raises(RobotConfigError, match=r"expected \(4,\)"):
        wam4.end_point(np.zeros(3))
    with pytest.raises(RobotConfigError, match="NaN"):
        wam4.end_point(np.array([0, np.nan, 0, 0]))


def test_robot_package_imports_only_its_own_modules_and_its_stack() -> None:
    import ast
    import sys
    from pathlib import Path

    allowed = {"robot", "numpy", "scipy", "pinocchio", "cv2", "__future__"} | set(sys.stdlib_module_names)
    ros = {"rclpy", "rcl_interfaces", "builtin_interfaces", "sensor_msgs", "std_msgs", "trajectory_msgs"}  # the [ros] extra
    for path in (Path(__file__).resolve().parents[1] / "robot").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module] if isinstance(node, ast.ImportFrom) else []
            for name in names:
                ok = allowed | ros if path.name.startswith("ros2_") else allowed
                assert name.split(".")[0] in ok, f"{path.name} imports {name}"
