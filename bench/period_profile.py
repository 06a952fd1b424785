"""Where a period's time goes, in both callbacks: the controller's state callback and the sim's command callback.

Both nodes run in this process on config/paper.yaml; a second process subscribes to every topic
they publish (as the other node and a recorder do), so each publish goes to a matched reader over
DDS. Each callback is fed directly, as the executor would after a take, and its parts are timed by
wrapping them (the wrappers' own cost, ~0.3 us a part, is in the figures):

- take: what the executor's take does before the callback: deserialise the message object from
  its CDR (rclpy's C deserializer) for a message subscription, nothing for ``raw=True``;
- decode: our own CDR decode inside the callback (raw subscriptions only);
- step / plant: the controller's step (the law of core/law.py, timed apart) / the rig's period;
- publish <topic>: rclpy's publish, serialisation and the DDS write included;
- rest: the callback's own logic (checks, stamp rules, packing).

A second table: the executor's dispatch per message (spin_once with a message waiting, less the
callback), for a message and a raw subscription, with the SingleThreadedExecutor and rclpy's
EventsExecutor.

    .venv/bin/python bench/period_profile.py [--periods 5000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from fjr_control import wire
from fjr_control.ros.controller_node import ControllerNode
from fjr_control.scenario import load_scenario
from fjr_plant_sim.node import PlantSimNode
from fjr_plant_sim.rig import SimulatedRig

PREFIX = Path(sys.prefix)
CONFIG = PREFIX / "share" / "fjr_control" / "config" / "paper.yaml"

SINK = """
import sys, rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("bench_sink")
for topic, kind in (("joint_states", JointState), ("joint_commands", JointState),
                    ("fjr_controller/state", Float64MultiArray), ("fjr_plant_sim/ground_truth", Float64MultiArray),
                    ("clock", Clock)):
    node.create_subscription(kind, topic, lambda m: None, 10, raw=True)
executor = SingleThreadedExecutor(); executor.add_node(node)
print("ready", flush=True)
try:
    executor.spin()
except BaseException:
    pass
"""


class Parts:
    """Accumulated seconds per named part, and the number of periods."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.periods = 0

    def wrap(self, name: str, function: Callable[..., Any]) -> Callable[..., Any]:
        seconds, clock = self.seconds, time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return function(*args, **kwargs)
            finally:
                seconds[name] += clock() - t0

        return timed

    def us(self) -> dict[str, float]:
        return {name: s / self.periods * 1e6 for name, s in self.seconds.items()}


def joint_state_cdr(sec: int, nanosec: int, names: list[str], **values: tuple[float, ...]) -> bytes:
    """A JointState's CDR by rclpy (so the script also measures an install without wire's codec)."""
    msg = JointState(name=names, **{k: [float(v) for v in vs] for k, vs in values.items()})
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    raw: bytes = serialize_message(msg)
    return raw


