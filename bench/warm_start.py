"""Warm start over DDS: RMS tracking error over [1, 2] s of a cold run and of the warm run after it.

config/rig_1khz_model_error.yaml in lockstep, fjr_controller with ``estimates_file``. Each pair:
a cold run of ``--teach`` s (no file yet; the controller writes the file at its shutdown), then a
warm run that loads it. ``--teach 4`` ends the teaching run at the scenario's load step (t = 4 s), so
what is learnt is the plant the next run starts on. The error is the true one (the sim's ground-truth
x1 against the reference at rig time), as fjr simulate reports it; the controller's measured e
(quantised to the 4096-count encoder, one period late) is printed beside it.

    .venv/bin/python bench/warm_start.py [--pairs 3] [--teach 4.0]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fjr_control.core.controller import FlexibleJointController
from fjr_control.scenario import load_scenario
from fjr_control.supervisor import ManagedProcess, find_executable
from fjr_control.wire import CONTROLLER_STATE, GROUND_TRUTH, JOINT_STATES, Layout

CONFIG = Path(sys.prefix) / "share" / "fjr_control" / "config" / "rig_1khz_model_error.yaml"
WINDOW = (1.0, 2.0)


def one_run(context, domain: int, estimates: Path, teach: float, log_dir: Path) -> tuple[float, float]:
    """(true RMS error, measured RMS error) over WINDOW of one lockstep run."""
    node = rclpy.create_node("bench_warm_start", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    records: list[Float64MultiArray] = []
    truth: list[Float64MultiArray] = []
    node.create_subscription(Float64MultiArray, CONTROLLER_STATE, records.append, qos)
    node.create_subscription(Float64MultiArray, GROUND_TRUTH, truth.append, qos)
    node.create_subscription(JointState, JOINT_STATES, lambda msg: None, qos)  # one of the sim's 2 subscribers
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    args = ["--ros-args", "--params-file", str(CONFIG)]
    controller = ManagedProcess(
        "fjr_controller",
        [str(find_executable("fjr_controller")), *args, "-p", f"estimates_file:={estimates}"],
        env=env,
        log_dir=log_dir,
    )
    sim = None
    try:
        sim = ManagedProcess(
            "fjr_plant_sim",
            [str(find_executable("fjr_plant_sim")), *args, "-p", f"duration:={teach!r}", "-p", "start_subscribers:=2"],
            env=env,
            log_dir=log_dir,
        )
        deadline = time.monotonic() + 300.0
        while sim.running() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 5.0
        final = round(teach * 1000)
        while len(records) < final and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if sim is not None:
            sim.stop(signal.SIGINT, timeout=30.0)
        controller.stop(signal.SIGINT, timeout=30.0)  # its shutdown writes the learnt state
        executor.shutdown()
        node.destroy_node()
    rows = [Layout.unpack(m.layout.dim[0].label, m.data) for m in records]
    measured = np.array([r["e"] for r in rows if WINDOW[0] <= r["t"] <= WINDOW[1]])
    # The reference's start (t = 0), from any record: a reader that matched late misses the first ones.
    epoch = rows[0]["stamp_sec"] + rows[0]["stamp_nanosec"] * 1e-9 - rows[0]["t"]
    reference = FlexibleJointController(load_scenario(CONFIG).controller)
    reference.step(np.zeros(4), epoch)  # the sim starts at rest at 0: the reference starts there
    errors = []
    for m in truth:
        g = Layout.unpack(m.layout.dim[0].label, m.data)
        stamp = g["stamp_sec"] + g["stamp_nanosec"] * 1e-9
        if WINDOW[0] <= stamp - epoch <= WINDOW[1]:
            errors.append(g["x1"] - reference.reference_at(stamp))
    true = np.array(errors)
    return float(np.sqrt(np.mean(true**2))), float(np.sqrt(np.mean(measured**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--teach", type=float, default=4.0, help="length of each run (s of simulated time)")
    parser.add_argument("--domain", type=int, default=80 + os.getpid() % 10)
    args = parser.parse_args()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain)
    ratios = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(args.pairs):
                estimates = Path(tmp) / f"learnt_{k}.json"
                cold = one_run(context, args.domain, estimates, args.teach, Path(tmp))
                if not estimates.exists():
                    raise SystemExit(f"the cold run wrote no {estimates}; see {tmp}")
                warm = one_run(context, args.domain, estimates, args.teach, Path(tmp))
                ratios.append(warm[0] / cold[0])
                print(
                    f"pair {k + 1}: RMS e over [1, 2] s  cold {cold[0] * 1e3:.4f} mrad (measured {cold[1] * 1e3:.4f}),"
                    f"  warm {warm[0] * 1e3:.4f} mrad (measured {warm[1] * 1e3:.4f}),  warm/cold {ratios[-1]:.4f}"
                )
    finally:
        context.try_shutdown()
    print(f"warm/cold: median {statistics.median(ratios):.4f}, range {min(ratios):.4f} .. {max(ratios):.4f}")


if __name__ == "__main__":
    main()
