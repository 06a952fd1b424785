"""Lockstep rate of the two nodes against a bare two-process rclpy round trip, in the same run.

Baseline: one process publishes a JointState, a second process echoes it
back, the first publishes the next one when the echo arrives (both with a
SingleThreadedExecutor, reliable QoS depth 10, as the nodes use). The nodes:
fjr_plant_sim in lockstep with fjr_controller on config/paper.yaml; the sim
reports simulated periods per wall-clock second from its first state to its
last command. Prints both rates and their ratio.

    .venv/bin/python bench/lockstep_rate.py [--periods 5000] [--round-trips 5000]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PREFIX = Path(sys.prefix)
CONFIG = PREFIX / "share" / "fjr_control" / "config" / "paper.yaml"

ECHO = """
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_echo")
pub = node.create_publisher(JointState, "bench_reply", 10)
node.create_subscription(JointState, "bench_request", pub.publish, 10)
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
n = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node("bench_ping")
pub = node.create_publisher(JointState, "bench_request", 10)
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


def bare_round_trip_rate(n: int, domain: int, workdir: Path) -> float:
    (workdir / "echo.py").write_text(ECHO)
    (workdir / "ping.py").write_text(PING)
    echo = subprocess.Popen([sys.executable, str(workdir / "echo.py")], env=env(domain), start_new_session=True)
    try:
        out = subprocess.run(
            [sys.executable, str(workdir / "ping.py"), str(n)],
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


def lockstep_rate(periods: int, domain: int) -> dict[str, float]:
    lib = PREFIX / "lib" / "fjr_control"
    args = ["--ros-args", "--params-file", str(CONFIG)]
    controller = subprocess.Popen(
        [str(lib / "fjr_controller"), *args],
        env=env(domain),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        duration = periods * 1.0e-4
        out = subprocess.run(
            [str(lib / "fjr_plant_sim"), *args, "-p", f"duration:={duration!r}"],
            env=env(domain),
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
    finally:
        controller.terminate()
        controller.wait(timeout=10)
    match = re.search(r"lockstep: done at .*?; (\{.*\})", out.stdout + out.stderr)
    if not match:
        raise RuntimeError(f"no summary in the sim's output:\n{out.stdout}{out.stderr}")
    result: dict[str, float] = json.loads(match.group(1))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=5000)
    parser.add_argument("--round-trips", type=int, default=5000)
    parser.add_argument("--domain", type=int, default=90 + os.getpid() % 10)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        bare = bare_round_trip_rate(args.round_trips, args.domain, Path(tmp))
        nodes = lockstep_rate(args.periods, args.domain)
        bare_after = bare_round_trip_rate(args.round_trips, args.domain, Path(tmp))
    rate = float(nodes["periods_per_s"])
    baseline = 0.5 * (bare + bare_after)
    print(f"bare rclpy round trip (2 processes): {bare:.0f} /s before, {bare_after:.0f} /s after")
    print(f"lockstep fjr_plant_sim + fjr_controller: {rate:.0f} periods/s ({args.periods} periods, paper.yaml)")
    print(f"ratio lockstep / bare round trip: {rate / baseline:.2f}  (total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
