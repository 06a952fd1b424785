"""What the controller's states leave for the cyclic collector, old code against new: no rig in the process.

bench/state_cpu.py's gc lines count its in-process rig's objects too (a cache entry a state). Here
one closed loop of the file's rig (``stamp_jitter`` 50 us) is recorded first as CDR states, then a
worker process of each code replays them through ``StateHandler.on_state`` with the decode, as the
node's callback does: the heap frozen after the first ``--warmup`` states, automatic collection off
(as the runtime hands it to the node), and every ``--every`` states (one second at the file's rate)
one collection of the young generations, as the node runs after its diagnostics report. Printed
per code: the objects in the young generations at each collection (what it visits) and the
thread CPU of each collection, median (range) over ``--seconds`` seconds.

    cd bench && ../.venv/bin/python state_cpu_gc.py [--baseline main] [--seconds 5] [files...]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from state_cpu import DEFAULT_FILES, ROOT, export
from step_instructions_worker import handler

from fjr_control import wire  # in a worker, the code its PYTHONPATH names


def worker(config: str, states: Path, warmup: int, every: int, seconds: int) -> dict[str, list[float]]:
    """The replay of one code (the fjr_control on sys.path): per second, the young objects and the collection's us."""
    raws = pickle.loads(states.read_bytes())  # our own file, written below
    replaying, reader = handler(config), wire.JointStateReader()
    for raw in raws[:warmup]:
        replaying.on_state(reader.read(raw))
    gc.collect()
    gc.freeze()
    gc.disable()
    young, pauses = [], []
    for second in range(seconds):
        for raw in raws[warmup + second * every : warmup + (second + 1) * every]:
            replaying.on_state(reader.read(raw))
        young.append(float(len(gc.get_objects(0)) + len(gc.get_objects(1))))
        t0 = time.thread_time_ns()
        gc.collect(1)
        pauses.append((time.thread_time_ns() - t0) / 1e3)
    return {"young": young, "pause": pauses}


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):7.1f} ({min(values):.1f}-{max(values):.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--baseline", default="main", help="git ref of the old code")
    parser.add_argument("--seconds", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1500, help="states before the heap is frozen")
    args = parser.parse_args()
    bench = Path(__file__).parent
    with tempfile.TemporaryDirectory() as tmp:
        export(args.baseline, Path(tmp))
        print(f"per second of states: objects in the young generations, one collection's thread CPU; {args.baseline}")
        for path in args.files:
            every = 1000  # states a second at 1 kHz; the rig files' period
            states = Path(tmp) / f"{path.stem}.states"
            total = args.warmup + every * args.seconds
            env = dict(os.environ, PYTHONPATH=str(ROOT))
            gen = [sys.executable, str(bench / "step_instructions_worker.py"), "generate", str(path), str(total)]
            subprocess.run([*gen, str(states)], env=env, check=True)
            for who, tree in (("old", tmp), ("new", str(ROOT))):
                code = (
                    f"import sys; sys.path.insert(0, {str(bench)!r}); import json, state_cpu_gc as g; "
                    f"from pathlib import Path; print(json.dumps(g.worker({str(path)!r}, Path({str(states)!r}), "
                    f"{args.warmup}, {every}, {args.seconds})))"
                )
                env = dict(os.environ, PYTHONPATH=tree)
                out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
                if out.returncode != 0:
                    raise SystemExit(f"{path.name} {who}: worker failed:\n{out.stderr[-2000:]}")
                got = json.loads(out.stdout.strip().splitlines()[-1])
                print(
                    f"{path.name:28s} {who}: young objects {spread(got['young'])}  collection {spread(got['pause'])} us"
                )


if __name__ == "__main__":
    main()
