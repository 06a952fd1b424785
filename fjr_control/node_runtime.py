"""How both nodes run: rclpy without its signal handlers, a spin loop that can stop.

Our own SIGINT/SIGTERM handler only sets a flag; the spin loop checks it between callbacks.

rclpy's own handlers shut the context down inside the signal, after which a
node can no longer publish; the controller must still send a last
zero-effort command, so the handler here only sets a flag and the loop (which
wakes at least every ``POLL`` s) ends, lets the node publish, then shuts down.
"""

from __future__ import annotations

import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from fjr_control.core.errors import FjrError

POLL = 0.1  # s, longest wait between checks of the stop flag


class RunnableNode(Protocol):
    exit_code: int | None  # set by the node to stop the loop (0: done, else: failed)

    def finish(self) -> None:
        """Last words before the context goes down (e.g. a zero-effort command)."""

    def callback_failed(self, exc: BaseException) -> None:
        """Told of an exception that escaped one of the node's callbacks (after it was logged)."""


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


def run(name: str, make_node: Callable[[], Node], argv: Sequence[str] | None = None) -> int:
    """Init rclpy with ``argv`` (ROS arguments included), run the node until it stops or a signal comes."""
    rclpy.init(args=list(sys.argv if argv is None else argv), signal_handler_options=SignalHandlerOptions.NO)
    stop = _Stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        node = make_node()
    except FjrError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        try_shutdown()
        return 2
    runnable: RunnableNode = node  # type: ignore[assignment]
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    errors = 0
    try:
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
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if ok():
            runnable.finish()
        executor.shutdown()
        node.destroy_node()  # type: ignore[no-untyped-call]
        try_shutdown()
    return runnable.exit_code or 0
