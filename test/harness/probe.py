"""An in-test rclpy node that records topics and calls services, for the node tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from harness.launch import wait_for

DRAIN_POLL = 0.01  # s between two reads of a recording probe: at 1 kHz, about 10 messages a topic each time


def keep_all_qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    # The reader keeps every sample, so a test that lags behind loses nothing.
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def late_joiner_qos() -> Any:
    """``keep_all_qos``, transient local as the nodes' writers are (wire.PUBLISH_QOS keeps 10000).

    A reader starved of CPU, or matched after the run's start, is sent the writers' history, so the
    sim need not wait for it.
    """
    from rclpy.qos import DurabilityPolicy

    qos = keep_all_qos()
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class Probe:
    """Records messages per topic: the message, its arrival (monotonic, s) and its DDS source timestamp.

    The source timestamp (ns, the publisher's system clock when it wrote the sample) times a
    publisher's action without this process's scheduling in the figure: the arrival is later by
    however far this process lags on a loaded machine.
    """

    def __init__(self, context: Any, name: str = "probe") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.got: dict[str, list[Any]] = {}
        self.arrivals: dict[str, list[float]] = {}
        self.sources: dict[str, list[int]] = {}
        self.subscriptions: list[Any] = []
        self._keepers: list[tuple[Any, Callable[[Any, Any], None]]] = []  # (subscription, its callback)

    def record(self, topic: str, msg_type: Any, *, qos: Any = None, raw: bool = False) -> list[Any]:
        """Messages of ``topic`` as they come; ``raw``: serialized bytes (cheap while a fast run lasts)."""
        store: list[Any] = self.got.setdefault(topic, [])
        times = self.arrivals.setdefault(topic, [])
        sources = self.sources.setdefault(topic, [])

        def keep(msg: Any, info: Any) -> None:  # two arguments: rclpy passes the MessageInfo
            store.append(msg)
            times.append(time.monotonic())
            sources.append(int(info["source_timestamp"]))

        subscription = self.node.create_subscription(
            msg_type, topic, keep, keep_all_qos() if qos is None else qos, raw=raw
        )
        self.subscriptions.append(subscription)
        self._keepers.append((subscription, keep))
        return store

    def take_waiting(self) -> None:
        """Every message already waiting on a recorded topic, in order, kept as the executor would keep it.

        The executor's ``spin_once`` handles one message and costs a few hundred us of CPU for it (its
        wait set is built anew each time); taking the waiting ones directly costs about 5 us each. A
        lockstep run sends the probe thousands of records: this keeps it from lagging and starving the
        run through the sim's flow control.
        """
        for subscription, keep in self._keepers:
            while True:
                with subscription.handle:  # held while taking, as the executor does (none is destroyed before close)
                    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                if taken is None:
                    break
                keep(*taken)  # (message, message info)

    def spin_until(self, condition: Callable[[], Any], *, timeout: float, what: str) -> Any:
        def step() -> Any:
            self.executor.spin_once(timeout_sec=0.02)  # waits for the next event: a message, a reply
            self.take_waiting()
            return condition()

        return wait_for(step, timeout=timeout, what=what, poll=0.0)

    def drain_until(self, condition: Callable[[], Any], *, timeout: float, what: str, poll: float = DRAIN_POLL) -> Any:
        """``spin_until`` for a probe that only records: every ``poll`` s it takes what is waiting, no executor.

        The executor wakes for every message and pays its wait set each time (about 200 us of CPU); a
        lockstep run sends thousands a second, and a recording probe needs none of that: DDS keeps what
        comes (keep-all, acknowledged on arrival), ``take_waiting`` reads it in order. Services, futures and
        callbacks of subscriptions not made by ``record`` need ``spin_until``.
        """

        def step() -> Any:
            self.take_waiting()
            return condition()

        return wait_for(step, timeout=timeout, what=what, poll=poll)

    def call(self, srv_type: Any, name: str, request: Any, *, timeout: float = 20.0, attempts: int = 4) -> Any:
        """Call a service; the request is sent again when no reply came within ``timeout / attempts``.

        ``service_is_ready`` only says the server reads requests: under load its reply writer may not
        yet have matched this client's reader, and that first reply is lost (seen once in a full run).
        The parameter services are idempotent, so sending the same request again is safe.
        """
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout=timeout, what=f"service {name}")
            for attempt in range(attempts):
                future = client.call_async(request)
                try:
                    self.spin_until(future.done, timeout=timeout / attempts, what=f"a reply from {name}")
                except TimeoutError:
                    client.remove_pending_request(future)
                    if attempt == attempts - 1:
                        raise
                    continue
                return future.result()
            raise AssertionError("unreachable")
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, **values: Any) -> list[Any]:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]
        )
        return list(self.call(SetParameters, f"/{node_name}/set_parameters", request).results)

    def get_parameters(self, node_name: str, *names: str) -> list[Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        reply = self.call(GetParameters, f"/{node_name}/get_parameters", GetParameters.Request(names=list(names)))
        return [parameter_value_to_python(value) for value in reply.values]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
