"""What ``ros2 run fjr_control <exe>`` resolves, checked on the installed prefix.

ros2cli is not installable here, so this does what ros2run does: find the
package prefix through the ament index on AMENT_PREFIX_PATH, then run
<prefix>/lib/fjr_control/<exe>.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PREFIX = Path(os.environ.get("FJR_INSTALL_PREFIX", sys.prefix))
EXECUTABLES = ("fjr_controller", "fjr_plant_sim", "fjr_recorder", "fjr")


def test_ament_index_marks_the_package():
    marker = PREFIX / "share" / "ament_index" / "resource_index" / "packages" / "fjr_control"
    assert marker.is_file(), f"no ament index marker at {marker}: run make setup"
    assert (PREFIX / "share" / "fjr_control" / "package.xml").is_file()
    assert (PREFIX / "share" / "fjr_control" / "config" / "paper.yaml").is_file()


def test_ament_index_resolves_the_prefix_like_ros2_run():
    from ament_index_python.packages import get_package_prefix

    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([str(PREFIX), os.environ.get("AMENT_PREFIX_PATH", "")])
    assert Path(get_package_prefix("fjr_control")).resolve() == PREFIX.resolve()


@pytest.mark.parametrize("name", EXECUTABLES)
def test_each_executable_is_in_lib_fjr_control(name):
    path = PREFIX / "lib" / "fjr_control" / name
    assert path.is_file() and os.access(path, os.X_OK), path


@pytest.mark.slow  # a new interpreter running a simulation, as ros2 run starts it
def test_an_executable_runs_from_lib_fjr_control():
    config = PREFIX / "share" / "fjr_control" / "config" / "paper.yaml"
    out = subprocess.run(
        [str(PREFIX / "lib" / "fjr_control" / "fjr"), "simulate", str(config), "--duration", "0.05", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
        cwd="/",
    )
    result = json.loads(out.stdout)
    assert result["mode"] == "asmc" and result["rms_error"] >= 0.0


def test_the_supervisor_finds_executables_where_ros2_run_does():
    from fjr_control.core.errors import FjrError
    from fjr_control.supervisor import find_executable

    assert find_executable("fjr").resolve() == (PREFIX / "lib" / "fjr_control" / "fjr").resolve()
    with pytest.raises(FjrError, match="executable not_installed of fjr_control not found"):
        find_executable("not_installed")


@pytest.mark.parametrize("name", ["fjr_controller", "fjr_plant_sim"])
def test_a_node_comes_up_from_lib_fjr_control(name, launcher, ros_context):
    """What ``ros2 run fjr_control <name>`` starts: the node joins the graph and answers its parameter service."""
    from harness.probe import Probe

    ament = os.pathsep.join(p for p in (str(PREFIX), os.environ.get("AMENT_PREFIX_PATH", "")) if p)
    node = launcher.start(
        name,
        "--ros-args",
        "-p",
        "lockstep_timeout:=60.0" if name == "fjr_plant_sim" else "eta:=1999.0",
        AMENT_PREFIX_PATH=ament,
    )
    probe = Probe(ros_context)
    try:
        probe.spin_until(lambda: name in probe.node.get_node_names(), timeout=30.0, what=f"node {name}")
        expected = [60.0] if name == "fjr_plant_sim" else [1999.0]
        key = "lockstep_timeout" if name == "fjr_plant_sim" else "eta"
        assert probe.get_parameters(name, key) == expected
    finally:
        probe.close()
    assert node.stop() == 0, node.output
