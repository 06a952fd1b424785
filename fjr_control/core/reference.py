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
    # Written out (no loops): v = c_0 + tau 0, then v = c + v tau for each next c, as v tau + c
    # (IEEE addition commutes, bit for bit); the head of each polynomial, then its tail.
    a, b, c, d, e = _SMOOTH_STEP_HORNER
    t = tau
    va = ((((a[0] + t * 0) * t + a[1]) * t + a[2]) * t + a[3]) * t + a[4]
    vb = ((((b[0] + t * 0) * t + b[1]) * t + b[2]) * t + b[3]) * t + b[4]
    vc = ((((c[0] + t * 0) * t + c[1]) * t + c[2]) * t + c[3]) * t + c[4]
    vd = ((((d[0] + t * 0) * t + d[1]) * t + d[2]) * t + d[3]) * t + d[4]
    ve = ((((e[0] + t * 0) * t + e[1]) * t + e[2]) * t + e[3]) * t + e[4]
    return [
        ((((va * t + a[5]) * t + a[6]) * t + a[7]) * t + a[8]) * t + a[9],
        (((vb * t + b[5]) * t + b[6]) * t + b[7]) * t + b[8],
        ((vc * t + c[5]) * t + c[6]) * t + c[7],
        (vd * t + d[5]) * t + d[6],
        ve * t + e[5],
    ]


def blend_values(r: Sequence[Any], start: Any, ramp_time: float, t: float) -> list[Any]:
    r"""The derivatives of ``SmoothStartReference`` at t < ``ramp_time`` from r, its base's five.

    .. math:: y_d^{(n)} = [n = 0]\, y_0 + \sum_{k=0}^{n} \binom{n}{k}
        \frac{\sigma^{(k)}(t / T_r)}{T_r^k}\, (r - y_0)^{(n-k)}

    Five floats for a float ``start``; five (N,) arrays for an (N,) array of start angles (a batch).
    """
    tau = max(t, 0.0) / ramp_time
    v0, v1, v2, v3, v4 = smooth_step_derivatives(tau)
    # sigma^(k) / T_r^k (T_r^0 = 1 and T_r^1 = T_r exactly: the quotients by them are the values).
    s0, s1, s2, s3, s4 = v0, v1 / ramp_time, v2 / ramp_time**2, v3 / ramp_time**3, v4 / ramp_time**4
    d0, d1, d2, d3, d4 = r[0] - start, r[1], r[2], r[3], r[4]
    # Leibniz' rule written out, each sum from 0 in the order of k, each term (binom(n, k) sigma_k) d_(n-k):
    # the operations of sum() over the terms (a coefficient 1 multiplies exactly), without its generators.
    return [
        start + s0 * d0,
        0 + s0 * d1 + s1 * d0,
        0 + s0 * d2 + 2 * s1 * d1 + s2 * d0,
        0 + s0 * d3 + 3 * s1 * d2 + 3 * s2 * d1 + s3 * d0,
        0 + s0 * d4 + 4 * s1 * d3 + 6 * s2 * d2 + 4 * s3 * d1 + s4 * d0,
    ]


def smooth_start_blend(r: Vector, start: Any, ramp_time: float, t: float) -> Any:
    """The derivatives of ``SmoothStartReference`` from those of its base, r (5,), at t (``blend_values``).

    (5,) for a float ``start``; (5, N) for an (N,) array of start angles (a batch, fjr_control/batch/).
    """
    if ramp_time == 0.0 or t >= ramp_time:
        return r if not isinstance(start, np.ndarray) else np.repeat(r[:, None], start.shape[0], axis=1)
    return np.array(blend_values(r.tolist(), start, ramp_time, t))
