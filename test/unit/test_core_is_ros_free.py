"""The numerical core imports numpy and the standard library only."""

import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "fjr_control" / "core"
ALLOWED = {"numpy", "fjr_control", "__future__"} | set(sys.stdlib_module_names)


def test_core_sources_import_nothing_else():
    for source in CORE.glob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] in ALLOWED, f"{source.name} imports {name}"
                if name.startswith("fjr_control"):
                    assert name.startswith("fjr_control.core"), f"{source.name} imports {name}"


def test_importing_the_core_loads_no_ros():
    code = (
        "import sys, fjr_control.core; "
        "print(sorted(m for m in sys.modules if m.startswith(('rclpy', 'rosbags', 'yaml'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=CORE.parents[1])
    assert out.stdout.strip() == "[]"


SIM = CORE.parents[1] / "fjr_plant_sim"
CONTROLLER_MODULES = ("fjr_control.ros.controller_node", "fjr_control.core.controller", "fjr_control.core.law")


def imports_of(source):
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_the_rig_package_never_depends_on_the_controller():
    """fjr_plant_sim stands in for a rig: the plant model and the wire, never the controller."""
    for source in SIM.glob("*.py"):
        for name in imports_of(source):
            assert not name.startswith(CONTROLLER_MODULES), f"fjr_plant_sim/{source.name} imports {name}"
    for name in ("rig.py", "sequencing.py"):  # the rig's rules are ROS-free, like the core
        for imported in imports_of(SIM / name):
            assert imported.split(".")[0] in ALLOWED | {"fjr_plant_sim"}, f"{name} imports {imported}"


ROS_ROOTS = ("rclpy", "rcl_interfaces", "builtin_interfaces", "lifecycle_msgs")
ROS_SIDE = ("fjr_control/ros/", "fjr_plant_sim/node.py", "fjr_control/demo/runs.py")


def test_rclpy_is_imported_only_on_the_ros_side():
    """One place for the ROS side: the nodes, their runtime, parameters and wire adapters (and the demo's watcher)."""
    root = CORE.parents[1]
    for source in [*root.joinpath("fjr_control").rglob("*.py"), *SIM.glob("*.py")]:
        where = source.relative_to(root).as_posix()
        ros = [n for n in imports_of(source) if n.split(".")[0] in ROS_ROOTS or n.split(".")[0].endswith("_msgs")]
        if ros:
            assert where.startswith(ROS_SIDE), f"{where} imports {ros}"
