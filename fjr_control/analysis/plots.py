"""The report's figures from recorded runs (matplotlib, Agg backend: no display needed).

From one run: fig3_tracking.png (y against yd, and the error over the converged
window), fig4_f_estimate.png (f_hat against f), fig5_m_estimate.png (m_hat
against m), fig7_command.png (the command before and after its limit, and the
share of clipped steps) and, for a run whose law used an estimated state,
fig8_state_estimate.png (measured against estimated link angle and velocity).
From two runs: fig6_error_compare.png (their tracking errors, e.g. PI against
the adaptive law).

A run's start (the first ``converged_from`` seconds) can be many orders of
magnitude larger than what follows (f_hat of the report's run peaks at 1e13
rad/s^4 in the first millisecond, then follows f of about 1e6): each such
figure has a panel of the start on a symmetric-log axis, whose linear part is
the scale of the converged window, and a panel of the converged window on its
own linear scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullLocator

from fjr_control.analysis.metrics import CONVERGED_FROM, Array, Series
from fjr_control.core.errors import FjrError

if TYPE_CHECKING:  # estimate.py reads bags (rosbags is slow to import)
    from fjr_control.analysis.estimate import EstimateSeries

DPI = 120
Curve = tuple[Array, Array, str, str]  # t, values, matplotlib format, label
Corner = Literal["upper right", "center right"]  # where a legend goes


def _save(fig: Figure, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as exc:
        raise FjrError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return path


def _figure(rows: int, cols: int = 1, *, height: float = 3.0, suptitle: bool = True) -> tuple[Figure, list[Axes]]:
    # Fixed margins: a layout engine (tight or constrained) lays out every text of the figure again
    # at each draw, and that text layout, not the lines, is most of the time a figure takes.
    width = 7.5 if cols == 1 else 11.0
    height = height if rows > 1 else max(height, 4.0)  # one panel alone (a short run) as tall as before
    fig, axes = plt.subplots(rows, cols, figsize=(width, height * rows))
    top_margin, bottom_margin = (0.75 if suptitle else 0.35) / (height * rows), 0.5 / (height * rows)
    fig.subplots_adjust(
        left=0.9 / width if cols == 1 else 0.08,
        right=0.97,
        top=1.0 - top_margin,
        bottom=bottom_margin,
        hspace=1.25 / height,
        wspace=0.25,
    )
    return fig, list(np.atleast_1d(axes).ravel())


def _finish(ax: Axes, *, ylabel: str, title: str, xlabel: str = "time t [s]", loc: Corner = "upper right") -> None:
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(True, alpha=0.3)
    # An explicit place: "best" tests every point of every line against the legend box.
    ax.legend(loc=loc, fontsize="small")


def _scale(curves: Sequence[Curve], keep: float) -> float:
    """Largest |value| of the curves at t >= ``keep``; 1 where there is none (or it is 0)."""
    peaks = [np.max(np.abs(v[(t >= keep) & np.isfinite(v)]), initial=0.0) for t, v, _, _ in curves]
    peak = float(max(peaks, default=0.0))
    return peak if peak > 0.0 else 1.0


def _plot(ax: Axes, curves: Sequence[Curve], lo: float, hi: float) -> None:
    for t, v, fmt, label in curves:
        keep = (t >= lo) & (t <= hi)
        ax.plot(t[keep], v[keep], fmt, label=label, linewidth=1.2)


def _symlog(ax: Axes, linthresh: float, peak: float) -> None:
    """A symmetric-log y axis, linear within ``linthresh``, with at most about 5 decade ticks a side."""
    ax.set_yscale("symlog", linthresh=linthresh)
    low, high = math.ceil(math.log10(linthresh)), math.ceil(math.log10(max(peak, linthresh)))
    step = max(1, math.ceil((high - low + 1) / 5))
    decades = [10.0**k for k in range(low, high + 1, step)]
    ax.set_yticks([-d for d in reversed(decades)] + [0.0] + decades)
    # Plain labels and no minor ticks: symlog's default mathtext labels and minor ticks cost more than the lines.
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: "0" if value == 0 else f"{value:.0e}"))
    ax.yaxis.set_minor_locator(NullLocator())


def _start_and_converged(
    curves: Sequence[Curve], *, converged_from: float, ylabel: str, title: str, limit: float | None = None
) -> Figure:
    """Two panels: the start [0, converged_from] on a symmetric-log axis, then the converged window.

    The symmetric-log axis is linear within the converged window's scale and logarithmic beyond,
    so a start transient of 1e7 times that scale and the values that follow it both read. A run
    that ends before ``converged_from`` gets one panel of the whole run, on that axis.
    """
    end = max(float(t[-1]) for t, _, _, _ in curves if t.size)
    scale = _scale(curves, converged_from if end > converged_from else 0.0)
    fig, axes = _figure(2 if end > converged_from else 1)
    fig.suptitle(title)
    start = axes[0]
    _plot(start, curves, -np.inf, converged_from)
    peak = _scale(curves, -np.inf)
    if limit is not None:
        peak = max(peak, limit)
    if peak > 10.0 * scale:
        _symlog(start, scale, peak)
        scale_note = f"symmetric-log axis, linear within ±{scale:.3g}"
    else:  # no transient beyond the window's own scale
        scale_note = "linear axis"
    with_limit = [start]
    if len(axes) == 1:
        _finish(start, ylabel=ylabel, title=f"whole run ({scale_note})")
    else:
        _finish(start, ylabel=ylabel, title=f"start, t < {converged_from:g} s ({scale_note})")
        converged = axes[1]
        _plot(converged, curves, converged_from, np.inf)
        _finish(converged, ylabel=ylabel, title=f"converged window, t ≥ {converged_from:g} s (linear axis)")
        if limit is not None and limit < 3 * scale:  # else the limit would flatten the window's curves
            with_limit.append(converged)
    if limit is not None:
        for ax in with_limit:
            ax.axhline(limit, color="k", linestyle=":", linewidth=1.0, label="limit")
            ax.axhline(-limit, color="k", linestyle=":", linewidth=1.0)
            ax.legend(loc="upper right", fontsize="small")
    return fig


def _tracking(s: Series, path: Path, title: str, converged_from: float) -> Path:
    assert s.t is not None and s.y is not None and s.yd is not None
    e = s.y - s.yd
    after = s.t >= converged_from
    fig, axes = _figure(2 if np.any(after) else 1, suptitle=False)
    top = axes[0]
    top.plot(s.t, s.yd, "--", label="reference $y_d$", linewidth=1.2)
    top.plot(s.t, s.y, label="link angle $y$", linewidth=1.2)
    _finish(top, ylabel="angle [rad]", title=f"Link-angle tracking{title}")
    if len(axes) > 1:
        bottom = axes[1]
        bottom.plot(s.t[after], e[after], color="C2", label="error $e = y - y_d$", linewidth=1.0)
        start = e[~after]
        range_note = f"; start: {np.nanmin(start):.3g} .. {np.nanmax(start):.3g} rad" if start.size else ""
        _finish(
            bottom,
            ylabel="error [rad]",
            title=f"error over the converged window, t ≥ {converged_from:g} s{range_note}",
        )
    return _save(fig, path)


def write_command(
    s: Series,
    path: Path,
    *,
    label: str = "",
    converged_from: float = CONVERGED_FROM,
    effort_limit: float | None = None,
) -> Path | None:
    """fig7 alone (e.g. of a second run): the command, its limit, the clipped share; None without the record."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return _command(s, path, f" ({label})" if label else "", converged_from, effort_limit)


