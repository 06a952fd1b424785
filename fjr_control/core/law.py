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

One law, one or many: ``law_kernel`` is the step's math on plain numbers, for
one law (floats, vectors of shape (n,)) or a batch of N laws advancing together
(per-member numbers of shape (N,), vectors (N, n), e of shape (4, N)): the
node's ``AdaptiveSlidingLaw`` and the batched closed loop (fjr_control/batch/)
both call it, so there is no second copy of the law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from fjr_control.core.basis import FourierBasis, LegendreBasis, constant_weights
from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import Vector
from fjr_control.core.surface import SURFACES, sliding_surface, surface_coefficients, surface_terms
from fjr_control.core.validation import choice, finite_scalar, finite_vector, non_negative, positive

# A per-member number of the kernel: a float for one law, an (N,) array for a batch.
Numbers = Any


class LawOutput(NamedTuple):
    """One step of the law: the command and everything that produced it."""

    u: float  # command after the effort limit, N m
    u_raw: float  # command of (12) before the limit, N m
    u_robust: float  # u_r of (23), units of s'
    s: float
    ebar: float
    f_hat: float
    m_hat: float  # the value used in (12), after projection
    saturated: bool


class LawStep(NamedTuple):
    """A proposed step: its output and the learnt state it would leave (nothing applied yet)."""

    output: LawOutput
    w_f: Vector
    w_m: Vector
    integral_e: float


def saturation(value: Numbers) -> Numbers:
    """sat(v) = v for |v| <= 1, sign(v) otherwise: the boundary-layer sgn of (25)."""
    return clip(value, -1.0, 1.0)


def clip(value: Numbers, low: Numbers, high: Numbers) -> Numbers:
    """``value`` limited to [low, high]: builtins for one number (fast), numpy for a batch."""
    if isinstance(value, np.ndarray):
        return np.minimum(np.maximum(value, low), high)
    # max(low, min(high, value)) written out, to the same result (a NaN gives high, ties keep the
    # bound, as the builtins, which keep their first argument unless another is strictly past it).
    limited = value if value < high else high
    return limited if limited > low else low


def _not(flag: Numbers) -> Numbers:
    return np.logical_not(flag) if isinstance(flag, np.ndarray) else not flag


def _any(flag: Numbers) -> bool:
    return bool(flag.any()) if isinstance(flag, np.ndarray) else bool(flag)


def _column(value: Numbers) -> Numbers:
    """A per-member number as a column, to scale the rows of an (N, n) array (a float stays)."""
    return value[:, None] if isinstance(value, np.ndarray) and value.ndim == 1 else value


def row_dot(w: Vector, b: Vector) -> Numbers:
    """w^T b: a float for w (n,); for w (N, n) an (N,) array, with b (n,) shared or (N, n) per member.

    Two vectors: ``w.dot(b)``, the same bits as ``w @ b`` at half its cost (numpy computes both
    by the dtype's one dot function, BLAS ddot; matmul adds its generalised-ufunc dispatch).
    """
    if w.ndim == 1:
        return float(w.dot(b))
    if b.ndim == 1:
        return w @ b
    return np.einsum("ij,ij->i", w, b)


def input_gain_bounds(m_nominal: float, m_floor: float, m_ceiling: float) -> tuple[float, float, float]:
    """(m_nominal, m_floor, m_ceiling) of the m_hat projection, checked: both > 0, ceiling > floor."""
    nominal = positive("m_nominal", m_nominal)
    floor = positive("m_floor", m_floor)
    ceiling = float(m_ceiling)
    if not ceiling > floor:
        raise InvalidArgumentError(f"m_ceiling must be > m_floor, got {m_ceiling} <= {m_floor}")
    return nominal, floor, ceiling


