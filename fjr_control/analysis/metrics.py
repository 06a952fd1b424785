"""Metrics of a run (numpy only): tracking error, settling, effort, estimate errors.

``tracking_metrics`` is the one computation of the error and effort figures,
from arrays: ``fjr simulate`` and ``fjr sweep`` call it on the offline loop's
series, ``compute_metrics`` (``fjr analyze``, ``fjr demo``) on a recorded
bag's. They differ only in what a non-finite sample means (``non_finite``).

For a recorded run, times are seconds since the reference start (t = 0 at the controller's first
active step): the ``t`` field of ``fjr_controller/state``, and for other
topics their stamp minus the stamp of that step. Without the controller state
the time axis starts at the first ``joint_states`` stamp (else the first
command), and the error metrics are missing (they need yd).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # the offline commands use this module without reading bags (rosbags is slow to import)
    from fjr_control.analysis.bagdata import Records, RunData
from fjr_control.wire import CONTROLLER_STATE, GROUND_TRUTH, JOINT_COMMANDS, ns_seconds, seconds_ns

DEFAULT_BAND = 1e-2  # rad, settling band of the link-angle error
CONVERGED_FROM = 1.0  # s: the converged window is t >= this, to the end of the run
Array = NDArray[np.float64]
NonFinite = Literal["skip", "nan", "inf"]


@dataclass(frozen=True)
class Series:
    """The time series the metrics and figures use; None where the bag lacks the topic."""

    t: Array | None  # s, controller state time
    y: Array | None  # rad
    yd: Array | None  # rad
    u_t: Array | None  # s, command times
    u: Array | None  # N m
    est_t: Array | None  # s, times where both the estimate and the truth exist
    f_hat: Array | None
    f: Array | None
    m_hat: Array | None
    m: Array | None
    # The controller's command at each step of ``t``: published (after the limit), before it, clipped (1/0).
    u_state: Array | None = None
    u_raw: Array | None = None
    saturated: Array | None = None

    @property
    def e(self) -> Array | None:
        return None if self.y is None or self.yd is None else self.y - self.yd


def _reference_stamp_ns(run: RunData) -> int | None:
    """Stamp (ns) of t = 0."""
    if run.state is not None and len(run.state) and run.state.get("t") is not None:
        t = run.state.columns["t"]
        return int(run.state.stamp_ns[0]) - seconds_ns(float(t[0]))
    if run.joint_stamp_ns is not None and len(run.joint_stamp_ns):
        return int(run.joint_stamp_ns[0])
    if run.command_stamp_ns is not None and len(run.command_stamp_ns):
        return int(run.command_stamp_ns[0])
    return None


def _seconds(stamp_ns: NDArray[np.int64], reference_ns: int) -> Array:
    seconds: Array = ns_seconds((stamp_ns - reference_ns).astype(np.float64))
    return seconds


def _column(records: Records, name: str, index: NDArray[np.intp]) -> Array | None:
    values = records.get(name)
    return None if values is None else values[index]


def series(run: RunData) -> Series:
    reference = _reference_stamp_ns(run)
    t = y = yd = None
    if run.state is not None and len(run.state):
        t, y, yd = run.state.get("t"), run.state.get("y"), run.state.get("yd")
    u_t = u = None
    if run.command_effort is not None and run.command_stamp_ns is not None and reference is not None:
        # A state resent in lockstep is answered again with its stamp: one command per control instant.
        stamp, first = np.unique(run.command_stamp_ns, return_index=True)
        u_t, u = _seconds(stamp, reference), run.command_effort[first]
    est_t = f_hat = f = m_hat = m = None
    if run.state is not None and run.truth is not None and len(run.state) and len(run.truth) and reference is not None:
        # Estimate and truth belong to the same step when their stamps are equal.
        _, i_state, i_truth = np.intersect1d(run.state.stamp_ns, run.truth.stamp_ns, return_indices=True)
        est_t = _seconds(run.state.stamp_ns[i_state], reference)
        f_hat, m_hat = _column(run.state, "f_hat", i_state), _column(run.state, "m_hat", i_state)
        f, m = _column(run.truth, "f", i_truth), _column(run.truth, "m", i_truth)
    u_state = u_raw = saturated = None
    if t is not None and run.state is not None:
        u_state, u_raw, saturated = run.state.get("u"), run.state.get("u_raw"), run.state.get("saturated")
    return Series(t, y, yd, u_t, u, est_t, f_hat, f, m_hat, m, u_state, u_raw, saturated)


def _in_window(t: Array, window: tuple[float, float] | None) -> NDArray[np.bool_]:
    if window is None:
        return np.ones(t.shape, dtype=bool)
    return (t >= window[0]) & (t <= window[1])


def _rms(x: Array) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _max_abs(x: Array) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else None


def settling_time(t: Array, e: Array, band: float) -> float | None:
    """First time after which |e| stays within ``band`` (rad) to the end; None if it never does."""
    outside = np.flatnonzero(~(np.abs(e) <= band))  # NaN counts as outside
    if outside.size == 0:
        return float(t[0]) if t.size else None
    last = int(outside[-1])
    return float(t[last + 1]) if last + 1 < t.size else None


def command_chatter(t: Array, u: Array, saturated: Array | None = None) -> dict[str, float | None]:
    r"""Chatter of a command series: its total variation per second and the share of clipped steps.

    .. math:: \mathrm{TV}/s = \frac{\sum_k |u_{k+1} - u_k|}{t_{N-1} - t_0}

    (N m/s; a smooth command of amplitude A at frequency w gives 2 A w / pi,
    noise of std sigma at period T about 2 sigma / (sqrt(pi) T)).
    ``saturated`` (nonzero = the command was clipped) gives the clipped share;
    without it that share is None. Non-finite samples are dropped.
    """
    keep = np.isfinite(t) & np.isfinite(u)
    t_k, u_k = t[keep], u[keep]
    out: dict[str, float | None] = {"u_total_variation_rate": None, "clipped_share": None}
    if t_k.size >= 2 and t_k[-1] > t_k[0]:
        out["u_total_variation_rate"] = float(np.sum(np.abs(np.diff(u_k))) / (t_k[-1] - t_k[0]))
    if saturated is not None:
        flags = saturated[keep]
        flags = flags[np.isfinite(flags)]
        if flags.size:
            out["clipped_share"] = float(np.mean(flags != 0.0))
    return out


def _strict(x: Array, reduce: Any, non_finite: NonFinite) -> float:
    """``reduce`` of all of ``x``: NaN propagates ("nan", NaN also when empty), or inf if any is not finite."""
    if non_finite == "inf" and not (x.size and np.all(np.isfinite(x))):
        return math.inf
    return float(reduce(x)) if x.size else math.nan


def tracking_metrics(
    t: Array | None,
    e: Array | None,
    u_t: Array | None = None,
    u: Array | None = None,
    *,
    window: tuple[float, float] | None = None,
    band: float = DEFAULT_BAND,
    effort_window: bool = True,
    non_finite: NonFinite = "skip",
) -> dict[str, Any]:
    """RMS and max of the tracking error ``e`` (rad) over ``window`` (s, both ends in), its settling time, effort.

    ``non_finite`` says what a NaN or infinite error sample means: "skip" leaves it out (a
    figure with no finite sample is None: a recorded run); "nan" lets it through, so a run
    that diverged inside the window has NaN figures (``fjr simulate``); "inf" makes both
    figures infinite (``fjr sweep``, whose diverged cells must sort last). The peak and RMS
    effort are over ``window`` too, or over the whole run without ``effort_window``; "skip"
    leaves non-finite efforts out, the others only NaN ones (the loop's unrun steps).
    Without ``t`` and ``e`` (a bag without the controller state) the error figures are None.
    """
    out: dict[str, Any] = dict.fromkeys(
        ("rms_error", "max_abs_error", "settling_time", "peak_effort", "rms_effort"), None
    ) | {"samples": 0}
    if t is not None and e is not None:
        keep = _in_window(t, window)
        t_w, e_w = t[keep], e[keep]
        out["samples"] = int(t_w.size)
        if non_finite == "skip":
            out["rms_error"], out["max_abs_error"] = _rms(e_w), _max_abs(e_w)
        else:
            out["rms_error"] = _strict(e_w, lambda x: np.sqrt(np.mean(x**2)), non_finite)
            out["max_abs_error"] = _strict(e_w, lambda x: np.max(np.abs(x)), non_finite)
        out["settling_time"] = settling_time(t_w, e_w, band)
    if u_t is not None and u is not None:
        u_w = u[_in_window(u_t, window)] if effort_window else u
        if non_finite == "skip":
            out["peak_effort"], out["rms_effort"] = _max_abs(u_w), _rms(u_w)
        else:
            out["peak_effort"] = float(np.nanmax(np.abs(u_w)))
            out["rms_effort"] = _rms(u_w)
    return out


def _estimate_errors(s: Series, window: tuple[float, float] | None) -> dict[str, float | None]:
    out: dict[str, float | None] = dict.fromkeys(("f_error_rms", "f_error_max", "m_error_rms", "m_error_max"))
    if s.est_t is not None:
        keep = _in_window(s.est_t, window)
        if s.f_hat is not None and s.f is not None:
            out["f_error_rms"], out["f_error_max"] = _rms((s.f_hat - s.f)[keep]), _max_abs((s.f_hat - s.f)[keep])
        if s.m_hat is not None and s.m is not None:
            out["m_error_rms"], out["m_error_max"] = _rms((s.m_hat - s.m)[keep]), _max_abs((s.m_hat - s.m)[keep])
    return out


def compute_metrics(
    run: RunData,
    *,
    window: tuple[float, float] | None = None,
    band: float = DEFAULT_BAND,
    converged_from: float = CONVERGED_FROM,
) -> dict[str, Any]:
    """All metrics the bag allows; a missing one is None, with its topic in ``missing_topics``.

    ``converged`` holds the error and estimate figures over the converged window, t >=
    ``converged_from`` (s) to the end of the run (within ``window`` when one is given): a start
    transient (f_hat of 1e13 rad/s^4 in the first millisecond) would rule the whole run's RMS.
    It is None when the run ends before ``converged_from``.
    """
    s = series(run)
    out: dict[str, Any] = {
        "bag": str(run.path),
        "window": list(window) if window else None,
        "band": band,
        "missing_topics": run.missing_topics,
        "message_counts": dict(run.message_counts),
        "samples": 0,
        "duration": None,
        "rms_error": None,
        "max_abs_error": None,
        "settling_time": None,
        "peak_effort": None,
        "rms_effort": None,
        "f_error_rms": None,
        "f_error_max": None,
        "m_error_rms": None,
        "m_error_max": None,
        "u_total_variation_rate": None,
        "clipped_share": None,
        "converged_from": converged_from,
        "converged": None,
    }
    e = s.e
    if run.state is not None and len(run.state) and s.t is not None:
        # The controller's own record: its command and whether it was clipped, at each step.
        u_state, clipped = run.state.get("u"), run.state.get("saturated")
        if u_state is not None:
            keep = _in_window(s.t, window)
            out.update(command_chatter(s.t[keep], u_state[keep], None if clipped is None else clipped[keep]))
    out.update(tracking_metrics(s.t if e is not None else None, e, s.u_t, s.u, window=window, band=band))
    if s.t is not None and e is not None and s.t.size:
        out["duration"] = float(s.t[-1] - s.t[0])
    if out["duration"] is None and s.u_t is not None and s.u is not None and s.u_t.size:
        out["duration"] = float(s.u_t[-1] - s.u_t[0])
    out.update(_estimate_errors(s, window))
    times = [x for x in (s.t, s.est_t) if x is not None and x.size]
    end = max((float(x[-1]) for x in times), default=-math.inf)
    if end > converged_from:
        lo, hi = (converged_from, end) if window is None else (max(converged_from, window[0]), window[1])
        converged = tracking_metrics(s.t if e is not None else None, e, window=(lo, hi), band=band)
        out["converged"] = {
            "window": [lo, hi],
            "samples": converged["samples"],
            "rms_error": converged["rms_error"],
            "max_abs_error": converged["max_abs_error"],
        } | _estimate_errors(s, (lo, hi))
    return out


_NEEDS = {
    "rms_error": CONTROLLER_STATE,
    "max_abs_error": CONTROLLER_STATE,
    "settling_time": CONTROLLER_STATE,
    "peak_effort": JOINT_COMMANDS,
    "rms_effort": JOINT_COMMANDS,
    "f_error_rms": GROUND_TRUTH,
    "f_error_max": GROUND_TRUTH,
    "m_error_rms": GROUND_TRUTH,
    "m_error_max": GROUND_TRUTH,
    "u_total_variation_rate": CONTROLLER_STATE,
    "clipped_share": CONTROLLER_STATE,
}
_ROWS = (
    ("rms_error", "RMS link-angle error", "rad"),
    ("max_abs_error", "max |link-angle error|", "rad"),
    ("settling_time", "settling time into the band", "s"),
    ("peak_effort", "peak |effort|", "N m"),
    ("rms_effort", "RMS effort", "N m"),
    ("f_error_rms", "RMS f_hat - f", "rad/s^4"),
    ("f_error_max", "max |f_hat - f|", "rad/s^4"),
    ("m_error_rms", "RMS m_hat - m", "rad/(N m s^4)"),
    ("m_error_max", "max |m_hat - m|", "rad/(N m s^4)"),
    ("u_total_variation_rate", "command total variation rate", "N m/s"),
    ("clipped_share", "share of clipped steps", "1"),
)


_CONVERGED_ROWS = (
    ("rms_error", "RMS link-angle error", "rad"),
    ("max_abs_error", "max |link-angle error|", "rad"),
    ("f_error_rms", "RMS f_hat - f", "rad/s^4"),
    ("f_error_max", "max |f_hat - f|", "rad/s^4"),
    ("m_error_rms", "RMS m_hat - m", "rad/(N m s^4)"),
    ("m_error_max", "max |m_hat - m|", "rad/(N m s^4)"),
)


def _cell(value: float, unit: str) -> str:
    return f"{value:.4g} {unit}" if math.isfinite(value) else str(value)


def format_table(metrics: dict[str, Any]) -> str:
    """The metrics as an aligned text table; a missing metric says which topic it needs."""
    window = metrics["window"]
    span = f"[{window[0]:g}, {window[1]:g}] s" if window else "the whole run"
    lines = [f"{metrics['bag']}: {metrics['samples']} control steps over {span}, band {metrics['band']:g} rad"]
    for key, label, unit in _ROWS:
        value = metrics[key]
        if value is None:
            topic = _NEEDS[key]
            reason = f"needs {topic}" if topic in metrics["missing_topics"] else "no data"
            if key == "settling_time" and metrics["rms_error"] is not None:
                reason = "not settled"
            text = f"n/a ({reason})"
        else:
            text = _cell(value, unit)
        lines.append(f"  {label:30s} {text}")
    converged = metrics.get("converged")
    if converged is not None:
        lo, hi = converged["window"]
        lines.append(f"  converged window [{lo:g}, {hi:g}] s ({converged['samples']} control steps):")
        for key, label, unit in _CONVERGED_ROWS:
            if converged[key] is not None:
                lines.append(f"    {label:28s} {_cell(converged[key], unit)}")
    elif metrics.get("converged_from") is not None:
        lines.append(f"  converged window: the run ends before t = {metrics['converged_from']:g} s")
    if metrics["missing_topics"]:
        lines.append(f"  missing topics: {', '.join(metrics['missing_topics'])}")
    return "\n".join(lines)