def _command(s: Series, path: Path, title: str, converged_from: float, effort_limit: float | None) -> Path | None:
    if s.t is None or s.u_state is None or not s.t.size:
        return None
    curves: list[Curve] = [(s.t, s.u_state, "-", "published $u$")]
    if s.u_raw is not None and np.any(np.isfinite(s.u_raw)):
        curves.append((s.t, s.u_raw, "--", "before the limit $u_{raw}$"))
    limit = effort_limit
    clipped = "share of clipped steps not recorded"
    if s.saturated is not None:
        flags = s.saturated[np.isfinite(s.saturated)]
        if flags.size:
            clipped = f"clipped on {100.0 * float(np.mean(flags != 0.0)):.3g} % of the steps"
        if limit is None and np.any(flags != 0.0):
            # A clipped command sits on the limit: the bag tells the limit whenever it was reached.
            limit = float(np.max(np.abs(s.u_state[s.saturated != 0.0])))
    limit_note = f"limit ±{limit:.3g} N m" if limit is not None else "limit not in the bag (never reached)"
    fig = _start_and_converged(
        curves,
        converged_from=converged_from,
        ylabel="effort [N m]",
        title=f"Command{title}: {limit_note}, {clipped}",
        limit=limit,
    )
    return _save(fig, path)