@dataclass(frozen=True)
class LawGains:
    """The numbers of ``law_kernel``, built once per configuration (not per step).

    Each is a float (one law) or an (N,) array (a batch); ``surface`` is shared.
    ``normalisation`` is s0 of the normalised update, inf when off (|s|/inf = 0:
    the update is divided by exactly 1). ``any_*`` say whether the term is on
    for at least one member, so a term that is off everywhere costs nothing.
    """

    surface: str
    lambda_: Numbers
    surface_coefficients: tuple[Numbers, ...]  # of (9) or the integral surface (core/surface.py)
    eta: Numbers
    gamma_f: Numbers
    gamma_m: Numbers
    robust_gain: Numbers
    boundary_layer: Numbers
    effort_limit: Numbers
    dead_zone: Numbers
    leakage: Numbers  # sigma, 1/s
    normalisation: Numbers
    m_floor: Numbers
    m_ceiling: Numbers
    freeze: Numbers  # bool: adaptation_on_saturation == "freeze"
    any_leakage: bool
    any_gamma_f: bool
    any_gamma_m: bool

    @classmethod
    def of(cls, gains: ControllerConfig, *, m_floor: float, m_ceiling: float) -> LawGains:
        """The numbers of one law."""
        return cls.stacked([gains], m_floor=[m_floor], m_ceiling=[m_ceiling], batch=False)

    @classmethod
    def stacked(
        cls,
        configs: list[ControllerConfig],
        *,
        m_floor: list[float],
        m_ceiling: list[float],
        batch: bool = True,
    ) -> LawGains:
        """The numbers of N laws as (N,) arrays (``batch=False``: floats of a single law)."""
        surfaces = {c.surface for c in configs}
        if len(surfaces) != 1:
            raise InvalidArgumentError(f"one batch has one surface, got {sorted(surfaces)}")
        surface = choice("surface", surfaces.pop(), SURFACES)

        def column(values: list[float] | list[bool]) -> Numbers:
            if batch:
                return np.array(values)
            return values[0]

        normalisation = [c.adaptation_normalisation if c.adaptation_normalisation > 0.0 else math.inf for c in configs]
        lambdas = column([c.lambda_ for c in configs])
        return cls(
            surface=surface,
            lambda_=lambdas,
            surface_coefficients=surface_coefficients(surface, lambdas),
            eta=column([c.eta for c in configs]),
            gamma_f=column([c.gamma_f for c in configs]),
            gamma_m=column([c.gamma_m for c in configs]),
            robust_gain=column([c.robust_gain for c in configs]),
            boundary_layer=column([c.boundary_layer for c in configs]),
            effort_limit=column([c.effort_limit for c in configs]),
            dead_zone=column([c.adaptation_dead_zone for c in configs]),
            leakage=column([c.adaptation_leakage for c in configs]),
            normalisation=column(normalisation),
            m_floor=column([float(v) for v in m_floor]),
            m_ceiling=column([float(v) for v in m_ceiling]),
            freeze=column([c.adaptation_on_saturation == "freeze" for c in configs]),
            any_leakage=any(c.adaptation_leakage > 0.0 for c in configs),
            any_gamma_f=any(c.gamma_f > 0.0 for c in configs),
            any_gamma_m=any(c.gamma_m > 0.0 for c in configs),
        )


class KernelStep(NamedTuple):
    """What ``law_kernel`` returns: the output of (12) and the learnt state it would leave."""

    u: Numbers
    u_raw: Numbers
    u_robust: Numbers
    s: Numbers
    ebar: Numbers
    f_hat: Numbers
    m_hat: Numbers
    saturated: Numbers
    w_f: Vector
    w_m: Vector
    integral_e: Numbers


def frozen_by_saturation(g: LawGains, u_prev: Numbers, last_u: Numbers, last_saturated: Numbers) -> Numbers:
    """Freeze rule: the last command was clipped here or by the motor (applied != commanded)."""
    if isinstance(g.freeze, np.ndarray):
        return g.freeze & (last_saturated | (np.abs(u_prev) < np.abs(last_u) * (1.0 - 1e-9)))
    return g.freeze and (bool(last_saturated) or abs(u_prev) < abs(last_u) * (1.0 - 1e-9))


def adaptation_signal(g: LawGains, s: Numbers) -> Numbers:
    """s_d = s - d sat(s/d) (dead zone, = s - clip(s, -d, d): exactly 0 inside), over 1 + |s|/s0: drives (17)."""
    return (s - clip(s, -g.dead_zone, g.dead_zone)) / (1.0 + abs(s) / g.normalisation)


def project_input_gain(g: LawGains, w_m: Vector, b: Vector, bb: Numbers) -> Vector:
    """w_m projected onto {w : floor <= w^T b <= ceiling}: it moves along b by what m_hat is out.

    The same array when m_hat is inside the bounds.
    """
    return projected_input_gain(g, w_m, b, bb)[0]


