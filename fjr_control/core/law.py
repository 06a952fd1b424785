"""The FAT adaptive sliding law in feedback-linearised coordinates, eqs. (12)-(25).

    u      = (1 / m_hat) (-f_hat + yd'''' - ebar - eta s + u_r)       (12), (23)
    f_hat  = w_f^T b(t),  m_hat = w_m^T b(t)
    w_f'   = gamma_f b(t) s                                            (17)
    w_m'   = gamma_m b(t) s u                                          (17)
    u_r    = -delta sat(s / phi)                                       (24), (25), sign corrected

With Q_f = I/gamma_f and Q_m = I/gamma_m, V = s^2/2 + |w_f~|^2/(2 gamma_f)
+ |w_m~|^2/(2 gamma_m) (15) has V' = -eta s^2 (18) when f and m lie in the
span of the basis. The update laws are integrated by explicit Euler over the
step that just ended: at t_k the estimates move with b(t_k), s(t_k) and the
torque applied over [t_(k-1), t_k]; the control of this step then uses them.

m_hat is kept in [floor, ceiling] (fractions of the nominal m) by projecting
w_m onto the half-space {w : w^T b(t) >= floor} (or <= ceiling) at the
current t. When the true m(t) lies in that interval the true w_m lies in the
half-space, so the projection cannot increase |w_m~| and keeps V' <= -eta s^2.

Options for a real rig (all off by default, so the report's law is unchanged).
What each keeps of the Lyapunov argument (15)-(18):

- ``adaptation_dead_zone`` d > 0: the updates are driven by
  s_d = s - d sat(s/d) instead of s (zero inside |s| <= d). With
  V = s_d^2/2 + |w~|^2/(2 gamma) the cancellation of (18) holds outside the
  layer (s_d' = s' there), so V' = -eta s s_d <= -eta s_d^2 <= 0, and inside
  it the estimates do not move: noise, quantisation and the approximation
  error cannot drive them (no parameter drift). Gives up: convergence of s
  below d (s ends in the layer).
- ``adaptation_on_saturation: freeze``: no update over a step whose command
  was clipped (by the law or the motor). While clipped, (13) does not hold
  (the loop is open), so the update would integrate a wrong gradient and wind
  up; frozen, V's parameter part is constant, the estimates stay at their last
  value, and the argument applies again on each unsaturated interval. The
  integral of e of the integral surface is frozen too (conditional
  integration, the usual anti-windup): it would otherwise grow for as long as
  the motor is clipped and carry the link far past the reference.
- ``adaptation_leakage`` sigma > 0 (1/s): w' = gamma b s_d - sigma (w - w_0),
  w_0 the initial estimates (sigma-modification). V' <= -eta s^2 - sigma/2
  |w~|^2/gamma + sigma/2 |w* - w_0|^2/gamma: uniform ultimate boundedness of
  s and the estimates whatever the disturbance, at the price of a residual
  set instead of s -> 0.
- ``adaptation_normalisation`` s0 > 0 (units of s): the update is divided by
  1 + |s|/s0, so one step moves an estimate by at most gamma |b| s0 dt however
  large s is (the initial transient). Exact cancellation in (18) is lost while
  |s| is comparable to s0 (the parameter term is scaled by 1/(1 + |s|/s0)),
  but the rate bound keeps the estimates bounded on bounded time; for
  |s| << s0 the law is (17).
- The m_hat projection above keeps V' <= -eta s^2 as said.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fjr_control.core.basis import FourierBasis, LegendreBasis
from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import Vector
from fjr_control.core.surface import sliding_surface
from fjr_control.core.validation import finite_scalar, finite_vector, non_negative, positive


@dataclass(frozen=True)
class LawOutput:
    """One step of the law: the command and everything that produced it."""

    u: float  # command after the effort limit, N m
    u_raw: float  # command of (12) before the limit, N m
    u_robust: float  # u_r of (23), units of s'
    s: float
    ebar: float
    f_hat: float
    m_hat: float  # the value used in (12), after projection
    saturated: bool


@dataclass(frozen=True)
class LawStep:
    """A proposed step: its output and the learnt state it would leave (nothing applied yet)."""

    output: LawOutput
    w_f: Vector
    w_m: Vector
    integral_e: float


def saturation(value: float) -> float:
    """sat(v) = v for |v| <= 1, sign(v) otherwise: the boundary-layer sgn of (25)."""
    return max(-1.0, min(1.0, value))


def input_gain_bounds(m_nominal: float, m_floor: float, m_ceiling: float) -> tuple[float, float, float]:
    """(m_nominal, m_floor, m_ceiling) of the m_hat projection, checked: both > 0, ceiling > floor."""
    nominal = positive("m_nominal", m_nominal)
    floor = positive("m_floor", m_floor)
    ceiling = float(m_ceiling)
    if not ceiling > floor:
        raise InvalidArgumentError(f"m_ceiling must be > m_floor, got {m_ceiling} <= {m_floor}")
    return nominal, floor, ceiling


class AdaptiveSlidingLaw:
    """State (w_f, w_m, the integral of e, the last torque) and one step of (12)/(17).

    ``gains`` is the controller's configuration (core/config.py): the law reads lambda_, eta,
    gamma_f, gamma_m, the robust term, the surface, the effort limit and the rig options from it.
    """

    def __init__(
        self,
        gains: ControllerConfig,
        basis: FourierBasis | LegendreBasis,
        *,
        m_nominal: float,
        m_floor: float,
        m_ceiling: float = math.inf,
    ) -> None:
        self.gains = gains
        self.basis = basis
        self.m_nominal, self.m_floor, self.m_ceiling = input_gain_bounds(m_nominal, m_floor, m_ceiling)
        self.reset()

    def reset(self) -> None:
        """Estimates back to f_hat = 0, m_hat = nominal m; integral and last torque to 0."""
        self.w_f = np.zeros(self.basis.count)
        self.w_m = np.zeros(self.basis.count)
        # b_0 = 1/sqrt(T) in both bases: a constant c is w_0 = c sqrt(T).
        self.w_m[0] = self.m_nominal * math.sqrt(self.basis.period)
        self.w_f0 = self.w_f.copy()
        self.w_m0 = self.w_m.copy()
        self.integral_e = 0.0
        self.last_u = 0.0
        self.last_saturated = False

    def surface(self, e: Vector) -> tuple[float, float]:
        """(s, ebar) of the configured surface for the error vector e (4,)."""
        return sliding_surface(self.gains.surface, e, self.integral_e, self.gains.lambda_)

    def _project_m(self, w_m: Vector, b: Vector, bb: float) -> Vector:
        """w_m projected onto {w : floor <= w^T b <= ceiling} (a new array when it moves)."""
        m_hat = float(w_m @ b)
        if m_hat < self.m_floor:
            return w_m + ((self.m_floor - m_hat) / bb) * b
        if m_hat > self.m_ceiling:
            return w_m + ((self.m_ceiling - m_hat) / bb) * b
        return w_m

    def _frozen(self, u_prev: float) -> bool:
        """Freeze rule: the last command was clipped here or by the motor (applied != commanded)."""
        if self.gains.adaptation_on_saturation != "freeze":
            return False
        return self.last_saturated or abs(u_prev) < abs(self.last_u) * (1.0 - 1e-9)

    def _adaptation_signal(self, s: float) -> float:
        """s, minus its dead-zone part, over the normalisation: what drives (17)."""
        g = self.gains
        d = g.adaptation_dead_zone
        if d > 0.0:
            s_adapt = s - d * saturation(s / d)
        else:
            s_adapt = s
        if g.adaptation_normalisation > 0.0:
            s_adapt /= 1.0 + abs(s) / g.adaptation_normalisation
        return s_adapt

    def propose(
        self,
        e: Vector,
        yd4: float,
        t: float,
        dt: float,
        *,
        f_offset: float = 0.0,
        u_applied: float | None = None,
        adapt: bool = True,
    ) -> LawStep:
        """The step of ``step`` computed without changing the law: ``commit`` applies it.

        ``adapt=False`` holds w_f and w_m (a warm start's smooth start, core/warmstart.py).

        A caller that refuses the step (a bound of core/safety.py) drops the
        proposal, and the law is as if it had never seen the state.
        """
        e = finite_vector("e", e, 4)
        yd4 = finite_scalar("yd4", yd4)
        dt = non_negative("dt", dt)
        f_offset = finite_scalar("f_offset", f_offset)
        u_prev = self.last_u if u_applied is None else finite_scalar("u_applied", u_applied)
        g = self.gains
        frozen = self._frozen(u_prev)
        integral_e = self.integral_e
        if g.surface == "integral" and not frozen:
            # Conditional integration: the integral surface winds up like any integrator while clipped.
            integral_e += float(e[0]) * dt
        s, ebar = sliding_surface(g.surface, e, integral_e, g.lambda_)
        b = self.basis.evaluate(t)
        bb = float(b @ b)
        w_f, w_m = self.w_f, self.w_m
        if dt > 0.0 and not frozen and adapt:
            s_adapt = self._adaptation_signal(s)
            if g.adaptation_leakage > 0.0:
                # Implicit in the leak (stable for any sigma dt): w0 + (w - w0)/(1 + sigma dt).
                keep = 1.0 / (1.0 + g.adaptation_leakage * dt)
                if g.gamma_f > 0.0:
                    w_f = self.w_f0 + keep * (w_f - self.w_f0)
                if g.gamma_m > 0.0:
                    w_m = self.w_m0 + keep * (w_m - self.w_m0)
            if g.gamma_f > 0.0:
                w_f = w_f + (g.gamma_f * s_adapt * dt) * b
            if g.gamma_m > 0.0:
                w_m = w_m + (g.gamma_m * s_adapt * u_prev * dt) * b
        w_m = self._project_m(w_m, b, bb)
        f_hat = f_offset + float(w_f @ b)
        # The projection already keeps m_hat in its bounds; the clamp guards round-off.
        m_hat = min(max(float(w_m @ b), self.m_floor), self.m_ceiling)
        u_robust = -g.robust_gain * saturation(s / g.boundary_layer)
        u_raw = (-f_hat + yd4 - ebar - g.eta * s + u_robust) / m_hat
        if not math.isfinite(u_raw):
            # Estimates blew up: command nothing rather than an arbitrary rail.
            u = 0.0
        else:
            u = max(-g.effort_limit, min(g.effort_limit, u_raw))
        output = LawOutput(
            u=u,
            u_raw=u_raw,
            u_robust=u_robust,
            s=s,
            ebar=ebar,
            f_hat=f_hat,
            m_hat=m_hat,
            saturated=u != u_raw,
        )
        return LawStep(output=output, w_f=w_f, w_m=w_m, integral_e=integral_e)

    def commit(self, proposal: LawStep) -> LawOutput:
        """Apply a step of ``propose`` (the latest one: proposals do not compose)."""
        self.w_f = proposal.w_f
        self.w_m = proposal.w_m
        self.integral_e = proposal.integral_e
        self.last_u = proposal.output.u
        self.last_saturated = proposal.output.saturated
        return proposal.output

    def step(
        self,
        e: Vector,
        yd4: float,
        t: float,
        dt: float,
        *,
        f_offset: float = 0.0,
        u_applied: float | None = None,
    ) -> LawOutput:
        """Advance the estimates over the last ``dt`` (s) and return the command at ``t``.

        ``e`` = [e, e', e'', e'''] (rad, rad/s, ...), ``yd4`` = yd'''' (rad/s^4),
        ``f_offset`` a known part of f added to f_hat (the nominal model, or 0),
        ``u_applied`` the torque applied over the last step if measured
        (default: the last command of this law). Same as ``commit(propose(...))``.
        """
        return self.commit(self.propose(e, yd4, t, dt, f_offset=f_offset, u_applied=u_applied))
