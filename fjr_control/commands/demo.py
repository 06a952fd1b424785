"""``fjr demo``: the report's experiment over ROS 2, its bags, figures and a short report.

    fjr demo [--scenario FILE] [--output DIR] [--duration S] [--storage sqlite3|mcap]

runs the adaptive law and then the PI baseline in lockstep over DDS (three
processes each: recorder, controller, sim), analyses both bags, and writes
into DIR: bags/asmc, bags/pi, fig3..fig6 PNGs, metrics.json and report.md.
The demo itself is fjr_control/demo/ (runs.py: the runs; report.py: the rest);
this module only parses the arguments.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    from fjr_control.demo.report import write_demo  # noqa: PLC0415 - rclpy and rosbags only when demo runs

    return write_demo(
        scenario_path=args.scenario,
        output=args.output,
        duration=args.duration,
        storage=args.storage,
        domain_ids=tuple(args.domain_id or ()),
        force=args.force,
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cmd = subparsers.add_parser(
        "demo",
        help="the report's experiment over ROS 2: adaptive law and PI baseline, bags, figures, report",
        description="Runs fjr_plant_sim (lockstep), fjr_controller and fjr_recorder as separate processes over "
        "DDS on localhost, once with the adaptive sliding law and once with the PI baseline, then analyses "
        "both bags and writes the report's figures 3-6, metrics.json and report.md into the output folder.",
    )
    cmd.add_argument("--scenario", type=Path, help="parameter YAML for both nodes (default: config/paper.yaml)")
    cmd.add_argument("--output", type=Path, default=Path("demo-output"), help="output folder (default: demo-output)")
    cmd.add_argument("--force", action="store_true", help="replace an existing output folder")
    cmd.add_argument("--duration", type=float, help="simulated seconds per run (default: the scenario's, 4 s)")
    cmd.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="bag storage (default sqlite3)")
    cmd.add_argument(
        "--domain-id",
        type=int,
        nargs="+",
        metavar="ID",
        help="ROS_DOMAIN_ID of the adaptive run (and of the PI run; default: the next id); "
        "default: $ROS_DOMAIN_ID or a random id in 120..219",
    )
    cmd.set_defaults(handler=_demo)
