"""Shared by the node benchmarks: run fjr_controller and fjr_plant_sim once, return the sim's summary."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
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
    cpu: dict[str, float] | None = None,
) -> Any:
    """Both nodes on ``config`` for ``duration`` s of simulated time; the JSON after ``summary`` in the sim's log.

    ``node_args``: more ROS arguments for both nodes (``-p executor:=single``), ``sim_args`` for the sim only;
    ``controller``: the command that stands in for fjr_controller (default: fjr_controller itself).
    ``cpu``: given, the sim starts once the controller has started up (its CPU time stands still), and
    ``cpu["seconds"]`` is the controller process's CPU time (every thread) from then to the sim's end,
    and ``cpu["thread/<name>"]`` the same per thread name (Linux ``comm``: the Python main thread under
    the executable's name, Fast DDS's as ``dds.*``), summed over the threads of one name.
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
        before = started_up(process.pid) if cpu is not None else 0.0
        threads_before = thread_seconds(process.pid) if cpu is not None else {}
        out = subprocess.run(
            [str(find_executable("fjr_plant_sim")), *args, *sim_args, "-p", f"duration:={duration!r}"],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=True,
        )
        if cpu is not None:
            cpu["seconds"] = cpu_seconds(process.pid) - before
            for tid, (name, seconds) in thread_seconds(process.pid).items():
                key = f"thread/{name}"
                cpu[key] = cpu.get(key, 0.0) + seconds - threads_before.get(tid, (name, 0.0))[1]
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


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, every thread (Linux /proc; 1 / CLK_TCK resolution)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_seconds(pid: int) -> dict[int, tuple[str, float]]:
    """Per thread of a process: its name and user + system CPU time (Linux /proc/PID/task)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        out[int(task.name)] = (name, (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"))
    return out


def started_up(pid: int, *, quiet: float = 0.5, timeout: float = 60.0) -> float:
    """Wait until the process's CPU time has stood still for ``quiet`` s (its start-up is done); that time."""
    deadline = time.monotonic() + timeout
    last, since = cpu_seconds(pid), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.1)
        now = cpu_seconds(pid)
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet:
            return now
    raise RuntimeError(f"process {pid} still busy after {timeout:g} s")
