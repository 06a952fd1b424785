"""``fjr demo``: the report's experiment end to end over real ROS 2 topics.

For each control mode (the adaptive law, then the PI baseline) it starts
fjr_recorder, fjr_controller and fjr_plant_sim (lockstep) as separate
processes, as ``ros2 run`` would, in one ROS domain on localhost; follows
the simulated clock for progress; stops everything cleanly when the sim has
run its duration; then analyses both bags.
"""

from __future__ import annotations

import os
import random
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from fjr_control import topics
from fjr_control.core.errors import FjrError
from fjr_control.supervisor import ManagedProcess, find_executable

RECORDED = (topics.JOINT_STATES, topics.JOINT_COMMANDS, topics.CONTROLLER_STATE, topics.GROUND_TRUTH)


class DemoError(FjrError):
    """A demo run could not be completed."""


@dataclass
class RunRecord:
    mode: str
    bag: Path
    wall_time: float
    states_seen: int
    commands_seen: int
    logs: dict[str, Path] = field(default_factory=dict)


class Watcher:
    """An rclpy node of the demo: follows clock, states and commands; answers graph questions."""

    def __init__(self, context: Context) -> None:
        self.node = Node("fjr_demo", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE)  # type: ignore[no-untyped-call]
        self.reset()
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, 10)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_state, reliable)
        self.node.create_subscription(JointState, topics.JOINT_COMMANDS, self._on_command, reliable)

    def reset(self) -> None:
        self.sim_time = 0.0
        self.states = 0
        self.commands = 0
        self.last_command_ns = -1

    def _on_clock(self, msg: Clock) -> None:
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_state(self, msg: JointState) -> None:
        self.states += 1

    def _on_command(self, msg: JointState) -> None:
        self.commands += 1
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.last_command_ns = max(self.last_command_ns, stamp_ns)

    def subscribed(self, topic: str, count: int = 1) -> bool:
        # The watcher's own subscriptions are not counted: it subscribes to other topics or is subtracted.
        own = 1 if topic in (topics.JOINT_STATES, topics.JOINT_COMMANDS, topics.CLOCK) else 0
        return self.node.count_subscribers(topic) - own >= count

    def spin_until(
        self,
        condition: Callable[[], bool],
        *,
        timeout: float,
        what: str,
        tick: Callable[[], None] | None = None,
        alive: Callable[[], None] | None = None,
    ) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise DemoError(f"timed out after {timeout:g} s waiting for {what}")
            if alive is not None:
                alive()
            self.executor.spin_once(timeout_sec=0.05)
            if tick is not None:
                tick()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()  # type: ignore[no-untyped-call]


class Progress:
    """One line per run: simulated time against the total, redrawn in place on a terminal."""

    def __init__(self, label: str, total: float, stream: TextIO) -> None:
        self.label, self.total, self.stream = label, total, stream
        self.tty = stream.isatty()
        self.started = time.monotonic()
        self._last_draw = 0.0
        self._last_decile = -1

    def update(self, sim_time: float, *, final: bool = False) -> None:
        fraction = min(1.0, sim_time / self.total) if self.total > 0 else 1.0
        wall = time.monotonic() - self.started
        text = (
            f"  {self.label:5s} t = {sim_time:6.3f} / {self.total:g} s  {100 * fraction:5.1f} %  ({wall:5.1f} s wall)"
        )
        if self.tty:
            now = time.monotonic()
            if final or now - self._last_draw > 0.2:
                self.stream.write("\r" + text + ("\n" if final else ""))
                self.stream.flush()
                self._last_draw = now
        else:
            decile = int(fraction * 10)
            if decile > self._last_decile or final:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()


@dataclass(frozen=True, kw_only=True)
class DemoOptions:
    scenario: Path
    output: Path
    duration: float  # s of simulated time per run
    period: float  # s, the sim's control period (for the stamp of the last state)
    storage: str = "sqlite3"
    domain_id: int | None = None
    modes: tuple[str, ...] = ("asmc", "pi")
    run_timeout: float = 600.0  # s of wall time per run before the demo gives up
    stream: TextIO = sys.stdout


