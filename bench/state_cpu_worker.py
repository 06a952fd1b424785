"""bench/state_cpu.py's worker: one scenario's controller node in closed loop, CPU per state as JSON.

Run by bench/state_cpu.py with ROS_DOMAIN_ID set and, for the old code, PYTHONPATH pointing at an
exported tree that shadows the installed package (everything imported here is the tree's).

    python bench/state_cpu_worker.py CONFIG STATES [--parts]
"""

from __future__ import annotations

import gc
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy

from fjr_control import wire
from fjr_control.ros import process
from fjr_control.ros.controller_node import ControllerNode
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

JITTER = 50e-6  # s, at least: a wall-clock rig's stamps jitter


class Parts:
    """Thread CPU ns per named part, by wrapping callables (~0.3 us a call of its own)."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = defaultdict(int)

    def wrap(self, name: str, function: Callable[..., Any]) -> Callable[..., Any]:
        ns, clock = self.ns, time.thread_time_ns

        def inner(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return function(*args, **kwargs)
            finally:
                ns[name] += clock() - t0

        return inner

    def instrument(self, node: ControllerNode) -> None:
        controller = node.controller
        assert controller is not None and node._command_pub is not None and node._record_gate is not None
        node._states.read = self.wrap("decode joint_states (wire.JointStateReader)", node._states.read)  # type: ignore[method-assign]
        node.handler.on_state = self.wrap("handler.on_state (core/handler.py)", node.handler.on_state)  # type: ignore[method-assign]
        controller.step = self.wrap("  of which controller.step", controller.step)  # type: ignore[method-assign]
        if controller.estimator is not None:
            est = controller.estimator
            est.propose = self.wrap("    of which estimator.propose", est.propose)  # type: ignore[method-assign]
        node._command_pub.publish = self.wrap("publish joint_commands", node._command_pub.publish)  # type: ignore[method-assign]
        node._record_gate.open = self.wrap("record gate (no reader)", node._record_gate.open)  # type: ignore[method-assign]
        node.diagnostics.after_state = self.wrap("diagnostics (a report a second)", node.diagnostics.after_state)  # type: ignore[method-assign]


class GcPauses:
    """The collections of each generation while installed: their wall time and their thread CPU time."""

    def __init__(self) -> None:
        self.pauses: dict[int, list[tuple[float, float]]] = defaultdict(list)
        self._started = (0.0, 0)

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._started = (time.perf_counter(), time.thread_time_ns())
        else:
            wall, cpu = time.perf_counter() - self._started[0], (time.thread_time_ns() - self._started[1]) * 1e-9
            self.pauses[info["generation"]].append((wall, cpu))

    def summary(self) -> dict[str, tuple[int, float, float, float, float]]:
        """generation: (collections, wall us in all, longest wall us, thread us in all, longest thread us)."""
        out = {}
        for g, v in self.pauses.items():
            wall, cpu = [p[0] for p in v], [p[1] for p in v]
            out[str(g)] = (len(v), sum(wall) * 1e6, max(wall) * 1e6, sum(cpu) * 1e6, max(cpu) * 1e6)
        return out


def echo_callback(node: ControllerNode) -> Callable[[bytes], None]:
    """bench/echo_node.py's callback on the node's own command publisher (the same reader gets it)."""
    reader = wire.JointStateReader()
    command = wire.JointStateWriter([wire.MOTOR_JOINT], position=0, velocity=0, effort=1)
    assert node._command_pub is not None
    publish = node._command_pub.publish

    def answer(raw: bytes) -> None:
        state = reader.read(raw)
        publish(command.pack(state.sec, state.nanosec, (0.0,)))

    return answer


def closed_loop(
    node: ControllerNode, config: str, states: int, respond: Callable[[bytes], None], effort: Callable[[], float]
) -> tuple[list[int], list[int]]:
    """``states`` states of the file's rig through ``respond``; (thread ns, process ns) of each."""
    rig_config = load_scenario(config).rig
    rig = SimulatedRig(replace(rig_config, stamp_jitter=max(rig_config.stamp_jitter, JITTER), seed=1))
    every = max(1, round(1.0 / rig_config.period))  # states between diagnostics reports: once a second
    joints = wire.JointMap(link_joint=wire.LINK_JOINT, motor_joint=wire.MOTOR_JOINT)
    writer = joints.state_writer()
    thread_ns, process_ns = [], []
    for k in range(states):
        y = rig.measure()
        ns = rig.time_ns
        raw = writer.pack(ns // 1_000_000_000, ns % 1_000_000_000, joints.state_values(y, rig.applied_effort))
        if k and k % every == 0:
            node.diagnostics._due = True
        p0, t0 = time.process_time_ns(), time.thread_time_ns()
        respond(raw)
        t1, p1 = time.thread_time_ns(), time.process_time_ns()
        thread_ns.append(t1 - t0)
        process_ns.append(p1 - p0)
        rig.advance(effort())
    return thread_ns, process_ns


def figures(thread_ns: list[int], process_ns: list[int]) -> dict[str, float]:
    """Per state, us: thread and process CPU at the median, their means, the thread's p99."""
    return {
        "thread": float(np.median(thread_ns)) / 1e3,
        "process": float(np.median(process_ns)) / 1e3,
        "thread_mean": float(np.mean(thread_ns)) / 1e3,
        "process_mean": float(np.mean(process_ns)) / 1e3,
        "thread_p99": float(np.percentile(thread_ns, 99)) / 1e3,
    }


def start(config: str) -> ControllerNode:
    """The file's controller node, active, with the rig's reader matched on joint_commands."""
    rclpy.init(args=["--ros-args", "--params-file", config, "-p", "autostart:=true"])
    node = ControllerNode()
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 30.0
    assert node._command_pub is not None
    while node._command_pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            raise RuntimeError("joint_commands: no reader matched within 30 s")
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(node)
    return node


def main(config: str, states: int, *, parts: bool) -> dict[str, Any]:
    node = start(config)
    echo = echo_callback(node)
    closed_loop(node, config, states, echo, lambda: 0.0)  # warms the echo's path and DDS
    freeze = getattr(process, "freeze_heap", None)  # the runtime's, where the code has it
    if freeze is not None:
        freeze()
    collector = getattr(node, "garbage_collector", None)  # as the runtime: the node runs the collections
    if collector is not None:
        collector.take_over()
    timed = Parts()
    if parts:
        timed.instrument(node)
    pauses = GcPauses()
    gc.callbacks.append(pauses)
    assert node._state_sub is not None
    controller = closed_loop(node, config, states, node._state_sub.callback, lambda: node.handler.last_effort)
    gc.callbacks.remove(pauses)
    gc.enable()  # the echo's run below as before
    if node.handler.steps < states - 1:
        raise RuntimeError(f"not every state was a step: {node.handler.counters()}")
    result: dict[str, Any] = {"controller": figures(*controller), "gc": pauses.summary(), "frozen": freeze is not None}
    result["parts"] = {name: ns / states / 1e3 for name, ns in timed.ns.items()}
    result["echo"] = figures(*closed_loop(node, config, states, echo, lambda: 0.0))
    node.destroy_node()
    rclpy.try_shutdown()
    return result


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]), parts="--parts" in sys.argv[3:])))
