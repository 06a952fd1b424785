"""The rclpy side of fjr_control/wire.py: QoS profiles, message classes, records and stamps as ROS objects."""

from __future__ import annotations

import importlib
from array import array
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fjr_control import wire
from fjr_control.core.errors import FjrError

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def qos_profile(qos: wire.Qos) -> QoSProfile:
    """The rclpy QoSProfile of a wire.Qos (volatile, as rclpy's default for a depth)."""
    return QoSProfile(  # type: ignore[no-untyped-call]
        depth=qos.depth,
        reliability=_RELIABILITY[qos.reliability],
        history=_HISTORY[qos.history],
        durability=DurabilityPolicy.VOLATILE,
    )


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type``; FjrError if it is not installed."""
    package, _, name = msgtype.replace("/msg/", "/").partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise FjrError(f"message type {msgtype} is not installed") from exc


def topic_class(topic: str) -> Any:
    """The rclpy message class of one of the package's topics (wire.TYPES)."""
    return message_class(wire.TYPES[topic])


def float64_record(layout: wire.Layout) -> Float64MultiArray:
    """A Float64MultiArray with the one-dimensional, labelled layout of ``layout``, all zeros."""
    size = len(layout.fields)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=layout.label, size=size, stride=size)]
    msg.data = array("d", [0.0] * size)
    return msg


def time_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer ns."""
    return wire.stamp_ns(int(stamp.sec), int(stamp.nanosec))


def ns_time(ns: int) -> Time:
    """Integer ns as a builtin_interfaces/Time."""
    sec, nanosec = wire.ns_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)
