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
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(qos: wire.Qos) -> QoSProfile:
    """The rclpy QoSProfile of a wire.Qos."""
    return QoSProfile(  # type: ignore[no-untyped-call]
        depth=qos.depth,
        reliability=_RELIABILITY[qos.reliability],
        history=_HISTORY[qos.history],
        durability=_DURABILITY[qos.durability],
    )


def offered_qos(profile: QoSProfile) -> tuple[wire.Reliability, wire.Durability]:
    """A publisher's offered (reliability, durability) as wire names, for wire.recording_qos.

    Anything but reliable (best effort, system default, unknown) counts as best effort, and anything
    but transient local as volatile: the recorder then asks for no more than the writer gives.
    """
    reliability: wire.Reliability = "reliable" if profile.reliability == ReliabilityPolicy.RELIABLE else "best_effort"
    durable = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    durability: wire.Durability = "transient_local" if durable else "volatile"
    return reliability, durability


class RecordGate:
    """Whether to build and publish the next record on ``publisher`` (a wire.PUBLISH_QOS writer).

    Always for its first ``depth`` records since :meth:`reset` (the transient-local history a recorder
    that matches late is sent: the run from its first step), then only while a reader is matched
    (building and publishing it costs a noticeable part of a period: bench/record_publish.py).
    """

    def __init__(self, publisher: Any, depth: int = wire.PUBLISH_QOS.depth) -> None:
        self.publisher = publisher
        self.depth = depth
        self.left = depth

    def reset(self) -> None:
        """A new run starts (the controller's activation): its first records go into the history again."""
        self.left = self.depth

    def open(self) -> bool:
        if self.left > 0:
            self.left -= 1
            return True
        return bool(self.publisher.get_subscription_count())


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
