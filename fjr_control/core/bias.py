"""FAT estimate of the model error in the link acceleration z3 of eq. (7).

The controller computes z3 and z4 from x with *nominal* parameters, so with
a wrong model (or a load that changes) e'' and e''' of the surface (9) are
off by delta3(t) = z3_nominal - x2' and its derivative. The update laws (17)
make the *computed* s go to zero, which then leaves a tracking-error bias of
about 3 delta3 / lambda^2 that no gain of (17) removes. This module learns
delta3 as a function of time with the same orthonormal basis (FAT):

    delta3_hat = w_3^T b(t),   delta4_hat = w_3^T b'(t),   delta5_hat = w_3^T b''(t)
    xi' = z3_nominal - delta3_hat + L (x2 - xi)        (observer of the link velocity)
    w_3' = -gamma_3 b(t) (x2 - xi)

With eps = x2 - xi and delta3 = w_3*^T b: eps' = -(delta3 - delta3_hat) - L eps,
so V3 = eps^2/2 + |w_3 - w_3*|^2/(2 gamma_3) has V3' = -L eps^2 <= 0: the
observer's own Lyapunov argument, independent of the sliding one.
delta4_hat is the derivative of delta3_hat for frozen w_3 (w_3' is dropped,
small once learnt). Explicit Euler, like the update laws (17).

``bias_kernel`` is that step on plain numbers, for one estimator or a batch
(per-member numbers (N,), w (N, n)); the estimator below and the batched
closed loop both call it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from fjr_control.core.basis import FourierBasis
from fjr_control.core.law import _any, _column, row_dot
from fjr_control.core.plant import Vector
from fjr_control.core.validation import finite_scalar


def fourier_derivatives(basis: FourierBasis, t: float) -> tuple[Vector, Vector, Vector]:
    """b(t), b'(t), b''(t) of the real Fourier set (same ordering as ``evaluate``)."""
    b = basis.evaluate(t)
    period = basis.period
    theta = 2.0 * math.pi * (t % period) / period
    scale = math.sqrt(2.0 / period)
    k_cos = np.arange(1, basis.count // 2 + 1, dtype=np.float64)
    k_sin = np.arange(1, (basis.count - 1) // 2 + 1, dtype=np.float64)
    d1 = np.zeros(basis.count)
    d2 = np.zeros(basis.count)
    w_cos = 2.0 * math.pi * k_cos / period
    w_sin = 2.0 * math.pi * k_sin / period
    d1[1::2] = -scale * w_cos * np.sin(k_cos * theta)
    d1[2::2] = scale * w_sin * np.cos(k_sin * theta)
    d2[1::2] = -(w_cos**2) * b[1::2]
    d2[2::2] = -(w_sin**2) * b[2::2]
    return b, d1, d2


class BiasStep(NamedTuple):
    """A proposed step of the estimator (``bias_kernel``): its output and the state it would leave."""

    delta3: Any
    delta4: Any
    delta5: Any
    w: Vector
    xi: Any
    rate: Any


def bias_kernel(
    *,
    gain: Any,
    observer_gain: Any,
    w: Vector,
    xi: Any,
    rate: Any,
    x2: Any,
    z3: Any,
    b: Vector,
    d1: Vector,
    d2: Vector,
    dt: Any,
    adapt: Any,
) -> BiasStep:
    """One explicit-Euler step of the observer xi and of w_3' = -gamma_3 b (x2 - xi); changes nothing.

    ``xi``, ``rate``: the observer and its rate at the last step (``xi = x2``,
    ``rate = 0`` at the first); ``b``, ``d1``, ``d2`` = b(t), b'(t), b''(t).
    """
    xi = xi + rate * dt
    eps = x2 - xi
    gate = (gain > 0.0) & (dt > 0.0) & adapt
    if _any(gate):
        w = w - _column(gain * eps * (dt * gate)) * b
    delta3 = row_dot(w, b)
    return BiasStep(delta3, row_dot(w, d1), row_dot(w, d2), w, xi, z3 - delta3 + observer_gain * eps)


class AccelerationBiasEstimator:
    """State (w_3, xi) and one step of the observer above.

    Built by the controller from its checked ControllerConfig (``accel_bias_gain`` >= 0,
    ``accel_bias_observer_gain`` > 0): the gains are not checked again here.
    """

    def __init__(self, basis: FourierBasis, *, gain: float, observer_gain: float) -> None:
        self.basis = basis
        self.gain = gain
        self.observer_gain = observer_gain
        self.reset()

    def reset(self) -> None:
        self.w = np.zeros(self.basis.count)
        self.xi: float | None = None
        self._rate = 0.0  # xi' at the last step

    def propose(self, x2: float, z3: float, t: float, dt: float, *, adapt: bool = True) -> BiasStep:
        """The step of ``step`` computed without changing the estimator: ``commit`` applies it.

        ``adapt=False`` holds w_3 (the observer xi runs on).
        """
        x2 = finite_scalar("x2", x2)
        z3 = finite_scalar("z3", z3)
        b, d1, d2 = fourier_derivatives(self.basis, t)
        return self.propose_on(x2, z3, dt, b=b, d1=d1, d2=d2, adapt=adapt)

    def propose_on(
        self, x2: float, z3: float, dt: float, *, b: Vector, d1: Vector, d2: Vector, adapt: bool
    ) -> BiasStep:
        """``propose`` on checked floats x2, z3 and the basis b(t) with its derivatives b', b'' already evaluated."""
        started = self.xi is not None
        return bias_kernel(
            gain=self.gain,
            observer_gain=self.observer_gain,
            w=self.w,
            xi=self.xi if started else x2,
            rate=self._rate if started else 0.0,
            x2=x2,
            z3=z3,
            b=b,
            d1=d1,
            d2=d2,
            dt=dt,
            adapt=adapt,
        )

    def commit(self, proposal: BiasStep) -> tuple[float, float, float]:
        """Apply a step of ``propose``; return its (delta3_hat, delta4_hat, delta5_hat)."""
        self.w, self.xi, self._rate = proposal.w, proposal.xi, proposal.rate
        return proposal.delta3, proposal.delta4, proposal.delta5

    def step(self, x2: float, z3: float, t: float, dt: float) -> tuple[float, float, float]:
        """Advance over the last ``dt`` and return (delta3_hat, delta4_hat, delta5_hat) at t."""
        return self.commit(self.propose(x2, z3, t, dt))
