"""Shared pieces of the fault tests: JointState builders, the probe fixture, and the tally of
bad inputs fed and unsafe commands seen (printed at the end of the session by conftest.py)."""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from fjr_control.wire import CONTROLLER_STATE, DIAGNOSTICS, JOINT_COMMANDS, JOINT_STATES
from harness.messages import diagnostic_value, stamp_ns, state_msg

__all__ = ["stamp_ns", "state_msg"]  # the fault tests import them from here too

# kind of bad input -> how many the tests fed to a node; unsafe commands seen (must stay 0).
FED: Counter[str] = Counter()
UNSAFE: Counter[str] = Counter()
CHECKED: Counter[str] = Counter()  # commands checked for safety, per test group
MEASURED: dict[str, list[float]] = {}  # figures for the closing note, e.g. time to zero effort (s)


def check_command(u: float, limit: float, group: str) -> bool:
    """Record one command's safety (finite, within +-limit); return it."""
    CHECKED[group] += 1
    safe = math.isfinite(u) and abs(u) <= limit
    if not safe:
        UNSAFE[group] += 1
    return safe


def bad_states(stamp: int) -> list[tuple[str, Any]]:
    """One state of every bad kind the controller must refuse, all stamped ``stamp``."""
    out: list[tuple[str, Any]] = []
    for value, label in ((math.nan, "nan"), (math.inf, "+inf"), (-math.inf, "-inf")):
        for i in range(4):
            x = [0.01, 0.0, 0.01, 0.0]
            x[i] = value
            out.append((f"state {label} in x{i + 1}", state_msg(stamp, x)))
    out += [
        ("state without link_joint", state_msg(stamp, names=("elbow", "motor_joint"))),
        ("state without motor_joint", state_msg(stamp, names=("link_joint", "elbow"))),
        ("state without names", state_msg(stamp, names=(), position=(), velocity=(), effort=())),
        ("state position too short", state_msg(stamp, position=(0.0,))),
        ("state position too long", state_msg(stamp, position=(0.0, 0.0, 0.0))),
        ("state velocity too short", state_msg(stamp, velocity=(0.0,))),
        ("state velocity too long", state_msg(stamp, velocity=(0.0, 0.0, 0.0))),
    ]
    return out


class Rig:
    """The probe as the rig: publishes states, waits for the commands that answer them."""

    def __init__(self, probe: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.probe = probe
        self.commands = probe.record(JOINT_COMMANDS, JointState)
        self.records = probe.record(CONTROLLER_STATE, Float64MultiArray)
        self.diagnostics = probe.record(DIAGNOSTICS, DiagnosticArray)
        self.pub = probe.node.create_publisher(JointState, JOINT_STATES, 10)

    def wait_ready(self):
        self.probe.spin_until(
            lambda: (
                self.pub.get_subscription_count() > 0 and all(s.get_publisher_count() for s in self.probe.subscriptions)
            ),
            timeout=30.0,
            what="the controller",
        )
        # A service round trip (no side effect): the controller has then matched this node's
        # readers created before the client, so its first command is not sent before it knows us.
        self.probe.get_parameters("fjr_controller", "lambda")

    def exchange(self, msg):
        """Publish a state that must be answered; return the command's effort."""
        n = len(self.commands)
        self.pub.publish(msg)
        self.probe.spin_until(lambda: len(self.commands) > n, timeout=10.0, what="a command")
        assert len(self.commands) == n + 1
        command = self.commands[-1]
        assert stamp_ns(command) == stamp_ns(msg) and list(command.name) == ["motor_joint"]
        return command.effort[0]

    def sync_records(self, count):
        self.probe.spin_until(lambda: len(self.records) >= count, timeout=10.0, what=f"{count} records")

    def counter(self, key):
        """The latest value of a counter in the controller's diagnostics (None before the first)."""
        return diagnostic_value(self.diagnostics, key)


def set_atomically(probe: Any, node: str, **values: Any) -> Any:
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter

    request = SetParametersAtomically.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]
    )
    return probe.call(SetParametersAtomically, f"/{node}/set_parameters_atomically", request).result


def monotonic_deadline(seconds: float) -> float:
    return time.monotonic() + seconds
