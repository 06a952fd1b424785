"""Cost per configuration-second of the batched closed loop against today's offline run, in the same run.

The baseline is ``run_closed_loop`` (fjr_control/closed_loop.py) of
config/rig_1khz_model_error.yaml, one configuration at a time. The batch runs
N members of the same scenario whose gains, true plant (+-30 %), load and
noise seed differ (fjr_control/batch/loop.py). Each figure is wall seconds
per simulated second per configuration, the best of REPEAT runs with the
spread (max/min) beside it; the last column is baseline / batch.

    .venv/bin/python bench/batch_loop.py [N ...] [--scenario FILE.yaml]

``--scenario`` e.g. test/fixtures/handtuned/rig_1khz_model_error.yaml, the file as it was before
the rig files got fjr tune's Kalman estimator and 15 functions (the figures of earlier rounds).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.batch.loop import Member, run_batch
from fjr_control.closed_loop import run_closed_loop
from fjr_control.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "rig_1khz_model_error.yaml"
REPEAT = 3
SIZES = (1, 100, 1000, 10000)


def members(n: int, scenario_path: Path = SCENARIO) -> list[Member]:
    """N configurations: lambda, eta, gamma_f, the true I, K, M and the noise seed drawn per member."""
    scenario = load_scenario(scenario_path)
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        controller = scenario.controller.with_values(
            lambda_=float(rng.uniform(60, 140)), eta=float(rng.uniform(30, 150)), gamma_f=float(rng.uniform(300, 3000))
        )
        plant = scenario.rig.plant.scaled(
            link_inertia=float(rng.uniform(0.7, 1.3)),
            stiffness=float(rng.uniform(0.7, 1.3)),
            mass=float(rng.uniform(0.7, 1.3)),
        )
        rig = replace(scenario.rig, plant=plant, seed=i, angle_noise_counts=1.0)
        out.append(Member(controller, rig))
    return out


def cost(run, simulated: float, n: int) -> tuple[float, float]:
    """(best, worst) wall seconds per configuration-second over REPEAT runs."""
    walls = []
    for _ in range(REPEAT):
        started = time.perf_counter()
        run()
        walls.append(time.perf_counter() - started)
    return min(walls) / (simulated * n), max(walls) / (simulated * n)


def main(sizes: list[int], scenario_path: Path = SCENARIO) -> None:
    scenario = load_scenario(scenario_path)
    one = members(1, scenario_path)[0]
    base_duration = 1.0
    base, base_worst = cost(lambda: run_closed_loop(one.controller, one.rig, duration=base_duration), base_duration, 1)
    estimator = scenario.controller.state_estimator
    period_ms, count = scenario.rig.period * 1e3, scenario.controller.basis_count
    print(f"{scenario_path.name}, estimator {estimator}, period {period_ms:g} ms, basis_count {count}")
    print("| run | N | simulated s | wall s / config-s (best) | worst / best | offline / batch |")
    print("|---|---|---|---|---|---|")
    print(f"| offline run_closed_loop | 1 | {base_duration:g} | {base:.3g} | {base_worst / base:.2f} | 1 |")
    for n in sizes:
        batch = members(n, scenario_path)
        # Fewer simulated seconds for the big batches: the cost per step is what is measured.
        duration = 1.0 if n <= 1000 else 0.2
        best, worst = cost(lambda b=batch, d=duration: run_batch(b, duration=d, window=d / 2), duration, n)
        print(f"| batched | {n} | {duration:g} | {best:.3g} | {worst / best:.2f} | {base / best:.1f} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    path = SCENARIO
    if "--scenario" in args:
        at = args.index("--scenario")
        path = Path(args[at + 1]).resolve()
        del args[at : at + 2]
    main([int(v) for v in args] or list(SIZES), path)
