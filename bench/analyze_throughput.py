"""Throughput of ``fjr analyze`` on a bag of >= 10^6 messages, against a bare rosbags loop.

The baseline, timed in the same run on the same bag, is what any analysis has
to do at least once: AnyReader over every message plus deserialize. The
analysis (fjr_control.analysis: read_run + compute_metrics) reads only the
topics it needs (no joint_states when the controller state is there), so its
figure is given both per bag message and per message it deserializes. Peak
memory: the peak RSS (VmHWM) of a child process running the analysis, next to a
child that only imports the same modules.

    .venv/bin/python bench/analyze_throughput.py [--steps 250000] [--storage sqlite3|mcap] [--bag DIR]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "test"))  # the harness package

from harness.bags import run_bag
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from fjr_control.analysis.bagdata import read_run
from fjr_control.analysis.metrics import compute_metrics
from fjr_control.wire import JOINT_STATES

REPEAT = 2


def make_bag(path: Path, steps: int, storage: str) -> None:
    started = time.perf_counter()
    run_bag(path, storage=storage, steps=steps)
    print(f"wrote {path} ({4 * steps} messages, {storage}) in {time.perf_counter() - started:.1f} s")


def bare_loop(path: Path) -> int:
    count = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return count


def analysis(path: Path) -> dict[str, object]:
    return compute_metrics(read_run(path))


def timed(function, path: Path) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(REPEAT):
        started = time.perf_counter()
        result = function(path)
        best = min(best, time.perf_counter() - started)
    return best, result


# VmHWM, not ru_maxrss: Linux carries ru_maxrss over fork and exec from this (large) parent.
CHILD = """
import sys
from fjr_control.analysis.bagdata import read_run
from fjr_control.analysis.metrics import compute_metrics
from fjr_control.wire import JOINT_STATES
from rosbags.highlevel import AnyReader
if sys.argv[1] == "analyze":
    compute_metrics(read_run(sys.argv[2]))
print(next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:")))
"""


def child_maxrss_mib(mode: str, path: Path) -> float:
    out = subprocess.run([sys.executable, "-c", CHILD, mode, str(path)], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1]) / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=250_000, help="control steps (4 messages each)")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    parser.add_argument("--bag", type=Path, help="use this bag instead of writing one")
    args = parser.parse_args()
    tmp = None
    if args.bag:
        bag = args.bag
    else:
        tmp = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
        bag = tmp / "run"
        make_bag(bag, args.steps, args.storage)
    try:
        bare_s, total = timed(bare_loop, bag)
        analysis_s, metrics = timed(analysis, bag)
        assert isinstance(total, int) and isinstance(metrics, dict)
        read = sum(v for k, v in metrics["message_counts"].items() if k != JOINT_STATES)
        bare_rate, rate = total / bare_s, total / analysis_s
        print(f"bag: {total} messages, {sum(f.stat().st_size for f in bag.iterdir()) / 2**20:.0f} MiB")
        print(f"bare AnyReader read+deserialize loop: {bare_s:6.2f} s  {bare_rate:10.0f} msg/s")
        print(f"fjr analyze (read_run+metrics):       {analysis_s:6.2f} s  {rate:10.0f} msg/s of the bag")
        print(f"ratio analysis/bare: {rate / bare_rate:.2f} (target >= 0.5)")
        print(
            f"per deserialized message: {read / analysis_s:.0f} msg/s ({read} of {total} read), "
            f"ratio {read / analysis_s / bare_rate:.2f}"
        )
        print(f"metrics: rms_error {metrics['rms_error']:.4g} rad, peak_effort {metrics['peak_effort']:.4g} N m")
        base, peak = child_maxrss_mib("import", bag), child_maxrss_mib("analyze", bag)
        print(f"peak RSS of the analysis: {peak:.0f} MiB (imports alone: {base:.0f} MiB; +{peak - base:.0f} MiB)")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
