"""The demo's runs: the report's experiment end to end over real ROS 2 topics.

For each control mode (the adaptive law, then the PI baseline) it starts
fjr_recorder, fjr_controller and fjr_plant_sim (lockstep) as separate
processes, as ``ros2 run`` would, in one ROS domain on localhost; follows
the latest command's stamp for progress; stops everything cleanly when the sim has
run its duration. report.py then analyses both bags.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import random
import signal
import sqlite3
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fjr_control import wire
from fjr_control.demo import MODES
from fjr_control.demo.check import check_bags, dds_check_line
from fjr_control.demo.errors import DemoError
from fjr_control.demo.offline import write_offline_bag
from fjr_control.ros.wire import qos_profile
from fjr_control.scenario import Scenario
from fjr_control.supervisor import ManagedProcess, find_executable


@dataclass
class RunRecord:
    mode: str
    bag: Path
    wall_time: float
    commands_seen: int  # looks of the watcher that found a command (a few a second, not every step)
    logs: dict[str, Path] = field(default_factory=dict)
    sim_states: int | None = None  # states the sim published, from its last log line (None: not found)


def sim_states_published(log: str) -> int | None:
    """The ``states`` count of the sim's ``lockstep: done at ...; {json}`` line, or None."""
    for line in reversed(log.splitlines()):
        _, sep, counts = line.partition("lockstep: done at ")
        if sep:
            try:
                return int(json.loads(counts[counts.index("{") :])["states"])
            except (ValueError, KeyError, TypeError):
                return None
    return None


class Watcher:
    """An rclpy node of the demo: the latest command's stamp, looked at a few times a second.

    It must stay off the run's per-step path: the six node processes of two runs already keep both
    cores of a small machine busy, and a reader that wakes Python for every one of 40000 steps
    (a clock subscription, a queue of commands) cost as much CPU as a node. So it takes only
    ``joint_commands``, as raw CDR into a keep-last-1 queue that Fast DDS overwrites between looks,
    and reads the stamp of what is there every ``POLL`` s: progress is the stamp of the latest
    command, and the end of a run is the command that answers its last state. It does not read
    ``clock`` or ``joint_states``: the sim waits for the recorder and the controller only.
    ``commands`` counts the looks that found a command, not every step.
    """

    POLL = 0.1  # s between looks at the latest command

    def __init__(self, context: Context, *, name: str = "fjr_demo") -> None:
        self.node = Node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.commands = 0
        self.last_command_ns = -1
        self._commands_read = wire.JointStateReader()
        latest = qos_profile(wire.Qos(depth=1))  # reliable: the last command is not lost; one deep: no backlog
        self.node.create_subscription(JointState, wire.JOINT_COMMANDS, self._on_command, latest, raw=True)

    @property
    def sim_time(self) -> float:
        """s, the stamp of the latest command seen (the run's simulated time, 0 before the first)."""
        return max(0.0, float(wire.ns_seconds(self.last_command_ns)))

    def _on_command(self, raw: bytes) -> None:
        self.commands += 1
        msg = self._commands_read.read(raw)
        self.last_command_ns = max(self.last_command_ns, wire.stamp_ns(msg.sec, msg.nanosec))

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
            time.sleep(self.POLL)  # not spin_once(POLL): that returns at the next command, 10000 times a second
            self.executor.spin_once(timeout_sec=0.0)  # the one command the queue holds, if any
            if tick is not None:
                tick()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()  # type: ignore[no-untyped-call]


