"""How the three nodes run: rclpy without its signal handlers, a spin loop that can stop.

A node with a ``process`` attribute (ProcessSettings) gets its CPU affinity and SCHED_FIFO
priority applied where the OS allows (fjr_control/ros/process.py) and the executor it names.
Every node's start-up objects are frozen out of the garbage collector's reach before it
serves (``process.freeze_heap``): a full collection of them would stall a callback ~20 ms. A
node with a ``garbage_collector`` (process.GarbageCollector) then runs every collection itself
(the controller: once a second, after a command has gone out); the others keep Python's automatic ones.

Our own SIGINT/SIGTERM handler only sets a flag; the spin loop checks it between callbacks.

rclpy's own handlers shut the context down inside the signal, after which a
node can no longer publish; the controller must still send a last
zero-effort command, so the handler here only sets a flag and the loop (which
wakes at least every ``POLL`` s) ends, lets the node publish, then shuts down.
A node that has more to do after the stop (the recorder drains what the
middleware has already delivered, then closes its bag) gets the executor in
``drain`` and the last word in ``close``, which runs whether or not the
context is still up and may turn the exit status into a failure.

At start each node logs who can reach it (:func:`network_exposure`): its
domain id, the discovery range, static peers and whether DDS security is on,
so a user sees from the first line whether another machine could publish
``joint_states`` or ``joint_commands`` to it (doc/real-rig.md, "Who may talk
to the rig").
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import Any, Protocol, runtime_checkable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from fjr_control.core.errors import FjrError
from fjr_control.parameters import ProcessSettings
from fjr_control.ros import process

POLL = 0.1  # s, longest wait between checks of the stop flag
NETWORK_LOG = "network:"  # the start line's first word: key=value fields follow
_REACH = {
    "LOCALHOST": "processes on this machine only",
    "SUBNET": "any machine on the subnet (multicast discovery)",
    "OFF": "no other process",
    "SYSTEM_DEFAULT": "as the middleware's own configuration says",
}


class RunnableNode(Protocol):
    exit_code: int | None  # set by the node to stop the loop (0: done, else: failed)

    def finish(self) -> None:
        """Last words before the context goes down (e.g. a zero-effort command)."""

    def callback_failed(self, exc: BaseException) -> None:
        """Told of an exception that escaped one of the node's callbacks (after it was logged)."""


@runtime_checkable
class DrainingNode(Protocol):
    """A node with work after the stop: spin on to drain its queues, then release what it holds."""

    def drain(self, executor: Executor) -> None:
        """After the loop ended with the context up, before ``finish``: spin ``executor`` as needed."""

    def close(self) -> int | None:
        """Last, context up or not, before the node is destroyed; a non-zero status fails the run."""


def discovery_range(environ: Mapping[str, str]) -> str:
    """The discovery range of rcl: ROS_AUTOMATIC_DISCOVERY_RANGE, LOCALHOST if ROS_LOCALHOST_ONLY=1, else SUBNET."""
    value = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper()
    if value:
        return value
    return "LOCALHOST" if environ.get("ROS_LOCALHOST_ONLY", "").strip() == "1" else "SUBNET"


def network_exposure(domain_id: int, environ: Mapping[str, str]) -> str:
    """The start line: ``network:``, the fields below as ``key=value``, then in words who may publish to the node.

    Fields: ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS, ROS_SECURITY_ENABLE and
    ROS_SECURITY_STRATEGY, as the node runs with them; no spaces in a value (``-`` for none), so the
    line reads back by splitting.
    """
    reach = discovery_range(environ)
    peers = environ.get("ROS_STATIC_PEERS", "").strip().replace(" ", "") or "-"
    secure = environ.get("ROS_SECURITY_ENABLE", "").strip().lower() == "true"
    # rcl's default strategy is Permissive: a node without its keys then runs unsecured.
    strategy = (environ.get("ROS_SECURITY_STRATEGY", "").strip() or "Permissive") if secure else "-"
    who = _REACH.get(reach, f"unknown discovery range {reach!r}")
    if peers != "-":
        who += " and the static peers"
    if secure and strategy == "Enforce":
        who += ", authenticated by DDS security (SROS2)"
    elif secure:
        who += ", authenticated by DDS security where the keys are found (Permissive: else unsecured)"
    else:
        who += ", with no authentication"
    return (
        f"{NETWORK_LOG} ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE={reach} ROS_STATIC_PEERS={peers} "
        f"ROS_SECURITY_ENABLE={'true' if secure else 'false'} ROS_SECURITY_STRATEGY={strategy} "
        f"(who may publish to this node: {who})"
    )


