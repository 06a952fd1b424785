"""Lockstep rate of the two nodes against a bare two-process rclpy round trip, in the same run.

Baseline: one process publishes a JointState, a second process echoes it
back, the first publishes the next one when the echo arrives (both with a
SingleThreadedExecutor, reliable QoS depth 10, as the nodes use). The nodes:
fjr_plant_sim in lockstep with fjr_controller on config/paper.yaml; the sim
reports simulated periods per wall-clock second from its first state to its
last command. Prints both rates and their ratio.

    .venv/bin/python bench/lockstep_rate.py [--periods 5000] [--round-trips 5000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from node_run import run_controller_and_sim

from fjr_control.core.controller import FlexibleJointController
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

PREFIX = Path(sys.prefix)
CONFIG = PREFIX / "share" / "fjr_control" / "config" / "paper.yaml"

ECHO = """
import array, sys
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
extra = int(sys.argv[1])  # 1: also publish a 23-double record per reply, as the controller does
rclpy.init()
node = rclpy.create_node("bench_echo")
pub = node.create_publisher(JointState, "bench_reply", 10)
record_pub = node.create_publisher(Float64MultiArray, "bench_record", 10)
record = Float64MultiArray(data=array.array("d", [0.0] * 23))
def on_request(msg):
    pub.publish(msg)
    if extra:
        record_pub.publish(record)
node.create_subscription(JointState, "bench_request", on_request, 10)
executor = SingleThreadedExecutor()
executor.add_node(node)
try:
    executor.spin()
except BaseException:
    pass
"""

PING = """
import array, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
n, extra = int(sys.argv[1]), int(sys.argv[2])  # extra 1: also publish a clock and a 10-double record, as the sim does
rclpy.init()
node = rclpy.create_node("bench_ping")
pub = node.create_publisher(JointState, "bench_request", 10)
clock_pub = node.create_publisher(Clock, "bench_clock", 10)
record_pub = node.create_publisher(Float64MultiArray, "bench_truth", 10)
clock, record = Clock(), Float64MultiArray(data=array.array("d", [0.0] * 10))
msg = JointState(name=["link_joint", "motor_joint"])
msg.position = array.array("d", [0.0, 0.0]); msg.velocity = array.array("d", [0.0, 0.0])
msg.effort = array.array("d", [0.0, 0.0])
state = {"k": 0, "t0": None}
def on_reply(reply):
    if reply.header.stamp.nanosec != state["k"]:
        return
    state["k"] += 1
    if state["k"] == 1:
        state["t0"] = time.perf_counter()
    msg.header.stamp.nanosec = state["k"]
    pub.publish(msg)
    if extra:
        clock.clock = msg.header.stamp
        clock_pub.publish(clock)
        record_pub.publish(record)
sub = node.create_subscription(JointState, "bench_reply", on_reply, 10)
executor = SingleThreadedExecutor()
executor.add_node(node)
while pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0:
    executor.spin_once(timeout_sec=0.05)
last = time.monotonic()
pub.publish(msg)
while state["k"] <= n:
    executor.spin_once(timeout_sec=0.1)
    if time.monotonic() - last > 0.2 and state["k"] == 0:
        pub.publish(msg); last = time.monotonic()  # first message before matching completed
print((state["k"] - 1) / (time.perf_counter() - state["t0"]))
"""


def env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def bare_round_trip_rate(n: int, domain: int, workdir: Path, *, extra: bool = False) -> float:
    (workdir / "echo.py").write_text(ECHO)
    (workdir / "ping.py").write_text(PING)
    flag = str(int(extra))
    echo = subprocess.Popen([sys.executable, str(workdir / "echo.py"), flag], env=env(domain), start_new_session=True)
    try:
        out = subprocess.run(
            [sys.executable, str(workdir / "ping.py"), str(n), flag],
            env=env(domain),
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
        )
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        echo.terminate()
        echo.wait(timeout=10)


def lockstep_rate(periods: int, domain: int, *, executor: str = "") -> dict[str, float]:
    """The sim's periods per second; ``executor``: both nodes' executor parameter ('' = their default)."""
    node_args = ("-p", f"executor:={executor}") if executor else ()
    result: dict[str, float] = run_controller_and_sim(
        CONFIG, periods * 1.0e-4, env(domain), summary="lockstep: done at", timeout=600, node_args=node_args
    )
    return result


def critical_path_compute_us() -> tuple[float, float]:
    """In-process cost of one controller step and one plant period (paper.yaml), us: both lie on the round trip."""
    scenario = load_scenario(CONFIG)
    controller, rig = FlexibleJointController(scenario.controller), SimulatedRig(scenario.rig)
    x = np.array([0.1, 0.0, 0.1, 0.0])
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        controller.step(x, k * 1e-4, u_applied=0.0)
    step = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        rig.advance(0.0)
        rig.measure()
    plant = (time.perf_counter() - t0) / n * 1e6
    return step, plant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=5000)
    parser.add_argument("--round-trips", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--domain", type=int, default=90 + os.getpid() % 10)
    parser.add_argument(
        "--executors",
        default="events,single",
        help="lockstep variants: the nodes' executor parameter, comma-separated ('default': no parameter, "
        "for an install without it)",
    )
    args = parser.parse_args()
    executors = [e.strip() for e in args.executors.split(",") if e.strip()]
    rates: dict[str, list[float]] = {"bare": [], "extra": [], **{f"nodes {e}": [] for e in executors}}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        # Interleaved and repeated: the machine is shared, so its load drifts during the run.
        for _ in range(args.repeat):
            rates["bare"].append(bare_round_trip_rate(args.round_trips, args.domain, Path(tmp)))
            rates["extra"].append(bare_round_trip_rate(args.round_trips, args.domain, Path(tmp), extra=True))
            for executor in executors:
                rate = lockstep_rate(args.periods, args.domain, executor="" if executor == "default" else executor)
                rates[f"nodes {executor}"].append(float(rate["periods_per_s"]))
    med = {name: statistics.median(values) for name, values in rates.items()}
    for name, what in (
        ("bare", "bare rclpy round trip, 2 processes (SingleThreadedExecutor)"),
        ("extra", "same plus the nodes' extra publishes (clock, 2 records)"),
        *(
            (f"nodes {e}", f"lockstep sim + controller, paper.yaml, {args.periods} periods, executor {e}")
            for e in executors
        ),
    ):
        runs = ", ".join(f"{v:.0f}" for v in rates[name])
        print(f"{what:72s} median {med[name]:6.0f} /s  (runs: {runs})")
    step_us, plant_us = critical_path_compute_us()
    expected = 1.0 / (1.0 / med["bare"] + (step_us + plant_us) * 1e-6)
    print(
        f"on the round trip besides transport: controller step {step_us:.0f} us + plant period {plant_us:.0f} us "
        f"-> bare round trip + that compute: {expected:.0f} /s ({expected / med['bare']:.2f} of bare)"
    )
    for executor in executors:
        ratios = ", ".join(f"{n / b:.2f}" for n, b in zip(rates[f"nodes {executor}"], rates["bare"], strict=True))
        print(
            f"ratio lockstep ({executor}) / bare round trip: {med[f'nodes {executor}'] / med['bare']:.2f} "
            f"(per repeat: {ratios})"
        )
    print(
        f"extra publishes alone: {med['extra'] / med['bare']:.2f}  (total {time.perf_counter() - t0:.0f} s, "
        f"load average at the end {os.getloadavg()[0]:.2f})"
    )


if __name__ == "__main__":
    main()