class Progress:
    """Simulated time against the total for every run.

    On a terminal one line redrawn in place, else a line whenever a run passes another tenth.
    """

    def __init__(self, labels: tuple[str, ...], total: float, stream: TextIO) -> None:
        self.total, self.stream = total, stream
        self.times = dict.fromkeys(labels, 0.0)
        self.tty = stream.isatty()
        self.started = time.monotonic()
        self._lock = threading.Lock()
        self._last_draw = 0.0
        self._deciles = dict.fromkeys(labels, -1)

    def update(self, label: str, sim_time: float) -> None:
        with self._lock:
            self.times[label] = sim_time

    def _text(self) -> str:
        wall = time.monotonic() - self.started
        parts = [f"{label} t = {t:5.2f} / {self.total:g} s" for label, t in self.times.items()]
        return "  " + "   ".join(parts) + f"   ({wall:5.1f} s wall)"

    def draw(self, *, final: bool = False) -> None:
        with self._lock:
            if self.tty:
                now = time.monotonic()
                if final or now - self._last_draw > 0.2:
                    self.stream.write("\r" + self._text() + ("\n" if final else ""))
                    self._last_draw = now
            else:
                deciles = {k: int(10 * min(1.0, t / self.total)) for k, t in self.times.items()}
                if final or any(deciles[k] > self._deciles[k] for k in deciles):
                    self._deciles = deciles
                    self.stream.write(self._text() + "\n")
            self.stream.flush()


@dataclass(frozen=True, kw_only=True)
class DemoOptions:
    scenario: Path
    output: Path
    duration: float  # s of simulated time per run
    period: float  # s, the sim's control period (for the stamp of the last state)
    storage: str = "sqlite3"
    domain_ids: tuple[int, ...] = ()  # one per mode; default: pick_domain() and the ids after it
    modes: tuple[str, ...] = MODES
    joint_names: tuple[str, str] = (wire.LINK_JOINT, wire.MOTOR_JOINT)  # the sim's link and motor joints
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


def _check_alive(
    processes: dict[str, ManagedProcess], abort: threading.Event, *, except_for: tuple[str, ...] = ()
) -> Callable[[], None]:
    def check() -> None:
        if abort.is_set():
            raise DemoError("stopped because another run failed")
        for name, process in processes.items():
            if name not in except_for and not process.running():
                tail = process.output.strip().splitlines()[-3:]
                raise DemoError(f"{name} exited with {process.process.returncode}: {' | '.join(tail)}")

    return check


BAG_WAIT = 60.0  # s at most for the recorder to commit the run's last messages


def bag_counts(bag: Path) -> dict[str, int]:
    """Messages per topic committed so far in a sqlite3 bag the recorder is still writing ({} if unreadable)."""
    counts: dict[str, int] = {}
    for path in sorted(bag.glob("*.db3")):
        try:
            with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
                query = "SELECT topics.name, COUNT(*) FROM messages JOIN topics ON topics.id = messages.topic_id"
                for name, count in db.execute(query + " GROUP BY topics.name"):
                    counts[name] = counts.get(name, 0) + int(count)
        except sqlite3.Error:
            return {}
    return counts


def _wait_for_bag(
    bag: Path, states: int | None, options: DemoOptions, watcher: Watcher, *, alive: Callable[[], None]
) -> None:
    """Before the recorder is stopped: wait until its bag holds every run topic's last messages.

    The sim leaves once the recorder has acknowledged its states, but acknowledged is not yet in the
    bag: a recorder that fell behind under load, stopped at once, lost the run's last few hundred
    steps. It commits every ``split_period``, so the demo reads the committed counts (sqlite3 bags).
    """
    if states is None or options.storage != "sqlite3":
        return
    topics = ["/" + t.lstrip("/") for t in wire.RUN_TOPICS]
    try:
        watcher.spin_until(
            lambda: min(bag_counts(bag).get(t, 0) for t in topics) >= states,
            timeout=BAG_WAIT,
            what=f"{bag} to hold {states} messages on each of {', '.join(topics)}",
            alive=alive,
        )
    except DemoError as exc:
        options.stream.write(f"  ({exc}; the bag is checked below)\n")


