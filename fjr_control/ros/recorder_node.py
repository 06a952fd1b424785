"""``fjr_recorder``: record the run's topics to a rosbag2 (version 9, sqlite3 or MCAP) with rosbags.

Each topic is subscribed once the graph shows a publisher of it, with the QoS
its publishers offer (rosbag2's rule, wire.recording_qos): transient local
when every publisher offers it, so a recorder that matches a writer late still
gets the writer's history (the run's first 10000 messages of each topic, see
wire.PUBLISH_QOS) and a recorder started before the run holds its first state
whatever order the nodes start in. Messages are taken as serialized CDR
(``raw=True`` subscriptions) and written unchanged, stamped with their receive
time on the node clock (system time; simulated time with
``use_sim_time:=true``, as ``ros2 bag record --use-sim-time``).

One bag file per run by default (sqlite3). Every ``split_period`` s of steady
time what was received is made durable (fjr_control/bag/writer.py: sqlite3
commits into the one file, MCAP closes its open file into the bag), so after a
SIGKILL at most the last ``split_period`` s of messages is missing;
``max_bag_duration`` > 0 starts a new file that often. SIGINT and SIGTERM close
the bag completely.
"""

# rclpy's Jazzy wheels are only partly annotated: calls into it are untyped for mypy.
# mypy: disable-error-code="no-untyped-call"
from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from fjr_control import wire
from fjr_control.bag.writer import BagWriteError, BagWriter
from fjr_control.core.errors import FjrError
from fjr_control.parameters import RECORDER_SPECS, process_settings
from fjr_control.ros.params import declare_specs, descriptor, plain
from fjr_control.ros.runtime import logger, run
from fjr_control.ros.wire import message_class, offered_qos, qos_profile

NODE_NAME = "fjr_recorder"
DRAIN_WAIT = 0.05  # s a drain pass waits for one more message after a stop signal
DRAIN_IDLE_PASSES = 3  # empty passes in a row that end the drain
DISCOVERY_PERIOD = 0.05  # s between graph look-ups for topics without a publisher yet


class RecorderError(FjrError):
    """The recorder cannot start with its parameters."""


def _qos_time(duration: Duration) -> QosTime:
    sec, nsec = wire.ns_stamp(duration.nanoseconds)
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


