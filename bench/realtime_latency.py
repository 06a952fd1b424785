"""Realtime mode: state-to-command latency, period jitter and periods without a fresh command.

Starts fjr_controller and fjr_plant_sim (mode realtime) as two processes: by default
config/realtime_1khz.yaml at 1 kHz; ``--config rig_2khz`` runs that scenario at its 2 kHz in
realtime mode (its command_timeout is 5 periods and
state_queue_depth 1 here, as in realtime_1khz.yaml). The sim measures, on its own clock: the
latency from a state's stamp to the arrival of the command carrying that stamp, the deviation of
each timer period from the period (steady clock), and the periods whose held command did not
answer the previous state. Prints p50/p99/max. ``--busy`` runs one CPU-bound process beside the
nodes for the whole run; ``--node-args`` passes ROS arguments to both nodes
(``-p executor:=single``, ``-p sched_priority:=10``, ``-p cpu_affinity:=1``).

The baseline, run first in the same harness unless ``--no-baseline``: bench/echo_node.py, a bare raw
echo on the controller's topics and QoS in place of fjr_controller (the same sim, arguments and
load beside), i.e. what the transport and the sim cost with no control law. The figures of both
are printed, and the controller's as ratios to the echo's.

    .venv/bin/python bench/realtime_latency.py [--duration 10] [--config realtime_1khz|rig_2khz] [--busy]
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from node_run import run_controller_and_sim

from fjr_control.supervisor import find_executable

PREFIX = Path(sys.prefix)
CONFIGS = PREFIX / "share" / "fjr_control" / "config"
BUSY = "while True: pass"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated (= wall) seconds")
    parser.add_argument("--config", default="realtime_1khz", choices=("realtime_1khz", "rig_2khz"))
    parser.add_argument("--busy", action="store_true", help="one CPU-bound process beside the nodes")
    parser.add_argument("--node-args", default="", help="ROS arguments for both nodes, e.g. '-p executor:=single'")
    parser.add_argument("--record", action="store_true", help="fjr_recorder records every run to a bag meanwhile")
    parser.add_argument("--no-baseline", action="store_true", help="skip the bare echo run")
    parser.add_argument("--domain", type=int, default=80 + os.getpid() % 10)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    config = CONFIGS / f"{args.config}.yaml"
    sim_args: tuple[str, ...] = ()
    if args.config == "rig_2khz":
        sim_args = ("-p", "mode:=realtime", "-p", "command_timeout:=0.0025")
        # As realtime_1khz.yaml: answer the newest state only (the file's 10 is for lockstep).
        args.node_args = f"-p state_queue_depth:=1 {args.node_args}"
    busy = subprocess.Popen([sys.executable, "-c", BUSY]) if args.busy else None
    bags = tempfile.TemporaryDirectory(prefix="fjr-realtime-") if args.record else None
    echo = (sys.executable, str(Path(__file__).with_name("echo_node.py")))
    runs = {}
    try:
        for name, controller in (() if args.no_baseline else (("bare echo", echo),)) + (("fjr_controller", ()),):
            recorder = None
            if bags is not None:
                bag = Path(bags.name) / name.replace(" ", "_")
                recorder = subprocess.Popen(
                    [str(find_executable("fjr_recorder")), "--ros-args", "-p", f"output:={bag}"],
                    env=env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            try:
                runs[name] = run_controller_and_sim(
                    config,
                    args.duration,
                    env,
                    summary="realtime: done",
                    timeout=args.duration + 120,
                    node_args=tuple(shlex.split(args.node_args)),
                    sim_args=sim_args,
                    controller=controller,
                )
            finally:
                if recorder is not None:
                    recorder.send_signal(signal.SIGINT)
                    recorder.wait(timeout=60)
    finally:
        if bags is not None:
            bags.cleanup()
        if busy is not None:
            busy.kill()
            busy.wait()
    print(
        f"{config.name}, {args.duration:g} s, {'one CPU-bound process beside' if busy else 'nothing beside'}"
        + (f", node args {args.node_args!r}" if args.node_args else "")
        + (", fjr_recorder recording" if bags is not None else "")
    )
    for name, stats in runs.items():
        print(f"{name}:")
        print_stats(stats)
    if len(runs) == 2:
        base, ours = runs["bare echo"], runs["fjr_controller"]
        ratio = {q: ours["latency"][q] / base["latency"][q] for q in ("p50", "p99")}
        missed = [100.0 * s["missed_periods"] / max(1, s["periods"]) for s in (base, ours)]
        print(
            f"fjr_controller / bare echo: latency p50 {ratio['p50']:.2f}x, p99 {ratio['p99']:.2f}x; "
            f"missed {missed[1]:.2f} % against {missed[0]:.2f} %"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def print_stats(stats: dict[str, Any]) -> None:
    us = 1e6
    for name in ("latency", "jitter"):
        p = stats[name]
        print(f"  {name:8s} p50 {p['p50'] * us:8.0f} us   p99 {p['p99'] * us:8.0f} us   max {p['max'] * us:8.0f} us")
    print(
        f"  periods {stats['periods']}, without a fresh command {stats['missed_periods']} "
        f"({100.0 * stats['missed_periods'] / max(1, stats['periods']):.2f} %), "
        f"command timeouts {stats['timed_out']}, commands {stats['commands']}"
    )


if __name__ == "__main__":
    main()
