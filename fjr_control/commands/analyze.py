"""``fjr analyze``: metrics and figures of recorded runs.

    fjr analyze BAG [--compare BAG2] [--window T0 T1] [--band RAD] [--converged-from S] [--json]
                    [--plots DIR] [--report DIR] [--effort-limit NM] [--labels A B]

prints the metrics of BAG (a rosbag2 folder, sqlite3 or MCAP), over the whole
run and over the converged window (t >= S, default 1 s, to the end); with
``--compare`` also those of BAG2, and ``--plots`` then adds the error
comparison figure. ``--report DIR`` writes the figures, metrics.json and
report.md of the run. A bad bag ends with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from fjr_control.analysis.bagdata import read_run
from fjr_control.analysis.estimate import estimate_series
from fjr_control.analysis.metrics import CONVERGED_FROM, DEFAULT_BAND, compute_metrics, format_table, series
from fjr_control.analysis.run_report import json_safe, write_run_report
from fjr_control.commands.joints import add_joint_options, joint_options
from fjr_control.core.errors import InvalidArgumentError

__all__ = ["json_safe", "register"]


def _analyze(args: argparse.Namespace) -> int:
    window = _checked_options(args)
    paths = [args.bag] + ([args.compare] if args.compare else [])
    labels = args.labels or [p.name for p in paths]
    if len(labels) != len(paths):
        raise InvalidArgumentError(f"--labels needs {len(paths)} names, one per bag")
    runs = [read_run(path, **joint_options(args)) for path in paths]
    results = [compute_metrics(run, window=window, band=args.band, converged_from=args.converged_from) for run in runs]
    plots, notes = _outputs(runs, labels, args, window=window)
    _print(results, plots, as_json=args.json, listed=bool(args.plots or args.report))
    for note in notes:
        print(f"fjr: note: {note}", file=sys.stderr)
    return 0


def _checked_options(args: argparse.Namespace) -> tuple[float, float] | None:
    """The metrics window, once every numeric option is checked (InvalidArgumentError naming the option)."""
    window = (float(args.window[0]), float(args.window[1])) if args.window else None
    if window is not None and not (math.isfinite(window[0]) and math.isfinite(window[1]) and window[0] < window[1]):
        raise InvalidArgumentError(f"--window needs finite T0 < T1, got {window[0]:g} {window[1]:g}")
    if not (math.isfinite(args.band) and args.band > 0):
        raise InvalidArgumentError(f"--band must be > 0, got {args.band:g}")
    if not (math.isfinite(args.converged_from) and args.converged_from >= 0):
        raise InvalidArgumentError(f"--converged-from must be >= 0, got {args.converged_from:g}")
    if args.effort_limit is not None and not (math.isfinite(args.effort_limit) and args.effort_limit > 0):
        raise InvalidArgumentError(f"--effort-limit must be > 0, got {args.effort_limit:g}")
    return window


def _outputs(
    runs: list[Any], labels: list[str], args: argparse.Namespace, *, window: tuple[float, float] | None
) -> tuple[list[str], list[str]]:
    """The figures of ``--plots`` and the report of ``--report``: (files written, notes), each listed once."""
    plots: list[str] = []
    notes: list[str] = []
    if args.plots:
        written, notes = _figures(runs, labels, args.plots, args)
        plots = [str(p) for p in written]
    if args.report:
        written, report_notes = write_run_report(
            runs[0],
            args.report,
            label=labels[0],
            band=args.band,
            converged_from=args.converged_from,
            window=window,
            compare=(labels[1], runs[1]) if len(runs) > 1 else None,
            effort_limit=args.effort_limit,
        )
        plots += [str(p) for p in written if str(p) not in plots]
        notes += [n for n in report_notes if n not in notes]
    return plots, notes


def _print(results: list[dict[str, Any]], plots: list[str], *, as_json: bool, listed: bool) -> None:
    """The metrics as tables (and the files written), or as one JSON object (``listed``: with ``plots``)."""
    if as_json:
        out = dict(results[0])
        if len(results) > 1:
            out["compare"] = results[1]
        if listed:
            out["plots"] = plots
        print(json.dumps(json_safe(out), allow_nan=False))
        return
    print("\n\n".join(format_table(r) for r in results))
    for path in plots:
        print(f"wrote {path}")


def _figures(
    runs: list[Any], labels: list[str], directory: Path, args: argparse.Namespace
) -> tuple[list[Path], list[str]]:
    # matplotlib is imported only when figures are asked for (it costs about 0.5 s).
    from fjr_control.analysis.plots import write_comparison, write_figures  # noqa: PLC0415

    data = [series(run) for run in runs]
    written, skipped = write_figures(
        data[0],
        directory,
        label=labels[0],
        converged_from=args.converged_from,
        effort_limit=args.effort_limit,
        estimate=estimate_series(runs[0]),
    )
    if len(data) > 1:
        written.append(write_comparison(list(zip(labels, data, strict=True)), directory))
    return written, skipped


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cmd = subparsers.add_parser("analyze", help="metrics and figures of a recorded run (a rosbag2)")
    cmd.add_argument("bag", type=Path, help="rosbag2 folder (fjr_recorder or ros2 bag record; sqlite3 or MCAP)")
    cmd.add_argument("--compare", type=Path, metavar="BAG2", help="a second run, e.g. the PI baseline")
    cmd.add_argument(
        "--window", type=float, nargs=2, metavar=("T0", "T1"), help="metrics window, s since the reference start"
    )
    cmd.add_argument(
        "--band", type=float, default=DEFAULT_BAND, help=f"settling band of the error, rad (default {DEFAULT_BAND:g})"
    )
    cmd.add_argument(
        "--converged-from",
        type=float,
        default=CONVERGED_FROM,
        metavar="S",
        help=f"the converged window is t >= S to the end, s (default {CONVERGED_FROM:g}): "
        "metrics and figures of the run after its start transient",
    )
    cmd.add_argument(
        "--effort-limit", type=float, metavar="NM", help="the controller's effort_limit, N m, drawn in fig7"
    )
    cmd.add_argument("--json", action="store_true", help="print one JSON object")
    add_joint_options(cmd)
    cmd.add_argument("--plots", type=Path, metavar="DIR", help="write the report's figures (PNG) into DIR")
    cmd.add_argument(
        "--report", type=Path, metavar="DIR", help="write the run's figures, metrics.json and report.md into DIR"
    )
    cmd.add_argument("--labels", nargs="+", metavar="NAME", help="legend names of BAG (and BAG2); default folder names")
    cmd.set_defaults(handler=_analyze)
