"""``fjr simulate``: the closed loop offline.

    fjr simulate SCENARIO [--mode asmc|pi] [--duration S] [--csv FILE] [--window T0 T1]

runs the closed loop offline (no ROS) and prints the tracking metrics.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from fjr_control.analysis.metrics import tracking_metrics
from fjr_control.closed_loop import SERIES, RunResult, run_closed_loop
from fjr_control.scenario import load_scenario


def _metrics(result: RunResult, t0: float, t1: float) -> dict[str, float | bool]:
    """Error over [t0, t1] (NaN if the run diverged inside it), peak effort over the whole run."""
    s = result.series
    m = tracking_metrics(s["t"], s["e"], s["t"], s["u"], window=(t0, t1), effort_window=False, non_finite="nan")
    return {
        "rms_error": m["rms_error"],
        "max_abs_error": m["max_abs_error"],
        "peak_effort": m["peak_effort"],
        "diverged": result.diverged,
    }


def _simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    controller = scenario.controller
    if args.mode:
        controller = controller.with_values(control_mode=args.mode)
    duration = args.duration or scenario.duration or 4.0
    t0, t1 = args.window if args.window else (min(1.0, duration / 2), duration)
    started = time.perf_counter()
    result = run_closed_loop(controller, scenario.rig, duration=duration)
    wall = time.perf_counter() - started
    metrics = _metrics(result, t0, t1)
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(SERIES)
            writer.writerows(np.column_stack([result.series[name] for name in SERIES]).tolist())
    if args.json:
        print(json.dumps({"mode": controller.control_mode, "window": [t0, t1], **metrics}))
    else:
        print(
            f"{controller.control_mode:5s} {duration:g} s at {scenario.rig.period * 1e3:g} ms ({wall:.1f} s wall): "
            f"RMS error {metrics['rms_error']:.3g} rad, max {metrics['max_abs_error']:.3g} rad "
            f"over [{t0:g}, {t1:g}] s, "
            f"peak effort {metrics['peak_effort']:.3g} N m" + (", DIVERGED" if result.diverged else "")
        )
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sim = subparsers.add_parser("simulate", help="run a scenario offline (no ROS) and print its metrics")
    sim.add_argument("scenario", type=Path, help="parameter YAML with fjr_controller and fjr_plant_sim sections")
    sim.add_argument("--mode", choices=("asmc", "pi"), help="override control_mode")
    sim.add_argument("--duration", type=float, help="simulated seconds (default: the sim's duration, else 4)")
    sim.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"), help="metrics window, s")
    sim.add_argument("--csv", type=Path, help="write the time series to this CSV file")
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.set_defaults(handler=_simulate)
