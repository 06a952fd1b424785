"""Desired link trajectories with their first four derivatives in closed form.

The law of eq. (12) needs yd and yd' .. yd''''; both references return
``derivatives(t)`` = [yd, yd', yd'', yd''', yd''''] at time t (s) since the
reference started.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from fjr_control.core.plant import Vector
from fjr_control.core.validation import finite_scalar, non_negative


class Reference(Protocol):
    """Anything that gives yd and its first four derivatives."""

    def derivatives(self, t: float) -> Vector:
        """Return [yd, yd', yd'', yd''', yd''''] at t (s)."""
        ...

    def derivative_values(self, t: float) -> list[float]:
        """``derivatives`` as five floats, for a t the caller has checked (a finite float)."""
        ...


class SineReference:
    """yd(t) = a + b sin(w t) (section 4: a = b = 2 pi rad, w = 5 rad/s)."""

    def __init__(self, *, offset: float = 2.0 * math.pi, amplitude: float = 2.0 * math.pi, frequency: float = 5.0):
        self.offset = finite_scalar("offset", offset)
        self.amplitude = finite_scalar("amplitude", amplitude)
        self.frequency = finite_scalar("frequency", frequency)

    def derivatives(self, t: float) -> Vector:
        return np.array(self.derivative_values(finite_scalar("t", t)))

    def derivative_values(self, t: float) -> list[float]:
        """``derivatives`` as five floats, for a t the caller has checked (a finite float)."""
        w = self.frequency
        b = self.amplitude
        sin_wt = math.sin(w * t)
        cos_wt = math.cos(w * t)
        return [
            self.offset + b * sin_wt,
            b * w * cos_wt,
            -b * w**2 * sin_wt,
            -b * w**3 * cos_wt,
            b * w**4 * sin_wt,
        ]


# Coefficients of the degree-9 smooth step: sigma(0) = 0, sigma(1) = 1 and
# its first four derivatives vanish at both ends, so yd'''' stays continuous.
_SMOOTH_STEP = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_SMOOTH_STEP_DERIVS = [_SMOOTH_STEP.deriv(k) for k in range(5)]


class SmoothStartReference:
    """Blend from a start angle y0 (at rest) into a base reference over ``ramp_time``.

    yd(t) = y0 + sigma(t / Tr) (r(t) - y0), with sigma the degree-9 smooth step.
    At t = 0, yd = y0 and yd' .. yd'''' = 0, so a rig at rest starts on the
    sliding surface (s(0) = 0) instead of with the report's -2 pi step; for
    t >= Tr it is the base reference exactly. Derivatives by Leibniz' rule.
    """

    def __init__(self, base: SineReference, *, start: float, ramp_time: float):
        self.base = base
        self.start = finite_scalar("start", start)
        self.ramp_time = non_negative("ramp_time", ramp_time)

    def derivatives(self, t: float) -> Vector:
        t = finite_scalar("t", t)
        out: Vector = smooth_start_blend(self.base.derivatives(t), self.start, self.ramp_time, t)
        return out

    def derivative_values(self, t: float) -> list[float]:
        """``derivatives`` as five floats, for a t the caller has checked (a finite float)."""
        if self.ramp_time == 0.0 or t >= self.ramp_time:  # smooth_start_blend returns the base as it is
            return self.base.derivative_values(t)
        values: list[float] = self.derivatives(t).tolist()
        return values


def smooth_start_blend(r: Vector, start: Any, ramp_time: float, t: float) -> Any:
    """The derivatives of ``SmoothStartReference`` from those of its base, r (5,), at t.

    (5,) for a float ``start``; (5, N) for an (N,) array of start angles (a batch, fjr_control/batch/).
    """
    if ramp_time == 0.0 or t >= ramp_time:
        return r if not isinstance(start, np.ndarray) else np.repeat(r[:, None], start.shape[0], axis=1)
    tau = max(t, 0.0) / ramp_time
    sigma = [float(_SMOOTH_STEP_DERIVS[k](tau)) / ramp_time**k for k in range(5)]
    diff: list[Any] = [r[0] - start, *r[1:].tolist()]
    out = np.empty((5, *np.shape(start)))
    out[0] = start + sigma[0] * diff[0]
    for n in range(1, 5):
        out[n] = sum(math.comb(n, k) * sigma[k] * diff[n - k] for k in range(n + 1))
    return out
