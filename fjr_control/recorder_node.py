"""``fjr_recorder``: record the run's topics to a rosbag2 (version 9, sqlite3 or MCAP) with rosbags.

Messages are taken as serialized CDR (``raw=True`` subscriptions) and written
unchanged, stamped with their receive time on the node clock (system time;
simulated time with ``use_sim_time:=true``, as ``ros2 bag record
--use-sim-time``). The bag's open file is closed into the bag every
``split_period`` s of steady time (see fjr_control/bag/writer.py), so after a
SIGKILL at most the last ``split_period`` s of messages is missing; SIGINT and
SIGTERM close the bag completely.
"""

# rclpy's Jazzy wheels are only partly annotated: calls into it are untyped for mypy.
# mypy: disable-error-code="no-untyped-call"
from __future__ import annotations

import importlib
import signal
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from fjr_control.bag.writer import BagWriteError, SplitBagWriter
from fjr_control.core.errors import FjrError
from fjr_control.parameters import RECORDER_SPECS, ParamSpec
from fjr_control.topics import CONTROLLER_STATE, GROUND_TRUTH, JOINT_COMMANDS, JOINT_STATES

# Types of the package's own topics; any other topic's type is discovered from the graph.
KNOWN_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    JOINT_COMMANDS: "sensor_msgs/msg/JointState",
    CONTROLLER_STATE: "std_msgs/msg/Float64MultiArray",
    GROUND_TRUTH: "std_msgs/msg/Float64MultiArray",
}
DRAIN_WAIT = 0.05  # s a drain pass waits for one more message after a stop signal
DRAIN_IDLE_PASSES = 3  # empty passes in a row that end the drain
DISCOVERY_PERIOD = 0.2  # s between graph look-ups for topics whose type is not known yet


class RecorderError(FjrError):
    """The recorder cannot start with its parameters."""


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=spec.full_description, read_only=spec.read_only)
    if isinstance(spec.default, float) and spec.low is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=spec.low, to_value=spec.high if spec.high is not None else sys.float_info.max)
        ]
    return descriptor


def _qos_time(duration: Duration) -> QosTime:
    sec, nsec = divmod(duration.nanoseconds, 10**9)
    return QosTime(int(sec), int(nsec))


def bag_qos(profile: QoSProfile) -> Qos:
    """rosbag2's QoS metadata for an rclpy profile (the enum values are rmw's in both)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type``."""
    package, _, name = msgtype.replace("/msg/", "/").partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise RecorderError(f"message type {msgtype} is not installed") from exc


class RecorderNode(Node):
    """Thin adapter: raw subscriptions -> SplitBagWriter."""

    def __init__(self) -> None:
        super().__init__("fjr_recorder")
        values = {
            spec.name: self.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
            for spec in RECORDER_SPECS
        }
        for spec in RECORDER_SPECS:
            if spec.name != "topics":
                spec.check(values[spec.name])
        topics = [str(t) for t in values["topics"]]
        if not topics or any(not t for t in topics):
            raise RecorderError(f"topics must be a non-empty list of topic names, got {topics!r}")
        output = values["output"] or time.strftime("fjr_run_%Y%m%d-%H%M%S")
        self.writer = SplitBagWriter(Path(output), storage=values["storage"])
        self.writer.open()
        self._pending = {self.resolve_topic_name(t): t for t in topics}
        names = ", ".join(sorted(self._pending))
        self._raw_subscriptions: list[Any] = []
        self.received = 0
        self._subscribe_known()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._split_timer = self.create_timer(values["split_period"], self.writer.split, clock=steady)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self.get_logger().info(f"recording {names} to {output} ({values['storage']})")

    def _subscribe_known(self) -> None:
        for name, given in list(self._pending.items()):
            msgtype = KNOWN_TYPES.get(given.lstrip("/"))
            if msgtype is not None:
                self._subscribe(name, msgtype)

    def _discover(self) -> None:
        if not self._pending:
            self._discovery.cancel()
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._pending and types:
                self._subscribe(name, types[0])

    def _subscribe(self, name: str, msgtype: str) -> None:
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
        best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
        # Reliable + keep-all: the publisher's reliable writer waits rather than drop a sample
        # for this reader; best effort only where a publisher offers no more.
        requested = QoSProfile(
            history=HistoryPolicy.KEEP_LAST if best_effort else HistoryPolicy.KEEP_ALL,
            depth=1000,
            reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        connection = self.writer.add_topic(name, msgtype, qos=[bag_qos(p) for p in (offered or [requested])])
        clock = self.get_clock()
        write = self.writer.write

        def on_message(data: bytes) -> None:
            write(connection, clock.now().nanoseconds, data)
            self.received += 1

        self._raw_subscriptions.append(
            self.create_subscription(message_class(msgtype), name, on_message, requested, raw=True)
        )
        del self._pending[name]

    def stop_timers(self) -> None:
        """Before draining: only message callbacks may run then, so an idle pass means an empty queue."""
        self._split_timer.cancel()
        self._discovery.cancel()

    def close(self) -> None:
        self.writer.close()


def main(args: list[str] | None = None) -> None:
    # Our own SIGINT/SIGTERM handling: stop spinning, then drain what the middleware has
    # already delivered (acknowledged to the publishers) before closing the bag.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _frame: stop.append(number))
    node: RecorderNode | None = None
    status = 0
    try:
        node = RecorderNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        node.stop_timers()
        idle = 0
        while idle < DRAIN_IDLE_PASSES:  # drain: until a few passes in a row take no message
            before = node.received
            executor.spin_once(timeout_sec=DRAIN_WAIT)
            idle = idle + 1 if node.received == before else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FjrError, ParameterException, InvalidTopicNameException) as exc:
        print(f"fjr_recorder: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            try:
                node.close()
            except BagWriteError as exc:
                print(f"fjr_recorder: error: {exc}", file=sys.stderr)
                status = 1
            else:
                if not node.writer.aborted:
                    node.get_logger().info(f"closed {node.writer.path} with {node.writer.message_count} messages")
            node.destroy_node()
        rclpy.try_shutdown()  # type: ignore[attr-defined]
    sys.exit(status)


if __name__ == "__main__":
    main()