def run_mode(
    mode: str, options: DemoOptions, watcher: Watcher, domain: int, *, progress: Progress, abort: threading.Event
) -> RunRecord:
    """One lockstep run of ``mode``: recorder, controller, sim; returns where its bag is."""
    bag = options.output / "bags" / mode
    log_dir = options.output / "logs"
    env = _env(domain)
    scenario = str(options.scenario)
    processes: dict[str, ManagedProcess] = {}

    def start(name: str, *args: str) -> ManagedProcess:
        process = ManagedProcess(name, [str(find_executable(name)), "--ros-args", *args], env=env, log_dir=log_dir)
        processes[name] = process
        return process

    started = time.monotonic()
    try:
        # The three at once, in no particular order: the recorded writers keep a transient-local
        # history (its first 10000 messages) that the recorder is sent when it matches them (wire.PUBLISH_QOS).
        link, motor = options.joint_names  # into the bag's metadata, as the offline bags have them
        start(
            "fjr_recorder", "-p", f"output:={bag}", "-p", f"storage:={options.storage}", "-p", "use_sim_time:=true",
            "-p", f"link_joint_name:={link}", "-p", f"motor_joint_name:={motor}",
        )  # fmt: skip
        # The controller without use_sim_time: its law runs on the states' stamps, never its own clock, and a
        # clock subscription would cost it one more message and Python callback every step.
        start("fjr_controller", "--params-file", scenario, "-p", f"control_mode:={mode}")
        sim = start(
            "fjr_plant_sim", "--params-file", scenario, "-p", f"duration:={options.duration}", "-p", "mode:=lockstep",
            # Recorder and controller: the first state goes out once both read it
            # (no resend of it for a reader that matched late).
            "-p", "start_subscribers:=2",
        )  # fmt: skip
        watcher.spin_until(
            lambda: not sim.running(),
            timeout=options.run_timeout,
            what=f"the {mode} run to finish",
            tick=lambda: progress.update(mode, watcher.sim_time),
            alive=_check_alive(processes, abort, except_for=("fjr_plant_sim",)),
        )
        if sim.process.returncode != 0:
            raise DemoError(f"fjr_plant_sim failed ({sim.process.returncode}): {sim.output.strip().splitlines()[-1:]}")
        # Everything the sim published reaches the recorder before it is stopped: the watcher
        # receives the same reliable topics, so once it has the last command the recorder has too.
        final_ns = round(options.duration / options.period) * wire.seconds_ns(options.period)
        try:
            watcher.spin_until(lambda: watcher.last_command_ns >= final_ns, timeout=30.0, what="the last command")
        except DemoError:
            options.stream.write("  (the demo's watcher did not see the last command; the bag is checked below)\n")
        alive = _check_alive(processes, abort, except_for=("fjr_plant_sim",))
        _wait_for_bag(bag, sim_states_published(sim.output), options, watcher, alive=alive)
        progress.update(mode, options.duration)
    finally:
        for name in ("fjr_recorder", "fjr_controller", "fjr_plant_sim"):
            if name in processes:
                processes[name].stop(signal.SIGINT, timeout=30.0)
    return RunRecord(
        mode,
        bag,
        time.monotonic() - started,
        watcher.commands,
        {name: p.log_path for name, p in processes.items()},
        sim_states_published(sim.output) if "fjr_plant_sim" in processes else None,
    )


def _run_in_domain(
    mode: str, domain: int, options: DemoOptions, progress: Progress, abort: threading.Event
) -> RunRecord:
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    watcher = Watcher(context, name=f"fjr_demo_{mode}")  # one name per node: rosout warns of a shared one
    try:
        return run_mode(mode, options, watcher, domain, progress=progress, abort=abort)
    finally:
        watcher.close()
        context.try_shutdown()