def projected_input_gain(g: LawGains, w_m: Vector, b: Vector, bb: Numbers | None) -> tuple[Vector, Numbers]:
    """(``project_input_gain``, w^T b of the w it returns): the kernel's m_hat without a second dot.

    ``bb`` = b^T b, or None: computed here, only when w_m moves (a step inside the bounds needs none).
    """
    m_hat = row_dot(w_m, b)
    m_target = clip(m_hat, g.m_floor, g.m_ceiling)
    if _any(m_target != m_hat):
        if bb is None:
            bb = row_dot(b, b)
        moved: Vector = w_m + _column((m_target - m_hat) / bb) * b
        return moved, row_dot(moved, b)
    return w_m, m_hat


def law_kernel(
    g: LawGains,
    *,
    w_f: Vector,
    w_m: Vector,
    w_f0: Vector | None,
    w_m0: Vector,
    integral_e: Numbers,
    frozen: Numbers,
    e: Any,
    yd4: Numbers,
    b: Vector,
    bb: Numbers | None,
    dt: Numbers,
    f_offset: Numbers,
    u_prev: Numbers,
    adapt: Numbers,
) -> KernelStep:
    """One step of (12), (17), (23)-(25) with the projection and the rig options; changes nothing.

    ``e`` = (e, e', e'', e''') as four numbers (one law) or four (N,) rows (a
    batch); ``w_f0`` None is the zero target (w_f - 0 is w_f, bit for bit: no subtraction);
    ``b`` = b(t) and ``bb`` = b^T b (None: computed only if the projection moves w_m);
    ``frozen`` the freeze rule of ``frozen_by_saturation``; ``adapt`` False holds the estimates. The updates
    (17) are explicit Euler over the step that just ended, with sigma-leakage
    w' = ... - sigma (w - w_0) implicit in the leak: w - (sigma dt/(1 + sigma dt)) (w - w_0).
    """
    live = _not(frozen)
    if g.surface == "integral":
        # Conditional integration: the integral surface winds up like any integrator while clipped.
        integral_e = integral_e + e[0] * dt * live
    s, ebar = surface_terms(e, integral_e, g.surface_coefficients)
    gate = live & adapt & (dt > 0.0)
    if _any(gate) and (g.any_gamma_f or g.any_gamma_m):
        step = dt * gate
        s_adapt = adaptation_signal(g, s)
        if g.any_leakage:
            sigma_dt = g.leakage * step
            leak = sigma_dt / (1.0 + sigma_dt)
            if g.any_gamma_f:
                w_f = w_f - _column(leak * (g.gamma_f > 0.0)) * (w_f if w_f0 is None else w_f - w_f0)
            if g.any_gamma_m:
                w_m = w_m - _column(leak * (g.gamma_m > 0.0)) * (w_m - w_m0)
        if g.any_gamma_f:
            w_f = w_f + _column(g.gamma_f * s_adapt * step) * b
        if g.any_gamma_m:
            w_m = w_m + _column(g.gamma_m * s_adapt * u_prev * step) * b
    w_m, m_hat = projected_input_gain(g, w_m, b, bb)
    f_hat = f_offset + row_dot(w_f, b)
    # The projection already keeps m_hat in its bounds; the clamp guards round-off.
    m_hat = clip(m_hat, g.m_floor, g.m_ceiling)
    u_robust = -g.robust_gain * saturation(s / g.boundary_layer)
    u_raw = (-f_hat + yd4 - ebar - g.eta * s + u_robust) / m_hat
    u: Numbers
    if isinstance(u_raw, np.ndarray):
        # Estimates blew up: command nothing rather than an arbitrary rail.
        u = np.where(np.isfinite(u_raw), clip(u_raw, -g.effort_limit, g.effort_limit), 0.0)
    else:
        u = clip(u_raw, -g.effort_limit, g.effort_limit) if math.isfinite(u_raw) else 0.0
    return KernelStep(u, u_raw, u_robust, s, ebar, f_hat, m_hat, u != u_raw, w_f, w_m, integral_e)


