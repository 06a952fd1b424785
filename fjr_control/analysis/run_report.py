"""``fjr analyze BAG --report DIR``: report.md, metrics.json and the figures of any recorded run.

The figures are those of plots.py (3-5, 7, and 8 when the law used an estimated
state; 6 when a second run is compared); report.md gives the metrics over the
whole run and over the converged window (t >= ``converged_from`` to the end),
and says what each figure shows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from fjr_control.analysis.bagdata import RunData
from fjr_control.analysis.estimate import estimate_series
from fjr_control.analysis.metrics import compute_metrics, series
from fjr_control.core.errors import FjrError

_ROWS = (
    ("rms_error", "RMS link-angle error", "rad", True),
    ("max_abs_error", "max \\|link-angle error\\|", "rad", True),
    ("settling_time", "settling time into the band", "s", False),
    ("peak_effort", "peak \\|effort\\|", "N m", False),
    ("rms_effort", "RMS effort", "N m", False),
    ("clipped_share", "share of clipped steps", "1", False),
    ("u_total_variation_rate", "command total variation rate", "N m/s", False),
    ("f_error_rms", "RMS f_hat - f", "rad/s^4", True),
    ("f_error_max", "max \\|f_hat - f\\|", "rad/s^4", True),
    ("m_error_rms", "RMS m_hat - m", "rad/(N m s^4)", True),
    ("m_error_max", "max \\|m_hat - m\\|", "rad/(N m s^4)", True),
)
_CAPTIONS = {
    "fig3_tracking.png": "link angle y against the reference yd; below, the error over the converged window",
    "fig4_f_estimate.png": "f_hat against the true f: the start on a symmetric-log axis, then the converged window",
    "fig5_m_estimate.png": "m_hat against the true m: the start on a symmetric-log axis, then the converged window",
    "fig6_error_compare.png": "the tracking errors of the two runs, linear and |e| on a log scale",
    "fig7_command.png": "the command before and after its limit, the limit, and the share of clipped steps",
    "fig8_state_estimate.png": "measured against estimated link angle and velocity (the state estimator's run)",
}


def json_safe(value: Any) -> Any:
    """NaN and infinities are not JSON: null instead."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    return value


def _fmt(value: float | None, unit: str) -> str:
    if value is None:
        return "n/a"
    return f"{value:.3g} {unit}" if math.isfinite(value) else str(value)


def metrics_table(metrics: dict[str, Any]) -> list[str]:
    """Markdown rows: each metric over the whole run and, where it has one, over the converged window."""
    converged = metrics.get("converged") or {}
    lines = ["| | whole run | converged window |", "|---|---|---|"]
    for key, label, unit, windowed in _ROWS:
        lines.append(f"| {label} | {_fmt(metrics[key], unit)} | {_fmt(converged.get(key), unit) if windowed else ''} |")
    return lines


def write_run_report(
    run: RunData,
    directory: Path,
    *,
    label: str,
    band: float,
    converged_from: float,
    window: tuple[float, float] | None = None,
    compare: tuple[str, RunData] | None = None,
    effort_limit: float | None = None,
) -> tuple[list[Path], list[str]]:
    """Write the figures, metrics.json and report.md of ``run`` into ``directory``; (paths written, notes)."""
    from fjr_control.analysis.plots import write_comparison, write_figures  # noqa: PLC0415 - matplotlib is slow

    metrics = compute_metrics(run, window=window, band=band, converged_from=converged_from)
    estimate = estimate_series(run)
    written, notes = write_figures(
        series(run),
        directory,
        label=label,
        converged_from=converged_from,
        effort_limit=effort_limit,
        estimate=estimate,
    )
    out: dict[str, Any] = {"run": metrics}
    if compare is not None:
        other_label, other = compare
        written.append(write_comparison([(label, series(run)), (other_label, series(other))], directory))
        out["compare"] = compute_metrics(other, window=window, band=band, converged_from=converged_from)
    converged = metrics["converged"]
    span = (
        f"[{converged['window'][0]:g}, {converged['window'][1]:g}] s"
        if converged
        else f"none (the run ends before t = {converged_from:g} s)"
    )
    lines = [
        f"# Run {label}",
        "",
        f"Bag `{run.path}`: {metrics['samples']} control steps"
        + (f" over [{window[0]:g}, {window[1]:g}] s" if window else "")
        + f", settling band {band:g} rad.",
        f"Converged window: from t = {converged_from:g} s (after the start transient) to the end, here {span}. "
        "Times are seconds since the controller's first active step.",
        "",
        *metrics_table(metrics),
    ]
    if metrics["missing_topics"]:
        lines += ["", f"Missing topics: {', '.join(metrics['missing_topics'])}."]
    if estimate is None:
        lines += ["", "The law used the measured state (no state estimator): no figure 8."]
    lines += ["", "## Figures", ""]
    lines += [f"- `{p.name}`: {_CAPTIONS.get(p.name, '')}" for p in written]
    lines += [f"- not written: {note}" for note in notes]
    try:
        (directory / "metrics.json").write_text(json.dumps(json_safe(out), indent=2, allow_nan=False) + "\n")
        (directory / "report.md").write_text("\n".join(lines) + "\n")
    except OSError as exc:
        raise FjrError(f"cannot write the report into {directory}: {exc.strerror or exc}") from exc
    return [*written, directory / "metrics.json", directory / "report.md"], notes
