"""Launch-free ROS test support: a private ROS_DOMAIN_ID per test, node
processes started the way ``ros2 run`` starts them, and waiting on
conditions (never on sleeps).

Domain ids come from lock files, so tests in parallel processes (pytest -n,
two checkouts on one machine) never share a domain.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from fjr_control.supervisor import ManagedProcess, find_executable

PREFIX = Path(os.environ.get("FJR_INSTALL_PREFIX", sys.prefix))
LOCK_DIR = Path(os.environ.get("FJR_DOMAIN_LOCK_DIR", "/tmp/fjr_control_domains"))
# Ids 1..100 on localhost keep every participant's ports below 32768.
DOMAIN_IDS = range(1, 101)
# The environment of a node a test kills: its peers drop it 2 s after its last announcement, not 20 s
# (a sim waits for every reader's acknowledgement of its last states, a killed one's too).
SHORT_LEASE = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(Path(__file__).with_name("short_lease.xml"))}


@contextlib.contextmanager
def private_domain() -> Iterator[int]:
    """Hold a ROS domain id no other test on this machine holds."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_IDS)
    for offset in range(len(DOMAIN_IDS)):
        domain = DOMAIN_IDS[(start + offset) % len(DOMAIN_IDS)]
        handle = open(LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError("no free ROS domain id")


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        RCUTILS_LOGGING_BUFFERED_STREAM="0",
    )
    env.update(extra)
    return env


def wait_for(condition: Callable[[], Any], *, timeout: float, what: str, poll: float = 0.01) -> Any:
    """Return the first truthy value of ``condition()``; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)  # polling interval of a condition, not synchronisation


def executable_path(executable: str) -> Path:
    """Where ``ros2 run fjr_control <executable>`` finds it in the install under test."""
    return find_executable(executable, prefix=PREFIX)


NodeProcess = ManagedProcess


def logged_summary(output: str) -> dict[str, Any]:
    """The last JSON summary a node logged (``...; {json}``: the sim's counts at the end of its run)."""
    for line in reversed(output.splitlines()):
        _, sep, tail = line.partition("; {")
        if sep:
            try:
                summary: dict[str, Any] = json.loads("{" + tail)
            except json.JSONDecodeError:
                continue
            return summary
    raise AssertionError(f"no JSON summary in the log: {output[-2000:]}")


class Launcher:
    """Starts node processes in one private domain and always cleans them up."""

    def __init__(self, domain: int, log_dir: Path) -> None:
        self.domain = domain
        self.log_dir = log_dir
        self.processes: list[NodeProcess] = []

    def env(self, **extra: str) -> dict[str, str]:
        return ros_env(self.domain, **extra)

    def start(self, executable: str, *args: str, **env: str) -> NodeProcess:
        """Run <prefix>/lib/fjr_control/<executable> with ``args`` (e.g. ``--ros-args -p x:=1``)."""
        return self.start_command(executable, [str(executable_path(executable)), *args], **env)

    def start_command(self, name: str, command: list[str], **env: str) -> NodeProcess:
        process = NodeProcess(name, command, env=self.env(**env), log_dir=self.log_dir)
        self.processes.append(process)
        return process

    def stop_all(self) -> None:
        for process in reversed(self.processes):
            process.stop()

    def logs(self) -> str:
        return "\n".join(f"--- {p.executable} (rc={p.process.poll()})\n{p.output[-4000:]}" for p in self.processes)
