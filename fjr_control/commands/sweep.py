"""``fjr sweep``: the stability region a user tunes in.

    fjr sweep SCENARIO [--periods S ...] [--lambda L ...] [--eta E ...] [--gamma G ...]
                       [--duration S] [--window S] [--csv FILE] [--png FILE]
                       [--scheduler ADDRESS [--tls-ca-file PEM --tls-cert PEM [--tls-key PEM]]]

Each cell of the grid (control period x lambda x eta x gamma_f) is one
closed-loop run of the scenario with those values (gamma_m and everything
else as in the file), all cells of one period advancing together in the
batched loop (fjr_control/batch/: the node's law on a batch axis, each cell
equal to its own offline run). A cell records the RMS and max tracking
error over the last ``--window`` seconds, the peak effort, the command's
chatter over the window (total variation per second of u, share of clipped
steps), and whether it diverged: the state left the finite numbers or
|x| > 1e6 (the runner's test), the controller refused a state, or the max
error over the window exceeds ``--diverge-error`` rad. ``--scheduler``
sends the batches to a Dask distributed cluster (fjr_control/batch/engine.py;
the TLS options: fjr_control/commands/scheduler.py).
Writes a CSV (results only, one row per cell in the grid's order, the same
file wherever it ran) and a PNG: one panel per (period, gamma), log10 RMS
error over (lambda, eta), diverged cells crossed out.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fjr_control.batch.engine import evaluate
from fjr_control.batch.loop import Member
from fjr_control.commands.scheduler import add_scheduler_options, cluster_from_args
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.validation import positive
from fjr_control.scenario import Scenario, load_scenario

COLUMNS = (
    "period",
    "lambda",
    "eta",
    "gamma_f",
    "rms_error",
    "max_abs_error",
    "peak_effort",
    "u_total_variation_rate",
    "clipped_share",
    "diverged",
)
DEFAULT_PERIODS = (1.0e-3, 5.0e-4, 2.0e-4)
DEFAULT_LAMBDAS = (50.0, 100.0, 150.0)
DEFAULT_ETAS = (10.0, 30.0, 100.0)


@dataclass(frozen=True)
class Cell:
    period: float
    lambda_: float
    eta: float
    gamma_f: float


@dataclass(frozen=True)
class CellResult:
    cell: Cell
    rms_error: float
    max_abs_error: float
    peak_effort: float
    u_total_variation_rate: float  # N m/s over the window
    clipped_share: float  # of the window's steps
    diverged: bool

    def row(self) -> list[Any]:
        c = self.cell
        return [
            c.period,
            c.lambda_,
            c.eta,
            c.gamma_f,
            self.rms_error,
            self.max_abs_error,
            self.peak_effort,
            self.u_total_variation_rate,
            self.clipped_share,
            self.diverged,
        ]


def cell_member(scenario: Scenario, cell: Cell) -> Member:
    """The scenario with the cell's period and gains."""
    controller = scenario.controller.with_values(lambda_=cell.lambda_, eta=cell.eta, gamma_f=cell.gamma_f)
    return Member(controller, replace(scenario.rig, period=cell.period))


def sweep(
    scenario: Scenario,
    cells: list[Cell],
    *,
    duration: float,
    window: float,
    diverge_error: float = 1.0,
    scheduler: str | None = None,
    security: Any = None,
) -> list[CellResult]:
    """Run every cell in the batched loop (on the cluster at ``scheduler`` if given), in the order of ``cells``."""
    positive("duration", duration)
    if not 0.0 < window <= duration:
        raise InvalidArgumentError(f"window must be in (0, duration], got {window}")
    members = [cell_member(scenario, cell) for cell in cells]
    results = evaluate(
        members, duration=duration, window=window, diverge_error=diverge_error, scheduler=scheduler, security=security
    )
    return [
        CellResult(
            cell,
            r.rms_error,
            r.max_abs_error,
            r.peak_effort,
            r.u_total_variation_rate,
            r.clipped_share,
            r.diverged,
        )
        for cell, r in zip(cells, results, strict=True)
    ]


