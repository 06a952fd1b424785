"""The controller's ``diagnostics``: when a report goes out, and its two statuses on the wire.

Once a DIAGNOSTICS_PERIOD on a steady clock (a paused sim clock must not silence the
fault report). While states flow the report waits for the next state's command to go
out (``after_state``): built at an arbitrary point of a period it would delay the state
that arrives meanwhile. What the statuses say is the handler's (core/handler.py). Right
after each report the reporter runs the process's garbage collections (``collector``,
fjr_control/ros/process.py): off the state path, where the report itself runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node

from fjr_control import wire
from fjr_control.core.handler import StateHandler
from fjr_control.ros.process import GarbageCollector
from fjr_control.ros.wire import qos_profile

DIAGNOSTICS_PERIOD = 1.0  # s, steady clock


class DiagnosticsReporter:
    """Publishes the input and health statuses of ``handler`` on ``node``'s ``diagnostics``."""

    def __init__(
        self, node: Node, handler: StateHandler, *, lifecycle: Callable[[], str], process: Callable[[], str]
    ) -> None:
        self._node, self._handler = node, handler
        self._lifecycle, self._process = lifecycle, process
        self._pub = node.create_publisher(DiagnosticArray, wire.DIAGNOSTICS, qos_profile(wire.DIAGNOSTICS_QOS))
        self._since = time.monotonic()  # the health status's period starts here
        self.last_state_at = -math.inf  # perf_counter s of the last state taken
        self._due = False  # a report waits for the next command to go out
        # A node whose runtime hands it the collections (runtime.py) has them here, once a second.
        self.collector = GarbageCollector()
        node.create_timer(DIAGNOSTICS_PERIOD, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _tick(self) -> None:
        """Report now if no state is coming (none for a period), else after the next command."""
        if self._due or time.perf_counter() - self.last_state_at >= DIAGNOSTICS_PERIOD:
            self.publish()
        else:
            self._due = True

    def after_state(self) -> None:
        """A state was answered (or refused): the rest of the period is free for a report that is due."""
        if self._due:
            self.publish()

    def publish(self) -> None:
        self._due = False
        lifecycle = self._lifecycle()
        now = time.monotonic()
        period, self._since = now - self._since, now
        name = self._node.get_name()
        level, message, values = self._handler.input_status(lifecycle)
        status = wire.DiagnosticStatusData(level, f"{name}: input", message, name, tuple(values))
        level, message, values = self._handler.health_status(lifecycle, period=period)
        values.append(("process", self._process()))
        health = wire.DiagnosticStatusData(level, f"{name}: health", message, name, tuple(values))
        stamp = wire.Stamp(*wire.ns_stamp(self._node.get_clock().now().nanoseconds))
        self._pub.publish(wire.encode_diagnostic_array(stamp, (status, health)))
        self.collector.collect()
