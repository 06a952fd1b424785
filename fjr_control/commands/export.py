"""``fjr export``: a recorded run with named fields and units, for PlotJuggler, Foxglove or pandas.

    fjr export BAG --format csv|mcap --output FILE [--force]

writes one file: a CSV of the JointState and record topics joined on the stamp, with a header of
``<topic>/<field> [<unit>]``, or an MCAP file with one JSON channel (JSON schema) per topic
(doc/interfaces.md, "Opening a run in PlotJuggler or Foxglove"). A bad bag or an existing FILE
(without ``--force``) ends with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from fjr_control.analysis.export import FORMATS, ExportError, write_csv, write_mcap


def _export(args: argparse.Namespace) -> int:
    output: Path = args.output
    if output.exists() and not args.force:
        raise ExportError(f"output {output} exists already; refusing to overwrite it (--force replaces it)")
    if output.is_dir():
        raise ExportError(f"output {output} is a folder, not a file")
    folder = output.parent if str(output.parent) else Path(".")
    if not folder.is_dir():
        raise ExportError(f"the folder of {output} does not exist")
    # Written beside the output and renamed: a failed export leaves no half file behind.
    fd, partial = tempfile.mkstemp(prefix=f".{output.name}.", dir=folder)
    try:
        if args.format == "csv":
            with os.fdopen(fd, "w", newline="") as stream:
                skipped = write_csv(args.bag, stream)
            written = None
        else:
            with os.fdopen(fd, "wb") as stream:
                written = write_mcap(args.bag, stream)
            skipped = []
        os.replace(partial, output)
    except BaseException:
        Path(partial).unlink(missing_ok=True)
        raise
    if written is not None:
        print(f"wrote {output}: {len(written)} channels ({', '.join(written)})")
    else:
        print(f"wrote {output}")
    if skipped:
        print(f"fjr: note: not in the CSV (no stamp of the run): {', '.join(skipped)}", file=sys.stderr)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cmd = subparsers.add_parser("export", help="a recorded run as CSV or MCAP with named fields and units")
    cmd.add_argument("bag", type=Path, help="rosbag2 folder (fjr_recorder or ros2 bag record; sqlite3 or MCAP)")
    cmd.add_argument("--format", choices=FORMATS, required=True, help="csv: one file joined on the stamp; mcap: JSON")
    cmd.add_argument("--output", type=Path, required=True, metavar="FILE", help="the file to write")
    cmd.add_argument("--force", action="store_true", help="replace FILE if it exists")
    cmd.set_defaults(handler=_export)
