"""Noisy angles: the tracking error and the command chatter with and without a state estimator.

config/rig_1khz_noisy.yaml (true I +20 %, K -20 %, M +30 %, load x1.5 at 4 s)
at several angle-noise levels (the sim's ``angle_noise_counts``, std in
counts before the 4096-count quantisation) and seeds. For each level, four
controllers: the file's adaptive law and the same law with adaptation off
(gamma_f = gamma_m = accel_bias_gain = 0), each with ``state_estimator``
none (the rig's differenced velocities as today) and with the file's
estimator (its ``state_estimator_angle_noise`` set to the level: the user
knows their sensor).

RMS error over [6, 8] s of an 8 s offline run, min-max over the seeds; the
command's total variation per second and the share of clipped steps over the
same window (fjr_control.analysis.metrics.command_chatter), as seed means.

    .venv/bin/python bench/noise.py [--seeds 5] [--levels 0 0.5 1 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.analysis.metrics import command_chatter
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import ControllerConfig
from fjr_control.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "rig_1khz_noisy.yaml"
DURATION = 8.0
WINDOW = (6.0, 8.0)


def controller(base: ControllerConfig, estimator: str, adaptive: bool, level: float) -> ControllerConfig:
    config = base.with_values(state_estimator=estimator)
    if estimator != "none":
        config = config.with_values(state_estimator_angle_noise=level)
    if not adaptive:
        config = config.with_values(gamma_f=0.0, gamma_m=0.0, accel_bias_gain=0.0)
    return config


def measure(job: tuple[float, int, str, bool]) -> tuple[float, int, str, bool, float, float, float, bool]:
    level, seed, estimator, adaptive = job
    scenario = load_scenario(SCENARIO)
    rig = replace(scenario.rig, angle_noise_counts=level, seed=seed)
    result = run_closed_loop(controller(scenario.controller, estimator, adaptive, level), rig, duration=DURATION)
    t = result.series["t"]
    keep = (t >= WINDOW[0]) & (t <= WINDOW[1])
    u, u_raw = result.series["u"][keep], result.series["u_raw"][keep]
    chatter = command_chatter(t[keep], u, (u != u_raw).astype(np.float64))
    rms = result.rms("e", *WINDOW) if not result.diverged else float("inf")
    tv = chatter["u_total_variation_rate"]
    clipped = chatter["clipped_share"]
    assert tv is not None and clipped is not None
    return level, seed, estimator, adaptive, rms, tv, clipped, result.diverged


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1 per noise level (one run without noise)")
    parser.add_argument("--levels", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0], help="angle noise, counts")
    args = parser.parse_args()
    kind = load_scenario(SCENARIO).controller.state_estimator
    estimators = ["none", kind]
    variants = [(e, a) for e in estimators for a in (True, False)]
    jobs = [
        (level, seed, e, a)
        for level in args.levels
        for seed in (range(args.seeds) if level > 0.0 else [0])
        for e, a in variants
    ]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        rows = pool.map(measure, jobs, chunksize=1)
    wall = time.perf_counter() - started
    print(f"{SCENARIO.name}: RMS error over [{WINDOW[0]:g}, {WINDOW[1]:g}] s of {DURATION:g} s, offline")
    print(f"min-max over seeds 0..{args.seeds - 1} (one run without noise); chatter as seed means; {wall:.0f} s wall")
    print("| noise [counts] | estimator | adaptation | RMS error [rad] | TV(u) [N m/s] | clipped | runs |")
    print("|---|---|---|---|---|---|---|")
    for level in args.levels:
        for e, a in variants:
            mine = [r for r in rows if r[0] == level and r[2] == e and r[3] == a]
            rms = [r[4] for r in mine]
            span = f"{min(rms):.3g}" if len(rms) == 1 else f"{min(rms):.3g} - {max(rms):.3g}"
            tv = np.mean([r[5] for r in mine])
            clipped = np.mean([r[6] for r in mine])
            diverged = sum(r[7] for r in mine)
            label = "on" if a else "off"
            note = f", {diverged} diverged" if diverged else ""
            print(f"| {level:g} | {e} | {label} | {span} | {tv:.0f} | {100 * clipped:.1f} % | {len(mine)}{note} |")
    print("\nadaptation off / adaptation on, RMS per seed (min-max):")
    by_key = {(r[0], r[1], r[2], r[3]): r[4] for r in rows}
    for level in args.levels:
        seeds = sorted({r[1] for r in rows if r[0] == level})
        same = [by_key[(level, k, kind, False)] / by_key[(level, k, kind, True)] for k in seeds]
        issue = [by_key[(level, k, "none", False)] / by_key[(level, k, kind, True)] for k in seeds]
        print(
            f"  {level:g} counts: both behind the {kind} filter {min(same):.2f} - {max(same):.2f}; "
            f"off without a filter over on with it {min(issue):.1f} - {max(issue):.1f}"
        )


if __name__ == "__main__":
    main()
