"""``fjr demo``: the report's experiment over ROS 2, its bags, figures and a short report.

    fjr demo [--scenario FILE] [--output DIR] [--duration S] [--storage sqlite3|mcap] [--dds | --dds-check S]

runs the adaptive law and the PI baseline side by side by the offline closed
loop, written into bags as fjr_recorder writes them, and the first
``--dds-check`` s of the adaptive run (``--dds-check-modes``) in lockstep over DDS (three processes each:
recorder, controller, sim), compared field by field with the offline bags;
``--dds`` runs the whole experiment over DDS instead. It analyses both bags
and writes into DIR: bags/asmc, bags/pi, the figures (PNG), metrics.json and
report.md (and dds-check/ with the check's bags).
The demo itself is fjr_control/demo/ (runs.py: the runs; report.py: the rest);
this module only parses the arguments.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fjr_control.demo import DDS_CHECK, DDS_CHECK_MODES, MODES


def _demo(args: argparse.Namespace) -> int:
    from fjr_control.demo.report import write_demo  # noqa: PLC0415 - rclpy and rosbags only when demo runs

    return write_demo(
        scenario_path=args.scenario,
        output=args.output,
        duration=args.duration,
        storage=args.storage,
        domain_ids=tuple(args.domain_id or ()),
        force=args.force,
        dds=args.dds,
        dds_check=args.dds_check,
        dds_check_modes=tuple(args.dds_check_modes),
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cmd = subparsers.add_parser(
        "demo",
        help="the report's experiment over ROS 2: adaptive law and PI baseline, bags, figures, report",
        description="Runs the experiment once with the adaptive sliding law and once with the PI baseline, "
        "then analyses both bags and writes the report's figures, metrics.json and report.md into the output "
        "folder. By default both runs are made by the offline closed loop (the loop the nodes run, in one "
        "process each, written into bags as fjr_recorder writes them), and the first --dds-check s of the "
        "adaptive run (--dds-check-modes) also by fjr_plant_sim (lockstep), fjr_controller and fjr_recorder "
        "as separate processes over DDS on localhost: every recorded field must equal the offline loop's "
        "to 1e-9, else the demo fails. With --dds the whole runs go over DDS (about 2 min of both cores of "
        "a small machine).",
    )
    cmd.add_argument("--scenario", type=Path, help="parameter YAML for both nodes (default: config/paper.yaml)")
    cmd.add_argument("--output", type=Path, default=Path("demo-output"), help="output folder (default: demo-output)")
    cmd.add_argument("--force", action="store_true", help="replace an existing output folder")
    cmd.add_argument("--duration", type=float, help="simulated seconds per run (default: the scenario's, 4 s)")
    cmd.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="bag storage (default sqlite3)")
    cmd.add_argument(
        "--dds",
        action="store_true",
        help="run the whole experiment over DDS (three node processes per run) instead of the offline loop",
    )
    cmd.add_argument(
        "--dds-check",
        type=float,
        default=DDS_CHECK,
        metavar="S",
        help=f"simulated seconds of the checked runs also run over DDS and compared with the offline loop "
        f"(default {DDS_CHECK:g})",
    )
    cmd.add_argument(
        "--dds-check-modes",
        nargs="+",
        choices=MODES,
        default=list(DDS_CHECK_MODES),
        metavar="MODE",
        help=f"the runs checked over DDS: {' and/or '.join(MODES)} (default {' '.join(DDS_CHECK_MODES)}; "
        "each costs the three node processes about 3 ms of CPU per step)",
    )
    cmd.add_argument(
        "--domain-id",
        type=int,
        nargs="+",
        metavar="ID",
        help="ROS_DOMAIN_ID of the adaptive run (and of the PI run; default: the next id); "
        "default: $ROS_DOMAIN_ID or a random id in 120..219",
    )
    cmd.set_defaults(handler=_demo)