def pick_domain() -> int:
    """A domain id for the demo's nodes: ROS_DOMAIN_ID if set, else a random one in 120..219."""
    configured = os.environ.get("ROS_DOMAIN_ID")
    if configured:
        return int(configured)
    return random.randint(120, 219)


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


def _check_alive(processes: dict[str, ManagedProcess], *, except_for: tuple[str, ...] = ()) -> Callable[[], None]:
    def check() -> None:
        for name, process in processes.items():
            if name not in except_for and not process.running():
                tail = process.output.strip().splitlines()[-3:]
                raise DemoError(f"{name} exited with {process.process.returncode}: {' | '.join(tail)}")

    return check


def run_mode(mode: str, options: DemoOptions, watcher: Watcher, domain: int) -> RunRecord:
    """One lockstep run of ``mode``: recorder, controller, sim; returns where its bag is."""
    bag = options.output / "bags" / mode
    log_dir = options.output / "logs"
    env = _env(domain)
    scenario = str(options.scenario)
    watcher.reset()
    processes: dict[str, ManagedProcess] = {}

    def start(name: str, *args: str) -> ManagedProcess:
        process = ManagedProcess(name, [str(find_executable(name)), "--ros-args", *args], env=env, log_dir=log_dir)
        processes[name] = process
        return process

    started = time.monotonic()
    try:
        start("fjr_recorder", "-p", f"output:={bag}", "-p", f"storage:={options.storage}", "-p", "use_sim_time:=true")
        alive = _check_alive(processes)
        watcher.spin_until(
            lambda: all(watcher.subscribed(t) for t in RECORDED),
            timeout=60.0,
            what="fjr_recorder to subscribe",
            alive=alive,
        )
        start("fjr_controller", "--params-file", scenario, "-p", f"control_mode:={mode}", "-p", "use_sim_time:=true")
        watcher.spin_until(
            lambda: watcher.subscribed(topics.JOINT_STATES, 2),
            timeout=60.0,
            what="fjr_controller to subscribe",
            alive=alive,
        )
        sim = start(
            "fjr_plant_sim", "--params-file", scenario, "-p", f"duration:={options.duration}", "-p", "mode:=lockstep",
            # Recorder, controller and this watcher: the first state must reach all three.
            "-p", "start_subscribers:=3",
        )  # fmt: skip
        progress = Progress(mode, options.duration, options.stream)
        watcher.spin_until(
            lambda: not sim.running(),
            timeout=options.run_timeout,
            what=f"the {mode} run to finish",
            tick=lambda: progress.update(watcher.sim_time),
            alive=_check_alive(processes, except_for=("fjr_plant_sim",)),
        )
        if sim.process.returncode != 0:
            raise DemoError(f"fjr_plant_sim failed ({sim.process.returncode}): {sim.output.strip().splitlines()[-1:]}")
        # Everything the sim published reaches the recorder before it is stopped: the watcher
        # receives the same reliable topics, so once it has the last command the recorder has too.
        final_ns = round(options.duration / options.period) * round(options.period * 1e9)
        try:
            watcher.spin_until(lambda: watcher.last_command_ns >= final_ns, timeout=30.0, what="the last command")
        except DemoError:
            options.stream.write("  (the demo's watcher did not see the last command; the bag is checked below)\n")
        progress.update(options.duration, final=True)
    finally:
        for name in ("fjr_recorder", "fjr_controller", "fjr_plant_sim"):
            if name in processes:
                processes[name].stop(signal.SIGINT, timeout=30.0)
    return RunRecord(
        mode,
        bag,
        time.monotonic() - started,
        watcher.states,
        watcher.commands,
        {name: p.log_path for name, p in processes.items()},
    )


def run_demo(options: DemoOptions) -> list[RunRecord]:
    """Every mode of ``options`` in turn, in one ROS domain on localhost."""
    domain = options.domain_id if options.domain_id is not None else pick_domain()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    options.stream.write(f"fjr demo: ROS_DOMAIN_ID={domain}, localhost only; output in {options.output}\n")
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    watcher = Watcher(context)
    try:
        return [run_mode(mode, options, watcher, domain) for mode in options.modes]
    finally:
        watcher.close()
        context.try_shutdown()