class RecorderNode(Node):
    """Thin adapter: raw subscriptions -> BagWriter.

    A write error ends the run (exit status 1, one line on stderr) with the bag as far as it was
    synced; a stop signal drains what the middleware has already delivered, then closes the bag.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code: int | None = None
        self._error: str | None = None  # the first failure, printed once at close
        # topics is a list of names, which ParamSpec.check (lists of numbers) does not cover.
        specs = [spec for spec in RECORDER_SPECS if spec.name != "topics"]
        topics_spec = next(spec for spec in RECORDER_SPECS if spec.name == "topics")
        # The one check of each value (declare_specs only declares): the recorder has no config class.
        declared = declare_specs(self, specs)
        values = {spec.name: spec.check(declared[spec.name]) for spec in specs}
        self.process = process_settings(values)  # applied by the runtime (ros/process.py)
        given = plain(self.declare_parameter("topics", topics_spec.default, descriptor(topics_spec)).value)
        topics = [str(t) for t in given]
        if not topics or any(not t for t in topics):
            raise RecorderError(f"topics must be a non-empty list of topic names, got {topics!r}")
        pending = {}
        for topic in topics:  # before the bag exists: a bad name leaves no empty bag behind
            try:
                pending[self.resolve_topic_name(topic)] = topic
            except Exception as exc:  # rclpy raises RCLError as well as InvalidTopicNameException
                raise RecorderError(f"topics: {topic!r} is not a valid topic name ({type(exc).__name__})") from exc
        output = values["output"] or time.strftime("fjr_run_%Y%m%d-%H%M%S")
        joints = {name: values[name] for name in ("link_joint_name", "motor_joint_name") if values[name]}
        self.writer = BagWriter(Path(output), storage=values["storage"], custom_data=joints)
        self.writer.open()
        self._pending = pending
        names = ", ".join(sorted(self._pending))
        self._raw_subscriptions: list[Any] = []
        self.received = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self._timers = [self.create_timer(values["split_period"], self._sync, clock=steady), self._discovery]
        if values["max_bag_duration"] > 0.0:
            self._timers.append(self.create_timer(values["max_bag_duration"], self._split, clock=steady))
        self._discover()
        files = f"a new file every {values['max_bag_duration']:g} s" if values["max_bag_duration"] > 0 else "one file"
        logger(self).info(f"recording {names} to {output} ({values['storage']}, {files})")

    def _fail(self, exc: BaseException) -> None:
        """Stop the run with status 1; the first reason is printed when the bag is closed."""
        if self._error is None:
            text = str(exc).splitlines()
            self._error = text[0] if text else type(exc).__name__
        self.exit_code = 1

    def callback_failed(self, exc: BaseException) -> None:
        """An exception escaped a callback (the runtime has logged it): the recording is not trustworthy."""
        self._fail(exc)

    def _sync(self) -> None:
        try:
            self.writer.sync()
        except FjrError as exc:
            self._fail(exc)

    def _split(self) -> None:
        try:
            self.writer.split()
        except FjrError as exc:
            self._fail(exc)

    def _discover(self) -> None:
        """Subscribe every topic that now has a publisher (rosbag2 waits for one too: its QoS is the publishers')."""
        if not self._pending:
            self._discovery.cancel()
            return
        try:
            for name in list(self._pending):
                publishers = self.get_publishers_info_by_topic(name)
                if publishers:
                    given = self._pending[name].lstrip("/")
                    self._subscribe(name, wire.TYPES.get(given) or publishers[0].topic_type, publishers)
        except FjrError as exc:
            self._fail(exc)

    def _subscribe(self, name: str, msgtype: str, publishers: Sequence[Any]) -> None:
        offered = [info.qos_profile for info in publishers]
        requested = qos_profile(wire.recording_qos([offered_qos(p) for p in offered]))
        connection = self.writer.add_topic(name, msgtype, qos=[bag_qos(p) for p in offered])
        clock = self.get_clock()
        write = self.writer.write

        def on_message(data: bytes) -> None:
            if self.exit_code is not None:
                return  # failed: the writer is gone
            try:
                write(connection, clock.now().nanoseconds, data)
            except FjrError as exc:
                self._fail(exc)
                return
            self.received += 1

        # A publisher that appears later offering less (volatile against a transient-local reader) does
        # not match; rclpy's default incompatible-QoS callback logs a warning naming the policy.
        self._raw_subscriptions.append(
            self.create_subscription(message_class(msgtype), name, on_message, requested, raw=True)
        )
        del self._pending[name]
        durability = "transient local" if requested.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        logger(self).info(f"{name}: recording ({msgtype}, {len(offered)} publisher(s), {durability})")

    def stop_timers(self) -> None:
        """Before draining: only message callbacks may run then, so an idle pass means an empty queue."""
        for timer in self._timers:
            timer.cancel()

    def drain(self, executor: Executor) -> None:
        """After a stop signal: take what the middleware has already delivered, then stop.

        What was delivered is acknowledged to the publishers, so it must reach the bag; the drain
        ends after a few passes in a row that bring no message.
        """
        self.stop_timers()
        idle = 0
        while idle < DRAIN_IDLE_PASSES and self.exit_code is None:
            before = self.received
            executor.spin_once(timeout_sec=DRAIN_WAIT)
            idle = idle + 1 if self.received == before else 0

    def finish(self) -> None:
        """Nothing to publish: the bag is closed in ``close``."""

    def close(self) -> int | None:
        """Close the bag into its final metadata.yaml; 1 (with one line on stderr) if the run failed."""
        try:
            self.writer.close()
        except BagWriteError as exc:
            self._fail(exc)
        if self._error is not None:
            print(f"{NODE_NAME}: error: {self._error}", file=sys.stderr)
            return 1
        if not self.writer.aborted:
            logger(self).info(f"closed {self.writer.path} with {self.writer.message_count} messages")
        return None


def main(argv: Sequence[str] | None = None) -> int:
    return run(
        NODE_NAME, RecorderNode, argv, startup_errors=(ParameterException, InvalidTopicNameException), startup_status=1
    )


if __name__ == "__main__":
    sys.exit(main())