class AdaptiveSlidingLaw:
    """State (w_f, w_m, the integral of e, the last torque) and one step of (12)/(17) by ``law_kernel``.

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
        self.basis = basis
        self._gains = gains
        self._kernel_gains: LawGains | None = None
        self.m_nominal, self.m_floor, self.m_ceiling = input_gain_bounds(m_nominal, m_floor, m_ceiling)
        self.reset()

    # The kernel's numbers are rebuilt when a gain or a bound is set (a reconfiguration), not per step.
    @property
    def gains(self) -> ControllerConfig:
        return self._gains

    @gains.setter
    def gains(self, gains: ControllerConfig) -> None:
        self._gains = gains
        self._kernel_gains = None

    @property
    def m_floor(self) -> float:
        return self._m_floor

    @m_floor.setter
    def m_floor(self, value: float) -> None:
        self._m_floor = value
        self._kernel_gains = None

    @property
    def m_ceiling(self) -> float:
        return self._m_ceiling

    @m_ceiling.setter
    def m_ceiling(self, value: float) -> None:
        self._m_ceiling = value
        self._kernel_gains = None

    @property
    def kernel_gains(self) -> LawGains:
        """The numbers ``law_kernel`` runs on, for the current gains and bounds."""
        if self._kernel_gains is None:
            self._kernel_gains = LawGains.of(self._gains, m_floor=self._m_floor, m_ceiling=self._m_ceiling)
        return self._kernel_gains

    def reset(self) -> None:
        """Estimates back to f_hat = 0, m_hat = nominal m; integral and last torque to 0."""
        self.w_f = np.zeros(self.basis.count)
        self.w_m = constant_weights(self.basis, self.m_nominal)
        # The leakage's targets (replaced, never changed in place): the f_hat = 0 one is all +0.0,
        # which the kernel leaves out of its subtraction while it is this very array.
        self.w_f0 = self._zero_w_f0 = self.w_f.copy()
        self.w_m0 = self.w_m.copy()
        self.integral_e = 0.0
        self.last_u = 0.0
        self.last_saturated = False

    def surface(self, e: Vector) -> tuple[float, float]:
        """(s, ebar) of the configured surface for the error vector e (4,)."""
        return sliding_surface(self.gains.surface, e, self.integral_e, self.gains.lambda_)

    def _project_m(self, w_m: Vector, b: Vector, bb: float) -> Vector:
        """w_m projected onto {w : floor <= w^T b <= ceiling} (a new array when it moves)."""
        return project_input_gain(self.kernel_gains, w_m, b, bb)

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
        k = self.kernel_step(e.tolist(), yd4, finite_scalar("t", t), dt, f_offset=f_offset, u_prev=u_prev, adapt=adapt)
        output = LawOutput(k.u, k.u_raw, k.u_robust, k.s, k.ebar, k.f_hat, k.m_hat, k.saturated)
        return LawStep(output, k.w_f, k.w_m, k.integral_e)

    def kernel_step(
        self,
        e: list[float],
        yd4: float,
        t: float,
        dt: float,
        *,
        f_offset: float,
        u_prev: float,
        adapt: bool,
        b: Vector | None = None,
    ) -> KernelStep:
        """``propose`` on numbers the caller has checked (the controller's step): the kernel's own step.

        ``e`` four finite floats, ``yd4``, ``t``, ``f_offset``, ``u_prev`` finite floats, ``dt`` >= 0;
        ``b`` the basis at t when the caller has it already; ``commit_kernel`` applies the step.
        """
        g = self._kernel_gains if self._kernel_gains is not None else self.kernel_gains
        if b is None:
            b = self.basis.evaluate_unchecked(t)
        return law_kernel(
            g,
            w_f=self.w_f,
            w_m=self.w_m,
            w_f0=None if self.w_f0 is self._zero_w_f0 else self.w_f0,
            w_m0=self.w_m0,
            integral_e=self.integral_e,
            frozen=frozen_by_saturation(g, u_prev, self.last_u, self.last_saturated),
            e=e,
            yd4=yd4,
            b=b,
            bb=None,
            dt=dt,
            f_offset=f_offset,
            u_prev=u_prev,
            adapt=adapt,
        )

    def commit_kernel(self, k: KernelStep) -> None:
        """Apply a step of ``kernel_step`` (the latest one), as ``commit`` does a ``propose``."""
        self.w_f = k.w_f
        self.w_m = k.w_m
        self.integral_e = k.integral_e
        self.last_u = k.u
        self.last_saturated = k.saturated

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
