"""``colcon build`` of the package, as a ROS user on a Jazzy install runs it.

colcon comes from PyPI here (ros2cli does not), so this builds the sources
into a fresh workspace and checks the layout ``ros2 run`` resolves, then
runs an executable from the colcon install with the environment
``install/setup.sh`` would give it.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from harness.shared import computed_once

pytestmark = pytest.mark.slow  # a colcon build into a fresh workspace

ROOT = Path(__file__).resolve().parents[2]
COLCON = Path(sys.prefix) / "bin" / "colcon"


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    # One build for the session, also when the two tests run on two xdist workers.
    return computed_once("colcon_install", lambda: colcon_build(tmp_path_factory.mktemp("ws")), tmp_path_factory)


def colcon_build(workspace):
    """The checkout's files copied into ``workspace``/src, built there; the package's install prefix."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, files.decode().split("\0")):
        if (ROOT / name).is_file():
            target = workspace / "src" / "fjr_control" / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, target)
    out = subprocess.run(
        [str(COLCON), "build", "--base-paths", "src"],
        cwd=workspace,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return workspace / "install" / "fjr_control"


def test_colcon_lays_out_what_ros2_run_needs(colcon_install):
    marker = colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "fjr_control"
    assert marker.is_file()
    assert (colcon_install / "share" / "fjr_control" / "config" / "paper.yaml").is_file()
    for name in ("fjr_controller", "fjr_plant_sim", "fjr"):
        path = colcon_install / "lib" / "fjr_control" / name
        assert path.is_file() and os.access(path, os.X_OK), path


def test_an_executable_runs_from_the_colcon_install(colcon_install):
    site = next((colcon_install / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(colcon_install), PYTHONPATH=str(site))
    out = subprocess.run(
        [str(colcon_install / "lib" / "fjr_control" / "fjr"), "simulate",
         str(colcon_install / "share" / "fjr_control" / "config" / "paper.yaml"), "--duration", "0.05", "--json"],
        capture_output=True, text=True, timeout=120, env=env, cwd="/", check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["mode"] == "asmc"
    # The code that ran is the colcon-installed copy, not this checkout.
    probe = subprocess.run(
        [sys.executable, "-c", "import fjr_control; print(fjr_control.__file__)"],
        capture_output=True, text=True, env=env, cwd="/", check=True,
    )  # fmt: skip
    assert probe.stdout.strip().startswith(str(site))
