"""A node's process: CPU affinity and SCHED_FIFO priority where the OS allows them, the executor, the heap.

Both settings are optional (ProcessSettings in fjr_control/parameters.py). A rig PC that grants
them gets a process pinned to its CPUs and scheduled ahead of ordinary work; one that does not (no
CAP_SYS_NICE, no rtprio limit, a CPU that is not there) runs the node all the same, says so in one
log line, and the controller's health status carries the same text.
"""

from __future__ import annotations

import gc
import os
from typing import Any

from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor

from fjr_control.parameters import ProcessSettings


def threads() -> list[int]:
    """The ids of this process's threads (Linux: /proc/self/task); just this one elsewhere."""
    try:
        return sorted(int(tid) for tid in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def apply(settings: ProcessSettings) -> list[str]:
    """Pin and prioritise every thread of this process as ``settings`` ask; what the OS refused, one phrase each.

    Every thread, not only the caller: by the time the node exists the middleware has started its own
    (Fast DDS's receive and event threads), and a message waits on them before the executor sees it.
    Linux applies both settings per thread; threads started later inherit them from their creator.
    """
    refused: list[str] = []
    cpus = settings.cpus
    tids = threads()
    if cpus:
        try:
            for tid in tids:
                _each_thread(os.sched_setaffinity, tid, cpus)
        except OSError as exc:
            refused.append(f"cpu_affinity {settings.cpu_affinity!r} refused ({exc.strerror or exc})")
    if settings.sched_priority:
        param = os.sched_param(settings.sched_priority)
        try:
            for tid in tids:
                _each_thread(os.sched_setscheduler, tid, os.SCHED_FIFO, param)
        except OSError as exc:
            refused.append(f"SCHED_FIFO priority {settings.sched_priority} refused ({exc.strerror or exc})")
    return refused


def _each_thread(call: Any, tid: int, *args: Any) -> None:
    """``call(tid, *args)``; a thread that has ended meanwhile (ESRCH) is no refusal."""
    try:
        call(tid, *args)
    except ProcessLookupError:
        pass


def describe(settings: ProcessSettings, refused: list[str]) -> str:
    """One line for the log and the health status: what the process runs with."""
    got = [f"executor {settings.executor}"]
    if settings.cpus and not any(r.startswith("cpu_affinity") for r in refused):
        got.append(f"CPUs {sorted(os.sched_getaffinity(0))}")
    if settings.sched_priority and not any(r.startswith("SCHED_FIFO") for r in refused):
        got.append(f"SCHED_FIFO {settings.sched_priority}")
    return ", ".join(got) + ("; " + "; ".join(refused) + ": running without" if refused else "")


def freeze_heap() -> int:
    """Collect once, then put every object alive now out of the cyclic collector's reach; how many.

    A node's start-up leaves some 40 000 objects the collector tracks (rclpy, numpy, the node).
    A full collection visits them all, ~20 ms of CPU on the 2-core test machine, 20 periods at
    1 kHz, and Python starts one on its own within the first seconds of a run. Frozen
    (``gc.freeze``), they are never visited again: the collections of a running node see only
    what it allocated since. Called by the runtime once the node is built.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


FULL_COLLECTION_EVERY = 60  # calls of collect_garbage (s, at one a second): the bound on a cycle's life


class GarbageCollector:
    """The cyclic collector run where a node chooses, not on whichever allocation crosses a threshold.

    Python's automatic collector starts a generation-0 collection when allocations outnumber
    deallocations by 700, inside whatever callback makes that allocation: on a node serving states
    at 1 kHz, in the middle of a state between its decode and its command. A node that takes the
    collections over (the controller: after a command has gone out, once a second with its
    diagnostics) disables the automatic ones (:meth:`take_over`) and calls :meth:`collect`.

    What bounds memory then: reference counting frees everything but cycles at once (a control
    step makes none); a cycle waits at most for the next call (the young generations) or
    FULL_COLLECTION_EVERY calls (one that became garbage after a call had promoted it).
    """

    def __init__(self) -> None:
        self.calls = 0

    @staticmethod
    def take_over() -> None:
        """No automatic collection from now on (``collect`` runs them)."""
        gc.disable()

    def collect(self) -> int:
        """The young generations (0 and 1), and every FULL_COLLECTION_EVERY-th call the whole heap not frozen.

        Returns the unreachable objects found.
        """
        self.calls += 1
        return gc.collect(2 if self.calls % FULL_COLLECTION_EVERY == 0 else 1)


def executor(kind: str) -> Executor:
    """The executor of a node's process: ``events`` (rclpy's EventsExecutor) or ``single``."""
    if kind == "events":
        return EventsExecutor()
    return SingleThreadedExecutor()
