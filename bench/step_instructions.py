"""Instructions per state of the controller's per-state path, old code against new: a count no load changes.

Thread CPU time is not steady on a machine others load (a VM's CPU time stretches with the host's
contention), so this counts instructions instead. bench/step_instructions_worker.py makes the states
of one closed loop of the file's rig (once, without valgrind), then valgrind's callgrind runs it
replaying them through ``StateHandler.on_state`` with the CDR decode, as the node's callback does
(no DDS), once for the old and once for the new code, side by side: the worker calls getppid at
each end of each ``--window`` FROM:TO (states FROM .. TO of the loop) and callgrind dumps its
counts there (``--dump-before=getppid``), so the instructions between the marks over TO - FROM are
the instructions per state of that window (start-up and reading the file are outside them). The
default windows are in the smooth start (states 50 .. 250: the reference's first second in the rig
files) and after it (1100 .. 1400). The new code is this checkout's tree, the old
code ``--baseline`` (a git ref, default ``main``) exported into a temporary folder; each shadows the
installed package. The count is deterministic: one run each is the figure. ``--check`` first
replays every state of the loop (no valgrind) through both and requires the same answers, bit
for bit.

``--python``: the interpreter valgrind runs, with this venv's site-packages on the path (default
/usr/bin/python3.11, the system's; valgrind 3.19 never finishes a run of the pyenv build the venv
was made from). Instruction counts are the interpreter's: compare old and new under the same one.

    .venv/bin/python bench/step_instructions.py [--baseline main] [--window 50:250 --window 1100:1400]
        [--check] [files...]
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


def callgrind(python: str, pythonpath: str, out: Path, *args: str) -> subprocess.Popen[str]:
    """A worker run under callgrind, its counts dumped at each getppid mark (``out``.1, .2, ...)."""
    command = [
        "valgrind",
        "--tool=callgrind",
        "--dump-before=getppid",
        f"--callgrind-out-file={out}",
        python,
        str(WORKER),
        *args,
    ]
    # A fixed hash seed: string hashing decides dict and set layouts, and so a few instructions.
    env = dict(os.environ, PYTHONPATH=pythonpath, PYTHONHASHSEED="0")
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def segments(run: subprocess.Popen[str], out: Path, marks: int) -> list[int]:
    """The instructions between consecutive marks of a finished run (``marks`` - 1 numbers)."""
    _, err = run.communicate(timeout=7200)
    if run.returncode != 0:
        raise RuntimeError(f"callgrind run failed ({run.returncode}):\n{err[-3000:]}")
    parts = {}
    for path in out.parent.glob(out.name + ".*"):
        text = path.read_text()
        part, total = re.search(r"^part:\s*(\d+)", text, re.M), re.search(r"^summary:\s*(\d+)", text, re.M)
        if part and total:
            parts[int(part.group(1))] = int(total.group(1))
    # part 1 runs from the start to the first mark; part k + 1 from mark k to mark k + 1
    if sorted(parts) != list(range(1, marks + 1)):
        raise RuntimeError(f"expected {marks} dumps at the marks, got parts {sorted(parts)}")
    return [parts[k] for k in range(2, marks + 1)]


def window(text: str) -> tuple[int, int]:
    """FROM:TO, 0 <= FROM < TO."""
    low, high = (int(v) for v in text.split(":"))
    if not 0 <= low < high:
        raise argparse.ArgumentTypeError(f"a window is FROM:TO with 0 <= FROM < TO, got {text}")
    return low, high


def same_answers(path: Path, states: Path, paths: dict[str, str]) -> bool:
    """Whether old and new code answer every state of the file with the same bits (no valgrind)."""
    digests = {
        who: subprocess.run(
            [sys.executable, str(WORKER), "answers", str(path), "0", str(states)],
            env=dict(os.environ, PYTHONPATH=pythonpath),
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
        for who, pythonpath in paths.items()
    }
    return digests["old"] == digests["new"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--baseline", default="main", help="git ref of the old code")
    parser.add_argument("--window", type=window, action="append", help="FROM:TO states (repeatable)")
    parser.add_argument("--check", action="store_true", help="first require the same answers, bit for bit")
    parser.add_argument("--python", default="/usr/bin/python3.11")
    args = parser.parse_args()
    windows = args.window or [(50, 250), (1100, 1400)]
    ends = sorted({n for pair in windows for n in pair})
    site = sysconfig.get_paths()["purelib"]
    with tempfile.TemporaryDirectory() as tmp:
        export(args.baseline, Path(tmp))
        paths = {"old": f"{tmp}{os.pathsep}{site}", "new": f"{ROOT}{os.pathsep}{site}"}
        print(f"instructions per state (callgrind) of a closed loop's states; {args.python}")
        for path in args.files:
            states = Path(tmp) / f"{path.stem}.states"
            env = dict(os.environ, PYTHONPATH=str(ROOT))
            subprocess.run(
                [sys.executable, str(WORKER), "generate", str(path), str(ends[-1]), str(states)], env=env, check=True
            )
            if args.check and not same_answers(path, states, paths):
                raise SystemExit(f"{path.name}: old and new code answer differently")
            runs = {
                who: callgrind(
                    args.python,
                    pythonpath,
                    Path(tmp) / f"{path.stem}.{who}.cg",
                    "replay",
                    str(path),
                    str(ends[-1]),
                    str(states),
                    *map(str, ends),
                )
                for who, pythonpath in paths.items()
            }
            counts = {who: segments(run, Path(tmp) / f"{path.stem}.{who}.cg", len(ends)) for who, run in runs.items()}
            for low, high in windows:
                a, b = ends.index(low), ends.index(high)
                old, new = (sum(counts[who][a:b]) / (high - low) for who in ("old", "new"))
                print(
                    f"{path.name:28s} states {low:5d}..{high:<5d} old {old:10.0f}  new {new:10.0f}  "
                    f"new / old x{new / old:.3f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
