"""The managed-node (rclpy.lifecycle) pieces of the controller node that are not the node itself.

rclpy runs a transition callback inside the lifecycle state machine and turns
any exception it raises into ERROR without a word (rclpy/lifecycle/node.py,
``__execute_callback``). ``transition`` wraps a callback so that the exception
is logged with its traceback first; the machine then goes through
``on_error`` as usual.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from fjr_control.ros.runtime import format_exception, logger

__all__ = ["ERROR", "FAILURE", "SUCCESS", "current_state", "transition"]

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE  # refused: the node stays where it was
ERROR = TransitionCallbackReturn.ERROR  # failed: on_error, then unconfigured

N = TypeVar("N", bound=LifecycleNode)
Callback = Callable[[N, LifecycleState], Any]


def transition(callback: Callback[N]) -> Callback[N]:
    """A transition callback whose exceptions are logged (one line, with the traceback) as ERROR."""

    @functools.wraps(callback)
    def guarded(node: N, state: LifecycleState) -> Any:
        try:
            return callback(node, state)
        except Exception as exc:  # rclpy would swallow it: say what failed, then let on_error run
            logger(node).error(f"{callback.__name__} raised: {format_exception(exc)}")
            return ERROR

    return guarded


def current_state(node: LifecycleNode) -> str:
    """The label of the node's lifecycle state (``unconfigured``, ``inactive``, ``active``, ...).

    rclpy has no public getter; the state machine's ``current_state`` is (id, label).
    """
    return str(node._state_machine.current_state[1])
