"""Resident memory growth of fjr_controller and fjr_plant_sim over a long lockstep run (target: < 10 MiB each).

Both nodes run as processes on config/paper.yaml in lockstep for ``--periods`` periods (10^6 by
default: about 8-15 min). Their VmRSS (/proc/<pid>/status) is sampled every ``--every`` s; the
growth is the last sample less the one taken after the first ``--warmup`` share of the run (a
process's first periods fill its caches and DDS histories once: that is no leak).

    .venv/bin/python bench/node_memory.py [--periods 1000000] [--every 1.0] [--warmup 0.05]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from fjr_control.supervisor import find_executable

PREFIX = Path(sys.prefix)
CONFIG = PREFIX / "share" / "fjr_control" / "config" / "paper.yaml"
PERIOD = 1.0e-4  # s, paper.yaml's


def rss_mib(pid: int) -> float | None:
    """VmRSS of a live process, MiB; None once it has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=1_000_000)
    parser.add_argument("--every", type=float, default=1.0, help="s between samples")
    parser.add_argument("--warmup", type=float, default=0.05, help="share of the run before the reference sample")
    parser.add_argument("--domain", type=int, default=60 + os.getpid() % 10)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    ros = ["--ros-args", "--params-file", str(CONFIG)]
    duration = args.periods * PERIOD
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env, "start_new_session": True}
    controller = subprocess.Popen([str(find_executable("fjr_controller")), *ros], **quiet)  # type: ignore[call-overload]
    sim = subprocess.Popen(
        [str(find_executable("fjr_plant_sim")), *ros, "-p", f"duration:={duration!r}", "-p", "lockstep_timeout:=60.0"],
        **quiet,
    )
    samples: dict[str, list[tuple[float, float]]] = {"fjr_controller": [], "fjr_plant_sim": []}
    t0 = time.monotonic()
    try:
        while sim.poll() is None:
            now = time.monotonic() - t0
            for name, proc in (("fjr_controller", controller), ("fjr_plant_sim", sim)):
                rss = rss_mib(proc.pid)
                if rss is not None:
                    samples[name].append((now, rss))
            time.sleep(args.every)  # a sampling interval, not a synchronisation
    finally:
        controller.terminate()
        controller.wait(timeout=10)
    wall = time.monotonic() - t0
    if sim.returncode != 0:
        raise SystemExit(f"the sim failed with status {sim.returncode}")
    print(f"{args.periods} lockstep periods (paper.yaml) in {wall:.0f} s, {args.periods / wall:.0f} periods/s")
    for name, series in samples.items():
        if len(series) < 3:
            print(f"{name}: too few samples")
            continue
        cut = next(i for i, (t, _) in enumerate(series) if t >= args.warmup * series[-1][0])
        start, end, peak = series[cut][1], series[-1][1], max(r for _, r in series)
        print(
            f"{name:15s} RSS at {series[cut][0]:.0f} s {start:7.1f} MiB, at the end {end:7.1f} MiB, "
            f"growth {end - start:+6.2f} MiB (peak {peak:.1f} MiB, first sample {series[0][1]:.1f} MiB)"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
