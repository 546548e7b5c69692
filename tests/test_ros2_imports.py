"""The ROS 2 extra stays optional: nothing of ROS is imported unless asked, and without it all else works.

These run whether or not the extra is installed: its absence is simulated by an import
hook in a fresh interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("app", "psr", "robot", "perception", "sessions")
# Top-level modules of ROS 2's Python side (rclpy, the middleware glue, generated messages).
ROS_ROOTS = ("rclpy", "rcl_interfaces", "rpyutils", "rosidl_runtime_py", "rosidl_parser", "rosidl_pycommon",
             "builtin_interfaces", "std_msgs", "sensor_msgs", "trajectory_msgs", "geometry_msgs",
             "unique_identifier_msgs", "action_msgs", "ament_index_python", "type_description_interfaces",
             "service_msgs", "rosgraph_msgs")

IMPORT_EVERYTHING = r"""
import importlib, json, pkgutil, sys
block = sys.argv[1] == "block"
ros_roots = set(json.loads(sys.argv[2]))
if block:
    class NoRos:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ros_roots:
                raise ModuleNotFoundError(f"No module named {name!r} (the [ros] extra is absent)")
            return None
    sys.meta_path.insert(0, NoRos())
imported = []
for package in ("app", "psr", "robot", "perception", "sessions"):
    module = importlib.import_module(package)
    imported.append(package)
    for info in pkgutil.walk_packages(module.__path__, package + "."):
        if info.name.endswith("__main__"):
            continue
        importlib.import_module(info.name)
        imported.append(info.name)
from app.cli import build_parser
build_parser()
ros = sorted(name for name in sys.modules if name.split(".")[0] in ros_roots)
errors = {}
if block:
    from perception.sources import open_source
    from robot.model import RobotModel
    from robot.ros2_driver import Ros2TrajectoryDriver
    from app.cli import main
    try:
        open_source("ros2:/camera/image_raw")
    except Exception as error:
        errors["camera"] = f"{type(error).__name__}: {error}"
    try:
        Ros2TrajectoryDriver(RobotModel.load("wam4")).connect()
    except Exception as error:
        errors["driver"] = f"{type(error).__name__}: {error}"
    errors["check_exit"] = main(["robot", "check", "--driver", "ros2"])
print(json.dumps({"imported": imported, "ros": ros, "errors": errors}))
"""


def run_everything(mode: str) -> dict:
    result = subprocess.run([sys.executable, "-c", IMPORT_EVERYTHING, mode, json.dumps(ROS_ROOTS)], cwd=ROOT,
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1]) | {"stderr": result.stderr}


def test_importing_every_module_imports_nothing_of_ros() -> None:
    report = run_everything("plain")
    assert "robot.ros2_driver" in report["imported"] and "perception.ros2_source" in report["imported"]
    assert "sessions.ros2_publisher" in report["imported"] and "robot.ros2_check" in report["imported"]
    assert report["ros"] == []


def test_without_the_extra_everything_imports_and_ros_features_say_how_to_install_it() -> None:
    report = run_everything("block")
    assert report["ros"] == []
    assert len(report["imported"]) > 60
    hint = "pip install -e '.[ros]'"
    assert report["errors"]["camera"].startswith("SourceError: ros2:/camera/image_raw: ROS 2 is not available")
    assert hint in report["errors"]["camera"]
    assert report["errors"]["driver"].startswith("Ros2UnavailableError") and hint in report["errors"]["driver"]
    assert report["errors"]["check_exit"] == 2
    assert hint in report["stderr"] and report["stderr"].count("\n") == 1


def test_the_extra_is_declared_and_the_base_install_needs_none_of_it() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert not [d for d in project["dependencies"] if d.lower().startswith("ros-")]
    extra = {d.split(">")[0].split("=")[0] for d in project["optional-dependencies"]["ros"]}
    assert extra == {"ros-rclpy", "ros-rmw-fastrtps-cpp", "ros-trajectory-msgs", "ros-sensor-msgs", "ros-std-msgs"}


def test_the_two_copies_of_the_loopback_profile_are_identical() -> None:
    """perception and robot do not import each other, so each holds the profile; they must not drift."""
    import os

    from perception import ros2_source
    from robot import ros2_runtime

    assert ros2_source.LOOPBACK_PROFILE_XML == ros2_runtime.LOOPBACK_PROFILE_XML
    saved = dict(os.environ)
    try:
        os.environ.pop("RMW_IMPLEMENTATION", None)
        assert ros2_source.confine_to_localhost() == ros2_runtime.confine_to_localhost()
        assert Path(os.environ["FASTDDS_DEFAULT_PROFILES_FILE"]).read_text() == ros2_runtime.LOOPBACK_PROFILE_XML
        os.environ["RMW_IMPLEMENTATION"] = "rmw_cyclonedds_cpp"
        for module, error in ((ros2_source, "SourceError"), (ros2_runtime, "RobotConfigError")):
            try:
                module.confine_to_localhost()
            except Exception as raised:
                assert type(raised).__name__ == error and "rmw_cyclonedds_cpp" in str(raised)
            else:
                raise AssertionError("another middleware must not be taken as confined")
    finally:
        os.environ.clear()
        os.environ.update(saved)
