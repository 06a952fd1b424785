"""Start the package's executables as ``ros2 run`` would, and always reap them.

Used by ``fjr demo``, the test harness and the benchmarks. An executable is
looked up as ros2run does, <prefix>/lib/fjr_control/<name> with the prefix
from the ament index (AMENT_PREFIX_PATH), falling back to this interpreter's
prefix (a virtual environment that is not on AMENT_PREFIX_PATH).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

from ament_index_python.packages import get_package_prefix

from fjr_control.core.errors import FjrError

PACKAGE = "fjr_control"


def find_executable(name: str, *, prefix: Path | None = None) -> Path:
    """Path of ``ros2 run fjr_control <name>``; FjrError if it is not installed.

    With ``prefix`` only that install prefix is searched (a test of one given install).
    """
    candidates = []
    if prefix is not None:
        candidates.append(prefix)
    else:
        # Not indexed, or AMENT_PREFIX_PATH unset: fall back to this interpreter's prefix.
        with contextlib.suppress(LookupError, OSError, ValueError):
            candidates.append(Path(get_package_prefix(PACKAGE)))
        candidates.append(Path(sys.prefix))
    candidates = list(dict.fromkeys(candidates))
    for candidate in candidates:
        path = candidate / "lib" / PACKAGE / name
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise FjrError(f"executable {name} of {PACKAGE} not found under {', '.join(map(str, candidates))}")


class ManagedProcess:
    """A process in its own group with its output in a log file; ``stop()`` always reaps it."""

    def __init__(self, name: str, command: list[str], *, env: dict[str, str], log_dir: Path) -> None:
        self.executable = name
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f"{name}-{time.monotonic_ns()}.log"
        self._log: IO[bytes] = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            command,
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,  # its own process group, so cleanup reaches children
        )

    @property
    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def running(self) -> bool:
        return self.process.poll() is None

    def send_signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.process.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Signal, wait up to ``timeout`` s, then SIGKILL the whole group; return the exit code."""
        if self.running():
            self.send_signal(sig)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.send_signal(signal.SIGKILL)
                self.process.wait(timeout=10.0)
        self.send_signal(signal.SIGKILL)  # anything the node left behind in its group
        self._log.close()
        return self.process.returncode
