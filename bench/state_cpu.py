"""The controller's CPU per state, old code against new, side by side, and the bare echo's.

Each worker process builds ``fjr_controller`` (the node of one scenario file, autostart) in a
private ROS domain, with a second process subscribed to ``joint_commands`` (as the rig is), and
runs it in closed loop with the file's simulated rig (``stamp_jitter`` 50 us, as a wall-clock
rig stamps): each state's CDR goes straight into the node's state callback, as the executor
hands it over, and the command it publishes (over DDS to the matched reader) drives the rig.
Per state it measures the calling thread's CPU time (``time.thread_time_ns``: what the
callback costs the core, preemption excluded, so far less load-sensitive than wall time) and
the process's (every thread: Fast DDS's included). The diagnostics report is made due once every
``1 / period`` states (once a second at the file's rate). The bare echo (bench/echo_node.py's
callback: decode, pack a zero command, publish) runs in the same worker on the same states.

The new code is this checkout's tree, the old code ``--baseline`` (a git ref, default ``main``)
exported into a temporary folder; each shadows the installed package. Old and new workers
alternate, ``--rounds`` each, and the figures are the median per state of each round, with their
spread. In the new code the worker freezes the heap as the runtime does before serving. ``--parts`` adds a breakdown
of the new code's callback from a run of its own (wrappers cost ~0.3 us a part; the parts do not
add up to the total).
GC: the collections of each generation during the loop, their summed and longest pause in wall time
and in thread CPU time (under load the wall pause includes preemption). As the runtime does, the
worker lets a node with a ``garbage_collector`` run the collections itself (after its diagnostics).
The worker's own simulated rig keeps a cache of its discretisations, one dict entry and one
65-float tuple for each new stamp interval (every state, with jitter): the collections here visit
those, which a controller beside a rig in its own process never has (its own states leave about
nothing for the collector: these gc figures are the rig's more than the
controller's).

    .venv/bin/python bench/state_cpu.py [--baseline main] [--states 4000] [--rounds 3] [--parts] [files...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from harness.launch import private_domain

ROOT = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).with_name("state_cpu_worker.py")
PREFIX = Path(sys.prefix)
DEFAULT_FILES = [
    PREFIX / "share" / "fjr_control" / "config" / f"{name}.yaml"
    for name in ("realtime_1khz", "rig_1khz", "rig_1khz_model_error", "rig_1khz_noisy", "rig_1khz_periodic_load")
]
SINK = """
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_state_cpu_sink")
node.create_subscription(JointState, "joint_commands", lambda m: None, 10, raw=True)
executor = SingleThreadedExecutor(); executor.add_node(node)
print("ready", flush=True)
try:
    executor.spin()
except BaseException:
    pass
"""


def export(ref: str, into: Path) -> None:
    """The packages of git ``ref`` into ``into`` (fjr_control, fjr_plant_sim)."""
    archive = into / "ref.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(ROOT), "archive", ref, "fjr_control", "fjr_plant_sim"], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")


def run_worker(config: Path, states: int, parts: bool, env: dict[str, str]) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, str(WORKER), str(config), str(states), *(["--parts"] if parts else [])],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"worker failed:\n{out.stderr[-3000:]}")
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):7.1f} ({min(values):.1f}-{max(values):.1f})"


def report(name: str, rows: dict[str, list[dict[str, Any]]], *, parts: bool) -> None:
    """One file's lines: per code, the controller's and the echo's CPU per state, GC; then new / old."""
    print(f"\n{name}  (load average now {os.getloadavg()[0]:.2f})")
    for who, runs in rows.items():
        ctl = [r["controller"] for r in runs]
        print(
            f"  {who}: controller thread {spread([c['thread'] for c in ctl])}  process"
            f" {spread([c['process'] for c in ctl])}  mean thread {spread([c['thread_mean'] for c in ctl])}"
            f"  p99 thread {spread([c['thread_p99'] for c in ctl])}"
        )
        echo = [r["echo"] for r in runs]
        print(
            f"       echo thread {spread([e['thread'] for e in echo])}  process {spread([e['process'] for e in echo])}"
        )
        for g in ("0", "1", "2"):
            got = [r["gc"].get(g, (0, 0.0, 0.0, 0.0, 0.0)) for r in runs]
            print(
                f"       gc generation {g}: {statistics.median(c[0] for c in got):.0f} collections"
                f" ({min(c[0] for c in got)}-{max(c[0] for c in got)}),"
                f" wall {statistics.median(c[1] for c in got):.0f} us in all, longest {max(c[2] for c in got):.0f} us;"
                f" thread CPU {statistics.median(c[3] for c in got):.0f} us in all,"
                f" longest {max(c[4] for c in got):.0f} us"
            )
    pairs = list(zip(rows["old"], rows["new"], strict=True))
    ratios = [n["controller"]["thread"] / o["controller"]["thread"] for o, n in pairs]
    means = [n["controller"]["thread_mean"] / o["controller"]["thread_mean"] for o, n in pairs]
    over = [
        (n["controller"]["thread"] - n["echo"]["thread"]) / (o["controller"]["thread"] - o["echo"]["thread"])
        for o, n in pairs
    ]
    print(
        f"  new / old, controller thread CPU per state: median x{statistics.median(ratios):.2f}"
        f" ({min(ratios):.2f}-{max(ratios):.2f}), mean x{statistics.median(means):.2f}"
        f" ({min(means):.2f}-{max(means):.2f}); its excess over the echo x{statistics.median(over):.2f}"
        f" ({min(over):.2f}-{max(over):.2f})"
    )
    if parts:
        print("  new, its parts (thread CPU per state, us; one run of its own):")
        for part, us in rows["new"][0]["parts"].items():
            print(f"    {part:44s} {us:7.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--baseline", default="main", help="git ref of the old code")
    parser.add_argument("--states", type=int, default=4000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--parts", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, private_domain() as domain:
        export(args.baseline, Path(tmp))
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        envs = {"old": dict(env, PYTHONPATH=tmp), "new": dict(env, PYTHONPATH=str(ROOT))}  # this checkout
        sink = subprocess.Popen(
            [sys.executable, "-c", SINK], env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
        )
        try:
            assert sink.stdout is not None and sink.stdout.readline().strip() == "ready"
            load = os.getloadavg()
            print(f"{args.states} states a worker, {args.rounds} alternating rounds; baseline {args.baseline}")
            print(f"load average at the start {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
            print("per state, us of CPU: the median of each round's states; over the rounds: median (range)")
            for path in args.files:
                rows: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
                for _ in range(args.rounds):
                    for who in ("old", "new"):
                        rows[who].append(run_worker(path, args.states, False, envs[who]))
                if args.parts:  # a run of its own: the wrappers' cost stays out of the comparison
                    rows["new"][0]["parts"] = run_worker(path, args.states, True, envs["new"])["parts"]
                report(path.name, rows, parts=args.parts)
            load = os.getloadavg()
            print(f"\nload average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
        finally:
            sink.terminate()
            sink.wait(timeout=10)


if __name__ == "__main__":
    main()
