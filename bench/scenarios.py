"""What the adaptation buys on a real rig: the tables of doc/benchmarks.md.

For each scenario of config/: RMS and max tracking error over the last 2 s
of an 8 s offline run, peak effort and divergence, for (a) the adaptive law
of the file, (b) the same sliding law with every adaptation gain at zero
(gamma_f = gamma_m = accel_bias_gain = 0: f_hat = 0 on top of the nominal
model, m_hat = nominal), (c) the report's PI baseline. Also the ratio (b)/(a).

Then, for the target case (config/rig_1khz_model_error.yaml), the same
(a)/(b) comparison with the model wrong in each of four directions (the
true I, K, M against the nominal), so the gains are not tuned to one.

    .venv/bin/python bench/scenarios.py [SCENARIO.yaml ...]
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import ControllerConfig
from fjr_control.scenario import Scenario, load_scenario

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIOS = (
    "rig_1khz.yaml",
    "rig_1khz_model_error.yaml",
    "rig_1khz_periodic_load.yaml",
    "rig_2khz.yaml",
    "rig_5khz.yaml",
)
DURATION = 8.0
WINDOW = 2.0
VARIANTS = ("adaptive", "adaptation off", "PI")
TARGET = CONFIG / "rig_1khz_model_error.yaml"
# True / nominal factors of (link_inertia, stiffness, mass); the first is the file's own.
DIRECTIONS = ((1.25, 0.8, 1.3), (0.75, 1.2, 0.7), (1.3, 1.25, 0.8), (0.8, 0.75, 1.25))


def variant(config: ControllerConfig, name: str) -> ControllerConfig:
    if name == "adaptation off":
        return config.with_values(gamma_f=0.0, gamma_m=0.0, accel_bias_gain=0.0)
    if name == "PI":
        return config.with_values(control_mode="pi")
    return config


def measure(job: tuple[str, Scenario, str]) -> tuple[str, str, float, float, float, bool, float]:
    label, scenario, name = job
    started = time.perf_counter()
    result = run_closed_loop(variant(scenario.controller, name), scenario.rig, duration=DURATION)
    wall = time.perf_counter() - started
    e = result.window("e", DURATION - WINDOW, DURATION)
    finite = e.size > 0 and bool(np.all(np.isfinite(e)))
    rms = float(np.sqrt(np.mean(e**2))) if finite else math.inf
    worst = float(np.max(np.abs(e))) if finite else math.inf
    return label, name, rms, worst, float(np.nanmax(np.abs(result.series["u"]))), result.diverged, wall


def with_model_error(scenario: Scenario, factors: tuple[float, float, float]) -> Scenario:
    inertia, stiffness, mass = factors
    plant = scenario.controller.nominal.scaled(link_inertia=inertia, stiffness=stiffness, mass=mass)
    return replace(scenario, rig=replace(scenario.rig, plant=plant))


def main(paths: list[str]) -> None:
    files = [Path(p) for p in paths] or [CONFIG / name for name in SCENARIOS if (CONFIG / name).exists()]
    jobs = [(path.stem, load_scenario(path), name) for path in files for name in VARIANTS]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        rows = pool.map(measure, jobs, chunksize=1)
    print(f"last {WINDOW:g} s of {DURATION:g} s, offline closed loop")
    print("| scenario | law | RMS error [rad] | max error [rad] | peak effort [N m] | diverged | (b)/(a) RMS |")
    print("|---|---|---|---|---|---|---|")
    by_key = {(r[0], r[1]): r for r in rows}
    for label, name, rms, worst, peak, diverged, _ in rows:
        ratio = ""
        if name == "adaptive":
            off = by_key[(label, "adaptation off")][2]
            ratio = f"{off / rms:.1f}" if rms > 0 else ""
        print(f"| {label} | {name} | {rms:.3g} | {worst:.3g} | {peak:.3g} | {'yes' if diverged else 'no'} | {ratio} |")
    print(f"wall time per run: {min(r[6] for r in rows):.1f} .. {max(r[6] for r in rows):.1f} s")
    if paths:
        return
    target = load_scenario(TARGET)
    jobs = [
        (f"I x{f[0]:g}, K x{f[1]:g}, M x{f[2]:g}", with_model_error(target, f), name)
        for f in DIRECTIONS
        for name in VARIANTS[:2]
    ]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        rows = pool.map(measure, jobs, chunksize=1)
    print()
    print(f"{TARGET.stem}, true / nominal model in four directions (load step at 4 s in each)")
    print("| true model | RMS error (a) [rad] | max (a) [rad] | RMS error (b) [rad] | (b)/(a) | diverged |")
    print("|---|---|---|---|---|---|")
    for adaptive, off in zip(rows[::2], rows[1::2], strict=True):
        print(
            f"| {adaptive[0]} | {adaptive[2]:.3g} | {adaptive[3]:.3g} | {off[2]:.3g} | {off[2] / adaptive[2]:.1f} | "
            f"{'yes' if adaptive[5] or off[5] else 'no'} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
