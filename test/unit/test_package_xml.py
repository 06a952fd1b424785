"""package.xml declares every package the code imports, so `rosdep install` brings all of them."""

import ast
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fjr_control", "fjr_plant_sim")
# Third-party Python modules -> their rosdep keys (ros/rosdistro rosdep/python.yaml).
PYTHON_ROSDEP_KEYS = {
    "matplotlib": "python3-matplotlib",
    "numpy": "python3-numpy",
    "optuna": "python3-optuna",  # fjr tune
    "distributed": "python3-distributed",  # fjr tune/sweep --scheduler
    "rosbags": "python3-rosbags-pip",  # no system package in rosdep; the key installs it with pip
    "mcap": "mcap-ros2-support",  # fjr export; no key of mcap itself: this pip package depends on it
    "yaml": "python3-yaml",
}
# ROS packages that do not follow the *_msgs / *_srvs / *_interfaces naming, for a machine
# whose ament index is not on this interpreter's prefix.
KNOWN_ROS_PACKAGES = {"ament_index_python", "rclpy", "rosidl_runtime_py", "launch", "launch_ros", "tf2_ros"}


def ament_index_dirs():
    prefixes = [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    return [Path(p) / "share" / "ament_index" / "resource_index" / "packages" for p in prefixes if p]


def is_ros_package(module):
    if module in KNOWN_ROS_PACKAGES or module.endswith(("_msgs", "_srvs", "_interfaces")):
        return True
    return any((index / module).is_file() for index in ament_index_dirs())


def imported_modules():
    """Top-level module name -> the source files importing it, for every module of the two packages."""
    found = {}
    for package in PACKAGES:
        for source in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(source.read_text(), filename=str(source))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    found.setdefault(name.split(".")[0], set()).add(str(source.relative_to(ROOT)))
    return found


def third_party(modules):
    ours = set(PACKAGES) | set(sys.stdlib_module_names) | {"__future__"}
    return {name: files for name, files in modules.items() if name not in ours}


def declared(kind="exec_depend"):
    root = ET.parse(ROOT / "package.xml").getroot()
    return {element.text.strip() for element in root.iter(kind) if element.text}


def test_the_scan_finds_the_imports_it_must_check():
    # A broken scan (wrong folder, no files) would make the tests below pass vacuously.
    modules = third_party(imported_modules())
    assert {"rclpy", "numpy", "sensor_msgs", "rosbags"} <= set(modules)
    assert is_ros_package("rclpy") and is_ros_package("sensor_msgs") and is_ros_package("builtin_interfaces")
    assert not is_ros_package("numpy") and not is_ros_package("yaml")


def test_every_imported_ros_package_is_an_exec_depend():
    deps = declared()
    missing = {
        name: sorted(files)
        for name, files in third_party(imported_modules()).items()
        if is_ros_package(name) and name not in deps
    }
    assert not missing, f"package.xml lacks <exec_depend> for ROS packages imported by: {missing}"


def test_every_imported_python_library_is_declared_by_its_rosdep_key():
    deps = declared()
    libraries = {name: files for name, files in third_party(imported_modules()).items() if not is_ros_package(name)}
    unknown = {name: sorted(files) for name, files in libraries.items() if name not in PYTHON_ROSDEP_KEYS}
    assert not unknown, f"imported modules without a rosdep key in this test's PYTHON_ROSDEP_KEYS: {unknown}"
    missing = {PYTHON_ROSDEP_KEYS[name]: sorted(files) for name, files in libraries.items()}
    missing = {key: files for key, files in missing.items() if key not in deps}
    assert not missing, f"package.xml lacks <exec_depend> for the rosdep keys of: {missing}"


@pytest.mark.parametrize("kind", ["exec_depend", "depend"])
def test_nothing_is_declared_that_the_code_does_not_import(kind):
    # A dependency kept after its last import goes would be installed for nothing on every rig.
    modules = third_party(imported_modules())
    needed = {name for name in modules if is_ros_package(name)} | {
        PYTHON_ROSDEP_KEYS[name] for name in modules if name in PYTHON_ROSDEP_KEYS
    }
    extra = declared(kind) - needed
    assert not extra, f"package.xml declares {kind} on what nothing imports: {sorted(extra)}"