def run_demo(options: DemoOptions) -> list[RunRecord]:
    """Every mode of ``options`` at once, each in its own ROS domain on localhost.

    A lockstep run is a ping-pong between two processes, so it keeps about one
    core busy: two runs side by side use both cores of a small machine.
    """
    domains = list(options.domain_ids)
    if not domains:
        base = pick_domain()
        domains = [base + k for k in range(len(options.modes))]
    if len(domains) < len(options.modes):
        domains += [domains[-1] + k for k in range(1, len(options.modes) - len(domains) + 1)]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    where = ", ".join(f"{mode} on ROS_DOMAIN_ID={d}" for mode, d in zip(options.modes, domains, strict=False))
    options.stream.write(f"fjr demo: {where} (localhost only); output in {options.output}\n")
    progress = Progress(options.modes, options.duration, options.stream)
    abort = threading.Event()
    results: dict[str, RunRecord] = {}
    errors: list[BaseException] = []

    def worker(mode: str, domain: int) -> None:
        try:
            results[mode] = _run_in_domain(mode, domain, options, progress, abort)
        except BaseException as exc:
            errors.append(exc)
            abort.set()

    threads = [
        threading.Thread(target=worker, args=(mode, domain), name=f"fjr-demo-{mode}", daemon=True)
        for mode, domain in zip(options.modes, domains, strict=False)
    ]
    for thread in threads:
        thread.start()
    try:
        while any(thread.is_alive() for thread in threads):
            progress.draw()
            for thread in threads:
                thread.join(timeout=0.1)
    except KeyboardInterrupt:
        abort.set()
        for thread in threads:
            thread.join()
        raise
    progress.draw(final=True)
    if errors:
        first = next((e for e in errors if not (isinstance(e, DemoError) and "another run" in str(e))), errors[0])
        raise first
    return [results[mode] for mode in options.modes]


def run_offline_and_check(
    scenario: Scenario, options: DemoOptions, *, check_duration: float, check_modes: tuple[str, ...]
) -> tuple[list[RunRecord], dict[str, int]]:
    """Every mode by the offline loop (offline.py), and the first ``check_duration`` s of ``check_modes`` over DDS.

    The offline runs go in one process each (started first, by fork, before this process starts any
    thread or ROS context), side by side with the short runs over DDS (:func:`run_demo`, into
    ``output/dds-check``). Returns the offline runs' records and, per mode, the number of states of
    the DDS run that equal the offline bag (check.py); DdsCheckError if any differs.
    """
    stream = options.stream
    stream.write(
        f"fjr demo: {', '.join(options.modes)} by the offline closed loop, {options.duration:g} s each, "
        f"side by side; the first {check_duration:g} s of {', '.join(check_modes)} also over DDS as a check\n"
    )
    with ProcessPoolExecutor(len(options.modes), mp_context=multiprocessing.get_context("fork")) as pool:
        futures = {
            mode: pool.submit(
                write_offline_bag,
                scenario,
                control_mode=mode,
                duration=options.duration,
                bag=options.output / "bags" / mode,
                storage=options.storage,
            )
            for mode in options.modes
        }
        check = replace(options, output=options.output / "dds-check", duration=check_duration, modes=check_modes)
        try:
            dds_runs = run_demo(check)
        except BaseException:
            for future in futures.values():
                future.cancel()
            raise
        offline = {mode: future.result() for mode, future in futures.items()}
    for run in offline.values():
        stream.write(
            f"  {run.mode}: {run.states} steps by the offline loop in {run.wall_time:.1f} s "
            f"({run.cpu_time:.1f} s CPU)\n"
        )
    # The states the sim published (its last log line; lost ones it did not), else one per period.
    expected = round(check_duration / options.period) + 1
    checked = {
        run.mode: check_bags(
            run.bag, offline[run.mode].bag, states=expected if run.sim_states is None else run.sim_states
        )
        for run in dds_runs
    }
    stream.write(dds_check_line(checked) + "\n")
    records = [RunRecord(run.mode, run.bag, run.wall_time, 0, {}, run.states) for run in offline.values()]
    return records, checked
