"""Shared by the node benchmarks: run fjr_controller and fjr_plant_sim once, return the sim's summary."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
from pathlib import Path
from typing import Any

from fjr_control.supervisor import find_executable


def run_controller_and_sim(
    config: Path,
    duration: float,
    env: dict[str, str],
    *,
    summary: str,
    timeout: float,
    node_args: tuple[str, ...] = (),
    sim_args: tuple[str, ...] = (),
    controller: tuple[str, ...] = (),
) -> Any:
    """Both nodes on ``config`` for ``duration`` s of simulated time; the JSON after ``summary`` in the sim's log.

    ``node_args``: more ROS arguments for both nodes (``-p executor:=single``), ``sim_args`` for the sim only;
    ``controller``: the command that stands in for fjr_controller (default: fjr_controller itself).
    """
    args = ["--ros-args", "--params-file", str(config), *node_args]
    process = subprocess.Popen(
        [*(controller or (str(find_executable("fjr_controller")),)), *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        out = subprocess.run(
            [str(find_executable("fjr_plant_sim")), *args, *sim_args, "-p", f"duration:={duration!r}"],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=True,
        )
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)  # its own session (start_new_session)
            process.wait()
    match = re.search(summary + r".*?; (\{.*\})", out.stdout + out.stderr)
    if not match:
        raise RuntimeError(f"no summary in the sim's output:\n{out.stdout}{out.stderr}")
    return json.loads(match.group(1))
