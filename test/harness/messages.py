"""The messages the tests build and read (rclpy types): one helper each, shared by the harness and the tests.

Imported lazily (rclpy inside the functions), so unit tests can import the harness without ROS.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from fjr_control.wire import Layout
from fjr_control.wire import stamp_ns as wire_stamp_ns


def stamp_ns(msg: Any) -> int:
    """The header stamp of ``msg`` (ns)."""
    from fjr_control.ros.wire import time_ns

    return int(time_ns(msg.header.stamp))


def state_msg(
    stamp: int,
    x: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    *,
    names: Sequence[str] = ("link_joint", "motor_joint"),
    position: Sequence[float] | None = None,
    velocity: Sequence[float] | None = None,
    effort: Sequence[float] = (0.0, 0.0),
) -> Any:
    """A JointState of the rig at ``x`` = (x1, x2, x3, x4) stamped ``stamp`` (ns); any field can be given."""
    from sensor_msgs.msg import JointState

    from fjr_control.ros.wire import ns_time

    msg = JointState(
        name=list(names),
        position=list((x[0], x[2]) if position is None else position),
        velocity=list((x[1], x[3]) if velocity is None else velocity),
        effort=list(effort),
    )
    msg.header.stamp = ns_time(stamp)
    return msg


def unpack_record(msg: Any) -> dict[str, float]:
    """A Float64MultiArray record (controller state, ground truth) as {field: value}, by its layout label."""
    return Layout.unpack(msg.layout.dim[0].label, msg.data)


def record_stamp_ns(record: Mapping[str, float]) -> int:
    """The stamp (ns) a record carries in its stamp_sec and stamp_nanosec fields."""
    return int(wire_stamp_ns(int(record["stamp_sec"]), int(record["stamp_nanosec"])))


def record_msg(layout: Layout, values: Mapping[str, float]) -> Any:
    """A Float64MultiArray record of ``layout`` (fields not in ``values`` are 0)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    n = len(layout.fields)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=layout.label, size=n, stride=n)]
    msg.data = layout.pack({name: values.get(name, 0.0) for name in layout.fields})
    return msg


def diagnostic_value(messages: Sequence[Any], key: str) -> Any:
    """The latest value of ``key`` in DiagnosticArray ``messages`` (an int when it is digits; None before one)."""
    for msg in reversed(messages):
        for status in msg.status:
            for kv in status.values:
                if kv.key == key:
                    return int(kv.value) if kv.value.isdigit() else kv.value
    return None