def wait_matched(executor: Any, condition: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError(f"not matched within {timeout} s: {what}")
        executor.spin_once(timeout_sec=0.05)


def profile_controller(periods: int) -> dict[str, float]:
    node = ControllerNode()
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    wait_matched(
        executor,
        lambda: node._command_pub.get_subscription_count() > 0 and node._state_pub.get_subscription_count() > 0,
        "controller's publishers",
    )
    parts = Parts()
    controller = node.controller
    law = controller.law
    law.propose = parts.wrap("  of which law.propose (core/law.py)", law.propose)
    law.commit = parts.wrap("  of which law.commit (core/law.py)", law.commit)
    object.__setattr__(
        controller.bounds, "check", parts.wrap("  of which bounds.check (core/safety.py)", controller.bounds.check)
    )
    controller.check_state = parts.wrap("  of which check_state (node's call + step's)", controller.check_state)
    controller.step = parts.wrap("step (core/controller.py)", controller.step)
    for name, pub in (("publish joint_commands", node._command_pub), ("publish fjr_controller/state", node._state_pub)):
        pub.publish = parts.wrap(name, pub.publish)
    raw_sub = bool(getattr(node._state_sub, "raw", False))
    rig = SimulatedRig(load_scenario(CONFIG).rig)
    names = [wire.LINK_JOINT, wire.MOTOR_JOINT]
    callback = node._state_sub.callback
    total = 0.0
    for k in range(periods):
        y = rig.measure()
        sec, nanosec = wire.ns_stamp(k * 100_000)
        raw = joint_state_cdr(sec, nanosec, names, position=(y[0], y[2]), velocity=(y[1], y[3]), effort=(0.0, 0.0))
        total += take_and_call(callback, raw, raw_sub=raw_sub, parts=parts)
        rig.advance(node.handler.last_effort if raw_sub else node._command.effort[0])
    parts.periods = periods
    result = parts.us()
    result["total"] = total / periods * 1e6
    node.destroy_node()
    return result


def take_and_call(callback: Any, raw: bytes, *, raw_sub: bool, parts: Parts) -> float:
    """One message through a node's callback as the executor would hand it over; s it took.

    A message-object subscription pays rclpy's deserialisation first (counted as its own part).
    """
    t0 = time.perf_counter()
    if raw_sub:
        message: Any = raw
    else:
        message = deserialize_message(raw, JointState)
        parts.seconds["take (deserialise a message object)"] += time.perf_counter() - t0
    callback(message)
    return time.perf_counter() - t0


def profile_sim(periods: int) -> dict[str, float]:
    node = PlantSimNode()
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    pubs = (
        ("publish joint_states", node._state_pub),
        ("publish ground_truth", node._truth_pub),
        ("publish clock", node._clock_pub),
    )
    wait_matched(executor, lambda: all(p.get_subscription_count() > 0 for _, p in pubs), "sim's publishers")
    parts = Parts()
    node.rig.advance = parts.wrap("plant period (rig.advance)", node.rig.advance)
    node.rig.measure = parts.wrap("measure (rig.measure)", node.rig.measure)
    for name, pub in pubs:
        pub.publish = parts.wrap(name, pub.publish)
    raw_sub = bool(getattr(node._commands, "raw", False))
    callback = node._commands.callback
    node.pacer.started = True
    node.pacer.started_at = time.monotonic()
    node._publish_state(node._sim_stamp())
    total = 0.0
    for _ in range(periods):
        sec, nanosec = wire.ns_stamp(node.pacer.pending_ns)
        raw = joint_state_cdr(sec, nanosec, [wire.MOTOR_JOINT], effort=(0.01,))
        total += take_and_call(callback, raw, raw_sub=raw_sub, parts=parts)
    parts.periods = periods
    result = parts.us()
    result["total"] = total / periods * 1e6
    if node.counts["commands"] < periods:
        raise RuntimeError(f"the sim advanced on {node.counts['commands']} of {periods} commands: {node.counts}")
    node.destroy_node()
    return result


def dispatch_us(executor_kind: str, *, raw: bool, messages: int = 2000) -> float:
    """spin_once with a message already waiting, less the callback (which only counts): executor + take, us."""
    node = rclpy.create_node(f"bench_dispatch_{executor_kind}_{int(raw)}")
    got = [0]
    node.create_subscription(JointState, "bench_dispatch", lambda m: got.__setitem__(0, got[0] + 1), messages, raw=raw)
    pub = node.create_publisher(JointState, "bench_dispatch", messages)
    if executor_kind == "events":
        executor: Any = EventsExecutor()
    else:
        executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    wait_matched(executor, lambda: pub.get_subscription_count() > 0, "dispatch topic")
    raw_msg = joint_state_cdr(1, 2, ["link_joint", "motor_joint"], position=(0.1, 0.2), velocity=(0.3, 0.4))
    # Publish in batches the reader's queue holds, then time the spins that take them.
    spent, taken = 0.0, 0
    batch = min(messages, 500)
    while taken < messages:
        start = got[0]
        for _ in range(batch):
            pub.publish(raw_msg)
        deadline = time.monotonic() + 10.0
        t0 = time.perf_counter()
        while got[0] < start + batch and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.0)
        spent += time.perf_counter() - t0
        taken += got[0] - start
        if got[0] < start + batch:
            raise RuntimeError(f"{executor_kind}: {start + batch - got[0]} of {batch} messages never came")
    executor.shutdown()
    node.destroy_node()
    return spent / taken * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--domain", type=int, default=70 + os.getpid() % 10)
    parser.add_argument("--no-events", action="store_true", help="skip the EventsExecutor dispatch figures")
    args = parser.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    sink = subprocess.Popen(
        [sys.executable, "-c", SINK], env=dict(os.environ), stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert sink.stdout is not None and sink.stdout.readline().strip() == "ready"
        runs: dict[str, list[dict[str, float]]] = defaultdict(list)
        for _ in range(args.repeat):
            for name, profile, node_name in (
                ("controller", profile_controller, "fjr_controller"),
                ("sim", profile_sim, "fjr_plant_sim"),
            ):
                rclpy.init(args=["--ros-args", "-r", f"__node:={node_name}", "--params-file", str(CONFIG)])
                try:
                    runs[name].append(profile(args.periods))
                finally:
                    rclpy.try_shutdown()
            rclpy.init()
            try:
                kinds = ["single"] + ([] if args.no_events else ["events"])
                for kind in kinds:
                    for raw in (False, True):
                        runs["dispatch"].append({f"{kind} {'raw' if raw else 'message'}": dispatch_us(kind, raw=raw)})
            finally:
                rclpy.try_shutdown()
    finally:
        sink.terminate()
        sink.wait(timeout=10)
    for name in ("controller", "sim"):
        print(f"\n{name} callback, us per period (median of {args.repeat} runs of {args.periods}; runs in brackets)")
        keys = [k for k in runs[name][0] if k != "total"] + ["total"]
        for key in keys:
            values = [r.get(key, 0.0) for r in runs[name]]
            print(f"  {key:40s} {statistics.median(values):8.1f}   [{', '.join(f'{v:.1f}' for v in values)}]")
        parts = sum(statistics.median([r.get(k, 0.0) for r in runs[name]]) for k in keys[:-1] if not k.startswith("  "))
        rest = statistics.median([r["total"] for r in runs[name]]) - parts
        print(f"  {'rest (checks, stamps, packing)':40s} {rest:8.1f}")
    print("\nexecutor dispatch + take per message, us (spin_once with a message waiting; median [runs])")
    merged: dict[str, list[float]] = defaultdict(list)
    for row in runs["dispatch"]:
        for key, value in row.items():
            merged[key].append(value)
    for key, values in merged.items():
        print(f"  {key:40s} {statistics.median(values):8.1f}   [{', '.join(f'{v:.1f}' for v in values)}]")
    print(f"\nload average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
