"""The report's figures from recorded runs (matplotlib, Agg backend: no display needed).

fig3_tracking.png (y against yd), fig4_f_estimate.png (f_hat against f),
fig5_m_estimate.png (m_hat against m) from one run, and fig6_error_compare.png
(the tracking errors of two runs, e.g. PI against the adaptive law).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from fjr_control.analysis.metrics import Series
from fjr_control.core.errors import FjrError

DPI = 120


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as exc:
        raise FjrError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return path


def write_figures(s: Series, directory: Path, *, label: str = "") -> tuple[list[Path], list[str]]:
    """Figures 3-5 that ``s`` has data for; returns (written paths, reasons for the ones skipped)."""
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    skipped: list[str] = []
    title = f" ({label})" if label else ""
    if s.t is not None and s.y is not None and s.yd is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(s.t, s.yd, "--", label="reference $y_d$")
        ax.plot(s.t, s.y, label="link angle $y$")
        ax.set(xlabel="time t [s]", ylabel="angle [rad]", title=f"Link-angle tracking{title}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        written.append(_save(fig, directory / "fig3_tracking.png"))
    else:
        skipped.append("fig3_tracking.png needs fjr_controller/state")
    for name, hat, true, symbol, unit in (
        ("fig4_f_estimate.png", s.f_hat, s.f, "f", "rad/s$^4$"),
        ("fig5_m_estimate.png", s.m_hat, s.m, "m", "rad/(N m s$^4$)"),
    ):
        if s.est_t is None or hat is None or true is None:
            skipped.append(f"{name} needs fjr_controller/state and fjr_plant_sim/ground_truth")
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(s.est_t, true, "--", label=f"true ${symbol}$")
        ax.plot(s.est_t, hat, label=f"estimate $\\hat{{{symbol}}}$")
        ax.set(xlabel="time t [s]", ylabel=f"${symbol}$ [{unit}]", title=f"Estimate of ${symbol}${title}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        written.append(_save(fig, directory / name))
    return written, skipped


def write_comparison(runs: Sequence[tuple[str, Series]], directory: Path) -> Path:
    """fig6: the tracking errors of the runs overlaid, linear and |e| on a log scale."""
    directory.mkdir(parents=True, exist_ok=True)
    fig, (lin, log) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for label, s in runs:
        e = s.e
        if s.t is None or e is None:
            plt.close(fig)
            raise FjrError(f"{label}: the error comparison needs fjr_controller/state")
        lin.plot(s.t, e, label=label)
        log.semilogy(s.t, np.maximum(np.abs(e), 1e-12), label=label)
    lin.set(ylabel="error $e = y - y_d$ [rad]", title="Tracking error")
    log.set(xlabel="time t [s]", ylabel="$|e|$ [rad]")
    for ax in (lin, log):
        ax.grid(True, alpha=0.3)
        ax.legend()
    return _save(fig, directory / "fig6_error_compare.png")