def format_exception(exc: BaseException) -> str:
    """``Type: message`` and the traceback's frames, innermost last, on one line."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = " <- ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(frames))
    text = f"{type(exc).__name__}: {exc}".replace("\n", " ")
    return f"{text} [traceback: {where}]" if where else text


def logger(node: Node) -> Any:
    """The node's logger (rclpy's logger methods are untyped)."""
    return node.get_logger()  # type: ignore[no-untyped-call]


class _Stop:
    requested = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True


def _executor_for(node: Node) -> Executor:
    """The executor the node's process settings name, after applying them to the process; else a single one."""
    settings = getattr(node, "process", None)
    if not isinstance(settings, ProcessSettings):
        return SingleThreadedExecutor()
    not_applied = process.apply(settings)
    report = process.describe(settings, not_applied)
    node.process_report = report  # type: ignore[attr-defined]  # the controller's health shows it
    (logger(node).warn if not_applied else logger(node).info)(f"process: {report}")
    return process.executor(settings.executor)


def _serve(executor: Executor, node: Node, runnable: RunnableNode, stop: _Stop) -> None:
    """Spin until a stop is asked for; a callback that raises is logged and counted, and serving goes on."""
    errors = 0
    while not stop.requested and runnable.exit_code is None and ok():
        try:
            executor.spin_once(timeout_sec=POLL)
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as exc:  # a node driving a motor keeps serving
            # rclpy's own services raise here too (a parameter of an unknown type code).
            errors += 1
            logger(node).error(f"a callback raised ({errors} so far), still serving: {format_exception(exc)}")
            runnable.callback_failed(exc)


def run(
    name: str,
    make_node: Callable[[], Node],
    argv: Sequence[str] | None = None,
    *,
    startup_errors: tuple[type[BaseException], ...] = (),
    startup_status: int = 2,
) -> int:
    """Init rclpy with ``argv`` (ROS arguments included), run the node until it stops or a signal comes.

    A node that cannot be built (FjrError, or one of ``startup_errors``) gives one line
    ``<name>: error: <first line of the reason>`` on stderr and ``startup_status``.
    """
    rclpy.init(args=list(sys.argv if argv is None else argv), signal_handler_options=SignalHandlerOptions.NO)
    stop = _Stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    refused: tuple[type[BaseException], ...] = (FjrError, *startup_errors)
    try:
        node = make_node()
    except refused as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{name}: error: {reason}", file=sys.stderr)
        try_shutdown()
        return startup_status
    logger(node).info(network_exposure(node.context.get_domain_id(), os.environ))
    runnable: RunnableNode = node  # type: ignore[assignment]
    draining = node if isinstance(node, DrainingNode) else None
    status: int | None = None
    executor = _executor_for(node)
    executor.add_node(node)
    process.freeze_heap()  # the start-up's objects: no full collection of them while serving
    collector = getattr(node, "garbage_collector", None)
    if isinstance(collector, process.GarbageCollector):
        collector.take_over()  # no collection inside a callback: the node runs them between states
    try:
        _serve(executor, node, runnable, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if ok():
                if draining is not None:
                    draining.drain(executor)
                runnable.finish()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if draining is not None:
                status = draining.close()
            executor.shutdown()
            node.destroy_node()  # type: ignore[no-untyped-call]
            try_shutdown()
    return status or runnable.exit_code or 0
