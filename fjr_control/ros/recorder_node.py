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
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from fjr_control import wire
from fjr_control.bag.writer import BagWriteError, SplitBagWriter
from fjr_control.core.errors import FjrError
from fjr_control.parameters import RECORDER_SPECS
from fjr_control.ros.params import declare_specs, descriptor, plain
from fjr_control.ros.runtime import logger, run
from fjr_control.ros.wire import message_class, qos_profile

NODE_NAME = "fjr_recorder"
DRAIN_WAIT = 0.05  # s a drain pass waits for one more message after a stop signal
DRAIN_IDLE_PASSES = 3  # empty passes in a row that end the drain
DISCOVERY_PERIOD = 0.2  # s between graph look-ups for topics whose type is not known yet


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
    """Thin adapter: raw subscriptions -> SplitBagWriter.

    A write error ends the run (exit status 1, one line on stderr) with the bag as far as it was
    closed; a stop signal drains what the middleware has already delivered, then closes the bag.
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
        self.writer = SplitBagWriter(Path(output), storage=values["storage"])
        self.writer.open()
        self._pending = pending
        names = ", ".join(sorted(self._pending))
        self._raw_subscriptions: list[Any] = []
        self.received = 0
        self._subscribe_known()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._split_timer = self.create_timer(values["split_period"], self._split, clock=steady)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        logger(self).info(f"recording {names} to {output} ({values['storage']})")

    def _fail(self, exc: BaseException) -> None:
        """Stop the run with status 1; the first reason is printed when the bag is closed."""
        if self._error is None:
            text = str(exc).splitlines()
            self._error = text[0] if text else type(exc).__name__
        self.exit_code = 1

    def callback_failed(self, exc: BaseException) -> None:
        """An exception escaped a callback (the runtime has logged it): the recording is not trustworthy."""
        self._fail(exc)

    def _split(self) -> None:
        try:
            self.writer.split()
        except FjrError as exc:
            self._fail(exc)

    def _subscribe_known(self) -> None:
        # The run's topics at once (their publishers offer reliable); any other is discovered
        # from the graph, with the QoS its publishers offer.
        for name, given in list(self._pending.items()):
            if given.lstrip("/") in wire.RUN_TOPICS:
                self._subscribe(name, wire.TYPES[given.lstrip("/")])

    def _discover(self) -> None:
        if not self._pending:
            self._discovery.cancel()
            return
        try:
            for name, types in self.get_topic_names_and_types():
                if name in self._pending and types:
                    self._subscribe(name, types[0])
        except FjrError as exc:
            self._fail(exc)

    def _subscribe(self, name: str, msgtype: str) -> None:
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
        best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
        requested = qos_profile(wire.RECORD_BEST_EFFORT_QOS if best_effort else wire.RECORD_QOS)
        connection = self.writer.add_topic(name, msgtype, qos=[bag_qos(p) for p in (offered or [requested])])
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

        self._raw_subscriptions.append(
            self.create_subscription(message_class(msgtype), name, on_message, requested, raw=True)
        )
        del self._pending[name]

    def stop_timers(self) -> None:
        """Before draining: only message callbacks may run then, so an idle pass means an empty queue."""
        self._split_timer.cancel()
        self._discovery.cancel()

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