def write_csv(path: Path, results: list[CellResult]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        writer.writerows(result.row() for result in results)


def write_png(path: Path, results: list[CellResult], *, title: str) -> None:
    """One heat map per (period, gamma): log10 RMS error over lambda x eta, X on diverged cells."""
    # Imported here: matplotlib costs a second, and only this sub-command plots.
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    periods = sorted({r.cell.period for r in results}, reverse=True)
    gammas = sorted({r.cell.gamma_f for r in results})
    lambdas = sorted({r.cell.lambda_ for r in results})
    etas = sorted({r.cell.eta for r in results})
    by_key = {(r.cell.period, r.cell.gamma_f, r.cell.lambda_, r.cell.eta): r for r in results}
    finite = [math.log10(r.rms_error) for r in results if not r.diverged and r.rms_error > 0.0]
    low, high = (min(finite), max(finite)) if finite else (-4.0, 0.0)
    fig, axes = plt.subplots(
        len(periods),
        len(gammas),
        figsize=(3.2 * len(gammas) + 1.5, 2.8 * len(periods) + 0.8),
        squeeze=False,
        layout="constrained",
    )
    image = None
    for i, period in enumerate(periods):
        for j, gamma in enumerate(gammas):
            ax = axes[i][j]
            grid = np.full((len(etas), len(lambdas)), np.nan)
            for a, lam in enumerate(lambdas):
                for b, eta in enumerate(etas):
                    r = by_key.get((period, gamma, lam, eta))
                    if r is None:
                        continue
                    if r.diverged:
                        ax.text(a, b, "X", ha="center", va="center", color="red", fontsize=12)
                    elif r.rms_error > 0.0:
                        grid[b, a] = math.log10(r.rms_error)
                        ax.text(a, b, f"{r.rms_error:.1e}", ha="center", va="center", fontsize=6)
            image = ax.imshow(grid, origin="lower", cmap="viridis_r", vmin=low, vmax=high, aspect="auto")
            ax.set_xticks(range(len(lambdas)), [f"{v:g}" for v in lambdas])
            ax.set_yticks(range(len(etas)), [f"{v:g}" for v in etas])
            ax.set_xlabel("lambda [1/s]")
            ax.set_ylabel("eta [1/s]")
            ax.set_title(f"T = {period * 1e3:g} ms, gamma_f = {gamma:g}", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=axes, label="log10 RMS error [rad] (X = diverged)")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sweep(args: argparse.Namespace) -> int:
    scheduler, security = cluster_from_args(args)
    scenario = load_scenario(args.scenario)
    c = scenario.controller
    gammas = args.gamma if args.gamma else sorted({0.0, c.gamma_f})
    cells = [
        Cell(period, lam, eta, gamma)
        for period, lam, eta, gamma in itertools.product(args.periods, args.lambda_, args.eta, gammas)
    ]
    for value in (*args.periods, *args.lambda_, *args.eta):
        positive("grid value", value)
    started = time.perf_counter()
    results = sweep(
        scenario,
        cells,
        duration=args.duration,
        window=args.window,
        diverge_error=args.diverge_error,
        scheduler=scheduler,
        security=security,
    )
    wall = time.perf_counter() - started
    write_csv(args.csv, results)
    write_png(
        args.png,
        results,
        title=f"{args.scenario.name}: RMS error over the last {args.window:g} s of {args.duration:g} s",
    )
    stable = [r for r in results if not r.diverged]
    print(f"{len(results)} runs in {wall:.0f} s: {len(stable)} bounded, {len(results) - len(stable)} diverged")
    if stable:
        best = min(stable, key=lambda r: r.rms_error)
        b = best.cell
        print(
            f"best: T = {b.period:g} s, lambda = {b.lambda_:g}, eta = {b.eta:g}, gamma_f = {b.gamma_f:g}: "
            f"RMS error {best.rms_error:.3g} rad, max {best.max_abs_error:.3g} rad, "
            f"peak effort {best.peak_effort:.3g} N m, chatter {best.u_total_variation_rate:.3g} N m/s, "
            f"clipped {100 * best.clipped_share:.1f} % of the window's steps"
        )
    print(f"wrote {args.csv} and {args.png}")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sub = subparsers.add_parser("sweep", help="grid of closed-loop runs over period and gains: CSV + PNG map")
    sub.add_argument("scenario", type=Path, help="parameter YAML with fjr_controller and fjr_plant_sim sections")
    sub.add_argument("--periods", type=float, nargs="+", default=list(DEFAULT_PERIODS), help="control periods, s")
    sub.add_argument("--lambda", dest="lambda_", type=float, nargs="+", default=list(DEFAULT_LAMBDAS), help="1/s")
    sub.add_argument("--eta", type=float, nargs="+", default=list(DEFAULT_ETAS), help="1/s")
    sub.add_argument("--gamma", type=float, nargs="+", help="gamma_f values (default: 0 and the scenario's)")
    sub.add_argument("--duration", type=float, default=8.0, help="simulated seconds per run (default 8)")
    sub.add_argument("--window", type=float, default=2.0, help="metrics over the last WINDOW s (default 2)")
    sub.add_argument("--diverge-error", type=float, default=1.0, help="max error counted as divergence, rad")
    add_scheduler_options(sub)
    sub.add_argument("--csv", type=Path, default=Path("sweep.csv"), help="output CSV (default sweep.csv)")
    sub.add_argument("--png", type=Path, default=Path("sweep.png"), help="output PNG (default sweep.png)")
    sub.set_defaults(handler=_sweep)