def write_figures(
    s: Series,
    directory: Path,
    *,
    label: str = "",
    converged_from: float = CONVERGED_FROM,
    effort_limit: float | None = None,
    estimate: EstimateSeries | None = None,
) -> tuple[list[Path], list[str]]:
    """Figures 3-5, 7 and 8 that ``s`` has data for; returns (written paths, reasons for the ones skipped).

    ``effort_limit`` (N m) draws the command's limit in figure 7 (else it is read from the clipped
    steps, when there are any); ``estimate`` gives figure 8.
    """
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    skipped: list[str] = []
    title = f" ({label})" if label else ""
    if s.t is not None and s.y is not None and s.yd is not None and s.t.size:
        written.append(_tracking(s, directory / "fig3_tracking.png", title, converged_from))
    else:
        skipped.append("fig3_tracking.png needs fjr_controller/state")
    for name, hat, true, symbol, unit in (
        ("fig4_f_estimate.png", s.f_hat, s.f, "f", "rad/s$^4$"),
        ("fig5_m_estimate.png", s.m_hat, s.m, "m", "rad/(N m s$^4$)"),
    ):
        if s.est_t is None or hat is None or true is None or not s.est_t.size:
            skipped.append(f"{name} needs fjr_controller/state and fjr_plant_sim/ground_truth")
            continue
        if not np.any(np.isfinite(hat)):
            skipped.append(f"{name}: the run has no estimate of {symbol} (the PI baseline)")
            continue
        finite = true[np.isfinite(true)]
        level = float(np.mean(np.abs(finite))) if finite.size else 0.0
        if level > 0.0 and float(np.ptp(finite)) <= 1e-6 * level:
            # A constant parameter (m of a rigid rig): its estimate's error reads, the two near-equal curves do not.
            curves = [(s.est_t, hat - true, "-", f"$\\hat{{{symbol}}} - {symbol}$")]
            ylabel = f"$\\hat{{{symbol}}} - {symbol}$ [{unit}]"
            what = f"Estimate of ${symbol}${title}: its error, true ${symbol}$ = {level:.4g} (constant)"
        else:
            curves = [(s.est_t, true, "--", f"true ${symbol}$"), (s.est_t, hat, "-", f"estimate $\\hat{{{symbol}}}$")]
            ylabel, what = f"${symbol}$ [{unit}]", f"Estimate of ${symbol}${title}"
        fig = _start_and_converged(curves, converged_from=converged_from, ylabel=ylabel, title=what)
        written.append(_save(fig, directory / name))
    command = _command(s, directory / "fig7_command.png", title, converged_from, effort_limit)
    if command is None:
        skipped.append("fig7_command.png needs fjr_controller/state")
    else:
        written.append(command)
    if estimate is not None:
        written.append(_state_estimate(estimate, directory / "fig8_state_estimate.png", title, converged_from))
    return written, skipped


def _state_estimate(est: EstimateSeries, path: Path, title: str, converged_from: float) -> Path:
    """Measured against estimated link angle and velocity: the last steps overlaid, the errors over the window.

    Against the true state where the bag has the ground truth, else the estimate against the measurement.
    """
    fig, axes = _figure(2, 2, height=3.2, suptitle=False)
    t = est.t
    after = t >= converged_from if t[-1] > converged_from else np.ones(t.shape, dtype=bool)
    truth = est.true_angle is not None and np.any(np.isfinite(est.true_angle))
    for row, (what, unit, measured, estimated, true) in enumerate(
        (
            ("link angle", "rad", est.measured_angle, est.estimated_angle, est.true_angle),
            ("link velocity", "rad/s", est.measured_velocity, est.estimated_velocity, est.true_velocity),
        )
    ):
        overlay, error = axes[2 * row], axes[2 * row + 1]
        # The last steps, where encoder steps, noise and lag show: fewer for the angle, which moves more.
        zoom = t >= t[max(0, t.size - (25 if row == 0 else 100))]
        if measured is not None:
            overlay.step(t[zoom], measured[zoom], where="post", label="measured", linewidth=1.0)
        overlay.plot(t[zoom], estimated[zoom], label="estimated", linewidth=1.2)
        if truth and true is not None:
            overlay.plot(t[zoom], true[zoom], "--", color="k", label="true", linewidth=1.0)
        _finish(overlay, ylabel=f"{what} [{unit}]", title=f"{what}, last {int(np.sum(zoom))} steps{title}")
        window = f"t ≥ {converged_from:g} s" if t[-1] > converged_from else "whole run"
        if truth and true is not None:
            if measured is not None:
                error.plot(t[after], (measured - true)[after], label="measured - true", linewidth=0.8, alpha=0.8)
            error.plot(t[after], (estimated - true)[after], label="estimated - true", linewidth=1.0)
            _finish(error, ylabel=f"error [{unit}]", title=f"{what} error, {window}")
        elif measured is not None:
            error.plot(t[after], (estimated - measured)[after], label="estimated - measured", linewidth=1.0)
            _finish(error, ylabel=f"difference [{unit}]", title=f"{what}: estimate - measurement, {window}")
        else:
            error.set_visible(False)
    return _save(fig, path)


def write_comparison(runs: Sequence[tuple[str, Series]], directory: Path) -> Path:
    """fig6: the tracking errors of the runs overlaid, linear and |e| on a log scale."""
    directory.mkdir(parents=True, exist_ok=True)
    fig, (lin, log) = _figure(2, suptitle=False)
    for label, s in runs:
        e = s.e
        if s.t is None or e is None:
            plt.close(fig)
            raise FjrError(f"{label}: the error comparison needs fjr_controller/state")
        lin.plot(s.t, e, label=label, linewidth=1.2)
        log.semilogy(s.t, np.maximum(np.abs(e), 1e-12), label=label, linewidth=1.0)
    lin.sharex(log)
    _finish(lin, ylabel="error $e = y - y_d$ [rad]", title="Tracking error")
    _finish(log, ylabel="$|e|$ [rad]", title="|e| on a log scale", loc="center right")
    return _save(fig, directory / "fig6_error_compare.png")
