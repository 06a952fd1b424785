"""Every shipped configuration in real time, against a bare echo in the same run.

For each config/*.yaml, fjr_plant_sim runs in realtime mode at the file's own period (a wall-clock
rig: each state stamped with its real measurement time, so the stamps jitter as a rig's do) with
fjr_controller of the file, and then with bench/echo_node.py (a bare raw echo on the same topics
and QoS) in its place; the two alternate, ``--rounds`` times. As bench/realtime_latency.py:
command_timeout 5 periods and state_queue_depth 1 (answer the newest state only).

Prints per file and round the share of periods without a fresh command (the rig's tick found the
last state it sent unanswered), the p50/p99 latency from a state's stamp to its command, and the
CPU time of the controller's (or the echo's) process per period, every thread, from the end of its
start-up (the rig starts once the responder's CPU time stands still) to the rig's end, with the
load average; then the medians over the rounds with the targets' figures: unanswered share minus
the echo's (target <= 0.25 points for the 1 kHz files) and p99 latency over the echo's (target
<= 1.5).

``--echo-vs-echo`` is the A/A run that gives the benchmark's resolution: the echo in both slots of
each round (the same code path, alternating as the echo and the controller do), so the "points over
the echo" it prints are what two identical responders differ by on this machine. ``--node-args``
passes ROS arguments to the responder only and ``--sim-args`` to the rig only (``-p
"cpu_affinity:='0'"`` for the rig, ``-p "cpu_affinity:='1'"`` for the responder: a CPU list is a
string parameter); ``--threads`` prints each
responder thread's CPU per period (by thread name: the Python main thread, Fast DDS's ``dds.*``).

    .venv/bin/python bench/realtime_configs.py [--duration 5] [--rounds 3] [--echo-vs-echo] [files...]
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import sys
from pathlib import Path
from typing import Any

from node_run import run_controller_and_sim

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from harness.launch import private_domain

from fjr_control.scenario import load_scenario

PREFIX = Path(sys.prefix)
CONFIGS = sorted((PREFIX / "share" / "fjr_control" / "config").glob("*.yaml"))
ECHO = (sys.executable, str(Path(__file__).with_name("echo_node.py")))


def figures(stats: dict[str, Any], cpu: float) -> tuple[float, float, float, float]:
    """(unanswered share %, p50 latency us, p99 latency us, responder CPU us per period) of one run."""
    periods = max(1, stats["periods"])
    missed = 100.0 * stats["missed_periods"] / periods
    return missed, stats["latency"]["p50"] * 1e6, stats["latency"]["p99"] * 1e6, cpu / periods * 1e6


def thread_figures(cpu: dict[str, float], periods: int) -> str:
    """The responder's CPU per period by thread name (node_run's ``thread/<name>`` entries), busiest first."""
    per = {k.removeprefix("thread/"): v / max(1, periods) * 1e6 for k, v in cpu.items() if k.startswith("thread/")}
    return ", ".join(f"{k} {v:.0f}" for k, v in sorted(per.items(), key=lambda kv: -kv[1]) if v)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=CONFIGS)
    parser.add_argument("--duration", type=float, default=5.0, help="wall seconds a run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--echo-vs-echo", action="store_true", help="A/A: the echo in both slots")
    parser.add_argument("--node-args", default="", help="ROS arguments for the responder only (docstring)")
    parser.add_argument("--sim-args", default="", help="ROS arguments for the rig only (docstring)")
    parser.add_argument("--threads", action="store_true", help="print the responder's CPU per period per thread")
    args = parser.parse_args()
    second = ("echo B", ECHO) if args.echo_vs_echo else ("controller", ())
    with private_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        print(
            f"{args.duration:g} s a run, {args.rounds} alternating rounds, {second[0]} against the echo,"
            f" load average {os.getloadavg()[0]:.2f}"
            + (f", responder args {args.node_args!r}" if args.node_args else "")
            + (f", rig args {args.sim_args!r}" if args.sim_args else "")
        )
        print(
            f"{'file':28s} {'round':>5s} {'who':>10s} {'unanswered %':>12s} {'p50 us':>8s} {'p99 us':>8s}"
            f" {'CPU us/period':>13s} {'load':>5s}"
        )
        summary = []
        for path in args.files:
            period = load_scenario(path).rig.period
            sim_args = ("-p", "mode:=realtime", "-p", f"command_timeout:={5.0 * period!r}", *shlex.split(args.sim_args))
            node_args = ("-p", "state_queue_depth:=1", *shlex.split(args.node_args))
            rows: dict[str, list[tuple[float, float, float, float]]] = {"echo": [], second[0]: []}
            for r in range(args.rounds):
                for who, command in (("echo", ECHO), second):
                    cpu: dict[str, float] = {}
                    stats = run_controller_and_sim(
                        path,
                        args.duration,
                        env,
                        summary="realtime: done",
                        timeout=args.duration + 120,
                        node_args=node_args,
                        sim_args=sim_args,
                        controller=command,
                        cpu=cpu,
                    )
                    row = figures(stats, cpu["seconds"])
                    rows[who].append(row)
                    print(
                        f"{path.name:28s} {r:5d} {who:>10s} {row[0]:12.2f} {row[1]:8.0f} {row[2]:8.0f}"
                        f" {row[3]:13.0f} {os.getloadavg()[0]:5.2f}",
                        flush=True,
                    )
                    if args.threads:
                        per = {
                            k[7:]: v / max(1, stats["periods"]) * 1e6 for k, v in cpu.items() if k.startswith("thread/")
                        }
                        print(
                            "    threads, us/period: " + ", ".join(f"{k} {v:.0f}" for k, v in sorted(per.items()) if v)
                        )
            med = {who: [statistics.median(v[i] for v in rows[who]) for i in range(4)] for who in rows}
            summary.append((path.name, period, med))
        print(f"medians over the rounds: unanswered % ({second[0]} - echo, points), p99 {second[0]} / echo")
        for name, period, med in summary:
            echo, ours = med["echo"], med[second[0]]
            print(
                f"{name:28s} {1.0 / period:6.0f} Hz  unanswered {ours[0]:6.2f} % echo {echo[0]:6.2f} %"
                f" ({ours[0] - echo[0]:+.2f})  p50 {ours[1]:6.0f} us echo {echo[1]:6.0f}"
                f"  p99 {ours[2]:6.0f} us echo {echo[2]:6.0f} ({ours[2] / echo[2]:.2f}x)"
                f"  CPU/period {ours[3]:4.0f} us echo {echo[3]:4.0f}"
            )
        print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
