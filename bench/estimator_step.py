"""Cost of a controller step with stamp jitter, against the same step at a fixed period, for every shipped file.

For each config/*.yaml: the states of a closed-loop run of the file (its rig, its controller)
are recorded once; then, in each round and side by side, fresh controllers of the file step
through them with

- ``fixed``: stamps k T (T the rig's period);
- ``jitter``: stamps whose intervals are T + N(0, 50 us), clipped to [0.5, 1.5] T (seeded);
- ``none``: stamps k T, the same file with ``state_estimator: none`` (files with an estimator).

Timed by the thread's CPU time (``--wall``: the wall clock), each step alone. Prints, per file,
the median and p99 of each (us) and the ratios the targets are set on:
p99 jitter / p99 fixed (target <= 1.2) and median fixed / median none (the estimator's
share, target <= 1.5), as the median over the rounds with their min-max spread.

    .venv/bin/python bench/estimator_step.py [--rounds 5] [--steps 3000] [--jitter 5e-5] [files...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from fjr_control.core import FlexibleJointController
from fjr_control.core.config import ControllerConfig
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "config").glob("*.yaml"))


def record(path: Path, steps: int) -> tuple[ControllerConfig, list[np.ndarray], list[float], float]:
    """(controller config, measured states, applied torques, period) of a closed-loop run of the file."""
    scenario = load_scenario(path)
    rig = SimulatedRig(scenario.rig)
    controller = FlexibleJointController(scenario.controller)
    states, torques = [], []
    for k in range(steps):
        x = rig.measure()
        out = controller.step(x, rig.measurement_time, u_applied=rig.applied_effort if k else None)
        states.append(x)
        torques.append(rig.applied_effort)
        rig.advance(out.u)
    return scenario.controller, states, torques, scenario.rig.period


def stamps_of(steps: int, period: float, jitter: float, seed: int) -> list[float]:
    if jitter <= 0.0:
        return [k * period for k in range(steps)]
    rng = np.random.default_rng(seed)
    intervals = np.clip(period + rng.normal(0.0, jitter, size=steps), 0.5 * period, 1.5 * period)
    intervals[0] = 0.0
    return np.cumsum(intervals).tolist()


def timed(
    configs: list[ControllerConfig],
    states: list[np.ndarray],
    torques: list[float],
    stamps: list[list[float]],
    *,
    cpu: bool,
) -> list[np.ndarray]:
    """Per-step wall time (us) of fresh controllers (one per config and stamps) over the recorded states.

    The controllers take turns on each state (in a rotating order), so a burst of load on the
    machine falls on all of them alike: the ratios are measured side by side.
    """
    controllers = [FlexibleJointController(c) for c in configs]
    out = [np.empty(len(states)) for _ in configs]
    clock = time.thread_time_ns if cpu else time.perf_counter_ns
    order = list(range(len(configs)))
    for k, x in enumerate(states):
        u_applied = torques[k] if k else None
        for i in order[k % len(order) :] + order[: k % len(order)]:
            start = clock()
            controllers[i].step(x, stamps[i][k], u_applied=u_applied)
            out[i][k] = (clock() - start) * 1e-3
    return out


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):5.2f} [{min(values):.2f}-{max(values):.2f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, default=CONFIGS)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--jitter", type=float, default=5e-5, help="std of the stamp intervals, s")
    parser.add_argument(
        "--wall",
        action="store_true",
        help="time by the wall clock (default: the thread's CPU time, which a loaded "
        "machine's preemptions do not reach)",
    )
    args = parser.parse_args()
    clock = "wall clock" if args.wall else "thread CPU time"
    print(
        f"{args.steps} steps a run, {args.rounds} rounds, jitter {args.jitter * 1e6:g} us, {clock};"
        " ratios: median [min-max] over the rounds"
    )
    header = (
        f"{'file':28s} {'fixed p50':>9s} {'p99':>7s} {'jitter p50':>10s} {'p99':>7s} {'none p50':>8s}"
        f" {'p99 jit/fixed':>18s} {'p50 fixed/none':>18s}"
    )
    print(header)
    for path in args.files:
        config, states, torques, period = record(path, args.steps)
        kalman = config.state_estimator != "none"
        bare = config.with_values(state_estimator="none")  # the same file without the estimator
        fixed_stamps = stamps_of(args.steps, period, 0.0, 0)
        figures: dict[str, list[float]] = {"f50": [], "f99": [], "j50": [], "j99": [], "n50": [], "jf": [], "fn": []}
        for r in range(args.rounds):
            jitter_stamps = stamps_of(args.steps, period, args.jitter, 100 + r)
            # Warm-up steps (the filter's start, the first exponentials) are not what is compared.
            skip = args.steps // 10
            runs = timed(
                [config, config, bare], states, torques, [fixed_stamps, jitter_stamps, fixed_stamps], cpu=not args.wall
            )
            fixed, jittered, none = (run[skip:] for run in runs)
            f50, f99 = np.percentile(fixed, [50, 99])
            j50, j99 = np.percentile(jittered, [50, 99])
            n50 = float(np.median(none))
            for key, value in (("f50", f50), ("f99", f99), ("j50", j50), ("j99", j99), ("n50", n50)):
                figures[key].append(float(value))
            figures["jf"].append(float(j99 / f99))
            figures["fn"].append(float(f50 / n50))
        med = {k: statistics.median(v) for k, v in figures.items()}
        print(
            f"{path.name:28s} {med['f50']:9.1f} {med['f99']:7.1f} {med['j50']:10.1f} {med['j99']:7.1f}"
            f" {med['n50'] if kalman else float('nan'):8.1f} {spread(figures['jf']):>18s}"
            f" {spread(figures['fn']) if kalman else '-':>18s}"
        )


if __name__ == "__main__":
    main()
