"""Desired link trajectories with their first four derivatives in closed form.

The law of eq. (12) needs yd and yd' .. yd''''; both references return
``derivatives(t)`` = [yd, yd', yd'', yd''', yd''''] at time t (s) since the
reference started.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
        w, b = self.frequency, self.amplitude
        # The derivatives' amplitudes, once: b w^k is the left operand of each product below (Python
        # evaluates -b * w**2 * s as ((-b) * w**2) * s), so a step gets the same bits as written out.
        self._scales = (b * w, -b * w**2, -b * w**3, b * w**4)

    def derivatives(self, t: float) -> Vector:
        return np.array(self.derivative_values(finite_scalar("t", t)))

    def derivative_values(self, t: float) -> list[float]:
        r"""``derivatives`` as five floats, for a t the caller has checked (a finite float).

        .. math:: y_d = a + b \sin wt,\quad y_d' = b w \cos wt,\quad y_d'' = -b w^2 \sin wt,\quad
            y_d''' = -b w^3 \cos wt,\quad y_d'''' = b w^4 \sin wt
        """
        sin_wt = math.sin(self.frequency * t)
        cos_wt = math.cos(self.frequency * t)
        s1, s2, s3, s4 = self._scales
        return [self.offset + self.amplitude * sin_wt, s1 * cos_wt, s2 * sin_wt, s3 * cos_wt, s4 * sin_wt]


# Coefficients of the degree-9 smooth step: sigma(0) = 0, sigma(1) = 1 and
# its first four derivatives vanish at both ends, so yd'''' stays continuous.
_SMOOTH_STEP = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_SMOOTH_STEP_DERIVS = [_SMOOTH_STEP.deriv(k) for k in range(5)]
# Each derivative's coefficients as floats, highest power first (Horner's rule on a float).
_SMOOTH_STEP_HORNER = tuple(tuple(reversed(p.coef.tolist())) for p in _SMOOTH_STEP_DERIVS)
# The binomial coefficients of Leibniz' rule for the derivatives 0 .. 4.
_LEIBNIZ = tuple(tuple(math.comb(n, k) for k in range(n + 1)) for n in range(5))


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
        return np.array(self.derivative_values(finite_scalar("t", t)))

    def derivative_values(self, t: float) -> list[float]:
        """``derivatives`` as five floats, for a t the caller has checked (a finite float)."""
        r = self.base.derivative_values(t)
        if self.ramp_time == 0.0 or t >= self.ramp_time:  # the base as it is
            return r
        values: list[float] = blend_values(r, self.start, self.ramp_time, t)
        return values


def smooth_step_derivatives(tau: float) -> list[float]:
    r"""sigma^(k)(tau) for k = 0 .. 4, on a float.

    .. math:: \sigma(\tau) = 126 \tau^5 - 420 \tau^6 + 540 \tau^7 - 315 \tau^8 + 70 \tau^9

    Horner's rule on the coefficients of ``numpy.polynomial.Polynomial.deriv``, in the order of
    numpy's ``polyval`` (c_n + 0 tau, then c_i + c tau): the Polynomial objects' values, bit for
    bit, without their arrays per call.
    """
    out = []
    for coefficients in _SMOOTH_STEP_HORNER:
        value = coefficients[0] + tau * 0
        for c in coefficients[1:]:
            value = c + value * tau
        out.append(value)
    return out


def blend_values(r: Sequence[Any], start: Any, ramp_time: float, t: float) -> list[Any]:
    r"""The derivatives of ``SmoothStartReference`` at t < ``ramp_time`` from r, its base's five.

    .. math:: y_d^{(n)} = [n = 0]\, y_0 + \sum_{k=0}^{n} \binom{n}{k}
        \frac{\sigma^{(k)}(t / T_r)}{T_r^k}\, (r - y_0)^{(n-k)}

    Five floats for a float ``start``; five (N,) arrays for an (N,) array of start angles (a batch).
    """
    tau = max(t, 0.0) / ramp_time
    sigma = [value / ramp_time**k for k, value in enumerate(smooth_step_derivatives(tau))]
    diff: list[Any] = [r[0] - start, *r[1:]]
    out = [start + sigma[0] * diff[0]]
    for n in range(1, 5):
        out.append(sum(c * sigma[k] * diff[n - k] for k, c in enumerate(_LEIBNIZ[n])))
    return out


def smooth_start_blend(r: Vector, start: Any, ramp_time: float, t: float) -> Any:
    """The derivatives of ``SmoothStartReference`` from those of its base, r (5,), at t (``blend_values``).

    (5,) for a float ``start``; (5, N) for an (N,) array of start angles (a batch, fjr_control/batch/).
    """
    if ramp_time == 0.0 or t >= ramp_time:
        return r if not isinstance(start, np.ndarray) else np.repeat(r[:, None], start.shape[0], axis=1)
    return np.array(blend_values(r.tolist(), start, ramp_time, t))
