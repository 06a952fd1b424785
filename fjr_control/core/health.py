"""The controller's health over one diagnostics period, for a rig operator (numpy only).

The node reports each callback's wall time and each step's output; once a
period ``summary`` gives the figures and a level. The thresholds (doc/interfaces.md,
"Diagnostics"):

- WARN when the step time p99 is above ``STEP_TIME_WARN`` of the states'
  median stamp interval (the controller is close to not keeping up with the rig);
- WARN when the median stamp interval is more than ``PERIOD_WARN`` off the
  expected period (a rig slower or faster than the controller was set up for,
  or many states lost);
- WARN when more than ``LOST_WARN`` of the states were lost (below);
- WARN when more than ``SATURATED_WARN`` of the steps were clipped at
  ``effort_limit`` (the law asks for more than the motor gives: the Lyapunov
  argument of (15) does not hold over those steps);
- WARN when the largest spring deflection passed ``DEFLECTION_WARN`` of the
  envelope's ``deflection_limit`` (core/safety.py);
- WARN when a learnt quantity passed ``ESTIMATE_WARN`` of its bound
  (core/safety.py; at 1 the controller restarts);
- ERROR is the input status's (a failed step, runaway estimates, disarmed by
  the envelope or by saturation); this one never raises it.

A state is counted lost where an interval is about two periods or more: an
interval dt >= 1.5 T stands for round(dt / T) - 1 lost states, and the
lost share is lost / (lost + intervals).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from fjr_control.core.faults import OK, WARN

STEP_TIME_WARN = 0.5  # of the median stamp interval
PERIOD_WARN = 0.2  # relative difference of the median stamp interval from the expected period
SATURATED_WARN = 0.05  # share of the period's steps
LOST_GAP = 1.5  # periods: an interval this long or longer stands for lost states
LOST_WARN = 0.1  # share of the states lost
DEFLECTION_WARN = 0.5  # of deflection_limit
ESTIMATE_WARN = 0.1  # of the bound of core/safety.py (it trips at 1)


def percentile(values: Sequence[float] | npt.NDArray[np.float64], q: float) -> float:
    """The q-quantile (0 <= q <= 1) of ``values``, linear between the closest ranks (np.percentile's default).

    By a partition, not np.percentile: this runs inside a 1 ms control period, where np.percentile
    costs ~0.2 ms a call and ~40 ms the first time (it imports numpy.ma).
    """
    data = np.asarray(values, dtype=np.float64)
    rank = q * (data.size - 1)
    low = math.floor(rank)
    high = min(low + 1, data.size - 1)
    part = np.partition(data, (low, high))
    return float(part[low] + (part[high] - part[low]) * (rank - low))


@dataclass
class HealthWindow:
    """Per-period accumulators; ``summary`` reads them and starts the next period."""

    # array('d'): an append as cheap as a list's, and read by numpy without a conversion.
    step_times: array[float] = field(default_factory=lambda: array("d"))  # s, wall time of each state's callback
    stamps: array[float] = field(default_factory=lambda: array("d"))  # s, of the states stepped on
    steps: int = 0
    saturated: int = 0
    max_deflection: float = 0.0  # rad, |x1 - x3|
    max_s: float = 0.0  # |s|

    def callback(self, seconds: float) -> None:
        self.step_times.append(seconds)

    def stepped(self, *, stamp: float, saturated: bool, deflection: float, s: float) -> None:
        self.steps += 1
        self.stamps.append(stamp)
        self.saturated += bool(saturated)
        self.max_deflection = max(self.max_deflection, abs(deflection))
        if math.isfinite(s):
            self.max_s = max(self.max_s, abs(s))

    def summary(
        self,
        *,
        period: float,
        deflection_limit: float,
        estimates: dict[str, float],
        ratios: dict[str, float],
        expected_period: float = math.nan,
        clipped_share: float = math.nan,
    ) -> tuple[int, list[str], dict[str, str]]:
        """(level, reasons for a WARN, values as strings) of the period that ends now; then reset.

        ``expected_period`` (s): the rig's period the stamp intervals are measured against (NaN: not
        known yet). ``clipped_share``: the share of clipped commands over the saturation watchdog's
        window (core/handler.py), shown beside this period's own share.
        """
        times = np.frombuffer(self.step_times) if self.step_times else np.zeros(1)
        p50, p99 = percentile(times, 0.5), percentile(times, 0.99)
        intervals = np.diff(np.frombuffer(self.stamps)) if len(self.stamps) > 1 else np.zeros(0)
        intervals = intervals[intervals > 0.0]
        interval = percentile(intervals, 0.5) if intervals.size else math.nan
        interval_p99 = percentile(intervals, 0.99) if intervals.size else math.nan
        lost = lost_share(intervals, expected_period)
        share = self.saturated / self.steps if self.steps else 0.0
        reasons = []
        if self.steps and math.isfinite(interval) and p99 > STEP_TIME_WARN * interval:
            reasons.append(
                f"step time p99 {p99 * 1e3:.3g} ms > {STEP_TIME_WARN:g} of the period {interval * 1e3:.3g} ms"
            )
        if abs(interval - expected_period) > PERIOD_WARN * expected_period:  # False while either is NaN
            reasons.append(f"state interval {interval * 1e3:.3g} ms, expected {expected_period * 1e3:.3g} ms")
        if lost > LOST_WARN:
            reasons.append(f"{lost:.0%} of the states lost")
        if share > SATURATED_WARN:
            reasons.append(f"{share:.0%} of the steps saturated")
        if self.max_deflection > DEFLECTION_WARN * deflection_limit:
            reasons.append(f"spring deflection {self.max_deflection:.3g} rad near its limit {deflection_limit:.3g}")
        near = [k for k, v in ratios.items() if not v <= ESTIMATE_WARN]
        if near:
            reasons.append(f"{', '.join(near)} past {ESTIMATE_WARN:g} of the bound")
        values = {
            "step_rate": f"{self.steps / period:.6g}",  # steps per second of the period
            "step_time_p50_ms": f"{p50 * 1e3:.4g}",
            "step_time_p99_ms": f"{p99 * 1e3:.4g}",
            "state_period_ms": f"{interval * 1e3:.4g}",
            "state_period_p99_ms": f"{interval_p99 * 1e3:.4g}",
            "expected_period_ms": f"{expected_period * 1e3:.4g}",
            "lost_share": f"{lost:.4g}",
            "saturated_share": f"{share:.4g}",
            "clipped_share": f"{clipped_share:.4g}",
            "max_deflection": f"{self.max_deflection:.6g}",
            "max_abs_s": f"{self.max_s:.6g}",
            **{k: f"{v:.6g}" for k, v in estimates.items()},
            **{f"{k}_of_bound": f"{v:.3g}" for k, v in ratios.items()},
        }
        # New arrays: the old ones may still be viewed by numpy (an array in use cannot shrink).
        self.step_times = array("d")
        self.stamps = array("d")
        self.steps = self.saturated = 0
        self.max_deflection = self.max_s = 0.0
        return (WARN if reasons else OK), reasons, values


def lost_share(intervals: npt.NDArray[np.float64], period: float) -> float:
    r"""The share of the states lost, from the stamp intervals ``intervals`` (s) at a rig ``period`` (s).

    .. math:: n_k = \operatorname{round}(\Delta t_k / T) - 1 \text{ where } \Delta t_k \ge 1.5\,T,
              \qquad \text{share} = \frac{\sum n_k}{\sum n_k + N}

    NaN when the period is not known or there is no interval.
    """
    if not (intervals.size and period > 0.0):
        return math.nan
    gaps = intervals[intervals >= LOST_GAP * period]
    lost = float(np.sum(np.rint(gaps / period) - 1.0)) if gaps.size else 0.0
    return lost / (lost + intervals.size)
