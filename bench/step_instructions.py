"""Instructions per state of the controller's per-state path, old code against new: a count no load changes.

Thread CPU time is not steady on a machine others load (a VM's CPU time stretches with the host's
contention), so this counts instructions instead: valgrind's callgrind runs
bench/step_instructions_worker.py (a closed loop's states replayed through ``StateHandler.on_state``
with the CDR decode, as the node's callback does; no DDS) twice, replaying ``--warm`` and
``--warm`` + ``--states`` states, and the difference of the two counts over ``--states`` is the
instructions per state (start-up and the closed loop that makes the states cancel out). The new
code is this checkout's tree, the old code ``--baseline`` (a git ref, default ``main``) exported
into a temporary folder; each shadows the installed package. The count is deterministic: one run
each is the figure.

``--python``: the interpreter valgrind runs, with this venv's site-packages on the path (default
/usr/bin/python3.11, the system's; valgrind 3.19 never finishes a run of the pyenv build the venv
was made from). Instruction counts are the interpreter's: compare old and new under the same one.

    .venv/bin/python bench/step_instructions.py [--baseline main] [--states 300] [--warm 100] [files...]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from state_cpu import DEFAULT_FILES, ROOT, export

WORKER = Path(__file__).with_name("step_instructions_worker.py")


def instructions(python: str, pythonpath: str, config: Path, states: int, replay: int) -> int:
    """Instructions of one worker run under callgrind (every instruction the process executed)."""
    out = subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            "--callgrind-out-file=/dev/null",
            python,
            str(WORKER),
            str(config),
            str(states),
            str(replay),
        ],
        env=dict(os.environ, PYTHONPATH=pythonpath),
        capture_output=True,
        text=True,
        timeout=3600,
        check=False,
    )
    match = re.search(r"Collected\s*:\s*(\d+)", out.stderr)
    if out.returncode != 0 or not match:
        raise RuntimeError(f"callgrind run failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return int(match.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--baseline", default="main", help="git ref of the old code")
    parser.add_argument("--states", type=int, default=300)
    parser.add_argument("--warm", type=int, default=100)
    parser.add_argument("--python", default="/usr/bin/python3.11")
    args = parser.parse_args()
    site = sysconfig.get_paths()["purelib"]
    total = args.warm + args.states
    with tempfile.TemporaryDirectory() as tmp:
        export(args.baseline, Path(tmp))
        paths = {"old": f"{tmp}{os.pathsep}{site}", "new": f"{ROOT}{os.pathsep}{site}"}
        print(f"instructions per state (callgrind), states {args.warm}..{total} of a closed loop; {args.python}")
        for path in args.files:
            per_state = {}
            for who, pythonpath in paths.items():
                counts = [instructions(args.python, pythonpath, path, total, n) for n in (args.warm, total)]
                per_state[who] = (counts[1] - counts[0]) / args.states
            old, new = per_state["old"], per_state["new"]
            print(f"{path.name:28s} old {old:10.0f}  new {new:10.0f}  new / old x{new / old:.3f}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
