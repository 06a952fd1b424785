"""The ``--link-joint`` / ``--motor-joint`` options of the commands that read a bag's joint_states."""

from __future__ import annotations

import argparse
from typing import Any


def add_joint_options(cmd: argparse.ArgumentParser) -> None:
    """Add ``--link-joint`` and ``--motor-joint``; unset, the bag's names are used (analysis/bagdata.py)."""
    for joint in ("link", "motor"):
        cmd.add_argument(
            f"--{joint}-joint",
            metavar="NAME",
            help=f"the {joint} joint's name on joint_states; default: the bag's (its metadata, else inferred)",
        )


def joint_options(args: argparse.Namespace) -> dict[str, Any]:
    """``link_joint=`` and ``motor_joint=`` of read_run / read_joint_states from the parsed options."""
    return {"link_joint": args.link_joint, "motor_joint": args.motor_joint}
