"""An expensive fixture value computed once per test session, also across pytest-xdist workers.

A module- or session-scoped fixture is computed once per worker process; under ``pytest -n`` each
worker that runs one of its tests would compute it again (a whole excitation run and fit). Here
the first worker computes it under a file lock in the session's shared temporary directory and
pickles it; the others wait on the lock and read it. Without xdist it is simply computed.
"""

from __future__ import annotations

import fcntl
import os
import pickle
from collections.abc import Callable
from typing import TypeVar

import pytest

T = TypeVar("T")


def computed_once(name: str, compute: Callable[[], T], tmp_path_factory: pytest.TempPathFactory) -> T:
    """``compute()`` once for the whole session; ``name`` identifies the value (a file name)."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return compute()
    # Each worker's basetemp is <run>/popen-gwN: <run> is this session's, shared by its workers only.
    shared = tmp_path_factory.getbasetemp().parent / "fjr_shared"
    shared.mkdir(exist_ok=True)
    path = shared / f"{name}.pickle"
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes; a worker that dies releases it too
        if path.exists():
            with path.open("rb") as stream:
                loaded: T = pickle.load(stream)  # written below by another worker of this session
            return loaded
        value = compute()
        partial = path.with_suffix(".partial")
        with partial.open("wb") as stream:
            pickle.dump(value, stream)
        partial.replace(path)  # complete or absent: never half a pickle
        return value
