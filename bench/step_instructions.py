"""Instructions per state of the controller's per-state path, old code against new: a count no load changes.

Thread CPU time is not steady on a machine others load (a VM's CPU time stretches with the host's
contention), so this counts instructions instead. bench/step_instructions_worker.py makes the states
of one closed loop of the file's rig (once, without valgrind), then valgrind's callgrind runs it
twice replaying them through ``StateHandler.on_state`` with the CDR decode, as the node's callback
does (no DDS): ``--warm`` states, and ``--warm`` + ``--states``. The difference of the two counts
over ``--states`` is the instructions per state (the start-up cancels out); the four runs of a
file (old and new, two counts) run side by side. The new
code is this checkout's tree, the old code ``--baseline`` (a git ref, default ``main``) exported
into a temporary folder; each shadows the installed package. The count is deterministic: one run
each is the figure.

``--python``: the interpreter valgrind runs, with this venv's site-packages on the path (default
/usr/bin/python3.11, the system's; valgrind 3.19 never finishes a run of the pyenv build the venv
was made from). Instruction counts are the interpreter's: compare old and new under the same one.

    .venv/bin/python bench/step_instructions.py [--baseline main] [--states 200] [--warm 50] [files...]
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


def callgrind(python: str, pythonpath: str, *args: str) -> subprocess.Popen[str]:
    """A worker run under callgrind (counts every instruction the process executes)."""
    command = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", python, str(WORKER), *args]
    return subprocess.Popen(
        command, env=dict(os.environ, PYTHONPATH=pythonpath), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def collected(run: subprocess.Popen[str]) -> int:
    _, err = run.communicate(timeout=7200)
    match = re.search(r"Collected\s*:\s*(\d+)", err)
    if run.returncode != 0 or not match:
        raise RuntimeError(f"callgrind run failed ({run.returncode}):\n{err[-3000:]}")
    return int(match.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--baseline", default="main", help="git ref of the old code")
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--warm", type=int, default=50)
    parser.add_argument("--python", default="/usr/bin/python3.11")
    args = parser.parse_args()
    site = sysconfig.get_paths()["purelib"]
    total = args.warm + args.states
    with tempfile.TemporaryDirectory() as tmp:
        export(args.baseline, Path(tmp))
        paths = {"old": f"{tmp}{os.pathsep}{site}", "new": f"{ROOT}{os.pathsep}{site}"}
        print(f"instructions per state (callgrind), states {args.warm}..{total} of a closed loop; {args.python}")
        for path in args.files:
            states = Path(tmp) / f"{path.stem}.states"
            env = dict(os.environ, PYTHONPATH=str(ROOT))
            subprocess.run(
                [sys.executable, str(WORKER), "generate", str(path), str(total), str(states)], env=env, check=True
            )
            runs = {
                (who, n): callgrind(args.python, pythonpath, "replay", str(path), str(n), str(states))
                for who, pythonpath in paths.items()
                for n in (args.warm, total)
            }
            counts = {key: collected(run) for key, run in runs.items()}
            old, new = ((counts[who, total] - counts[who, args.warm]) / args.states for who in ("old", "new"))
            print(f"{path.name:28s} old {old:10.0f}  new {new:10.0f}  new / old x{new / old:.3f}", flush=True)


if __name__ == "__main__":
    main()
