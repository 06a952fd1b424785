"""Realtime mode at 1 kHz: state-to-command latency, period jitter and periods without a fresh command.

Starts fjr_controller and fjr_plant_sim (mode realtime, config/realtime_1khz.yaml)
as two processes. The sim measures, on its own clock: the latency from a
state's stamp to the arrival of the command carrying that stamp, the
deviation of each timer period from 1 ms (steady clock), and the periods
whose held command did not answer the previous state. Prints p50/p99/max.

    .venv/bin/python bench/realtime_latency.py [--duration 10]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from node_run import run_controller_and_sim

PREFIX = Path(sys.prefix)
CONFIG = PREFIX / "share" / "fjr_control" / "config" / "realtime_1khz.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated (= wall) seconds")
    parser.add_argument("--domain", type=int, default=80 + os.getpid() % 10)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    stats = run_controller_and_sim(CONFIG, args.duration, env, summary="realtime: done", timeout=args.duration + 120)
    us = 1e6
    for name in ("latency", "jitter"):
        p = stats[name]
        print(f"{name:8s} p50 {p['p50'] * us:8.0f} us   p99 {p['p99'] * us:8.0f} us   max {p['max'] * us:8.0f} us")
    print(
        f"periods {stats['periods']}, without a fresh command {stats['missed_periods']} "
        f"({100.0 * stats['missed_periods'] / max(1, stats['periods']):.2f} %), "
        f"command timeouts {stats['timed_out']}, commands {stats['commands']}"
    )


if __name__ == "__main__":
    main()
