r"""What the controller refuses before it lets a state or a step change anything.

Two guards, both derived from the configuration (the nominal model of eq. (5),
the effort limit, the reference and the gains), so that a rig owner has
nothing to tune for them (doc/control-law.md, "Safety of a step"):

1. **A plausibility envelope on the measured state.** A state is refused
   (no command, nothing updated) when it lies outside

   .. math::

       |x_1 - x_3| \le \delta_{max} = R_x \frac{u_{max} + M g L}{K}, \qquad
       |x_1|, |x_3| \le |a| + |b| + \delta_{max} + P, \qquad
       |x_2|, |x_4| \le R_x (|b| w + \omega_n \delta_{max}),

   with :math:`\omega_n = \sqrt{K (1/I + 1/J)}` the spring's natural
   frequency and yd = a + b sin(w t) the reference. In steady state the spring
   carries at most the motor's torque plus gravity, so :math:`\delta_{max}`
   is R_x = 10 times the largest deflection the motor can hold; a deflection
   released through the spring cannot give a velocity much above
   :math:`\omega_n \delta`; P = 10 turns is the margin on the angles (a
   single link on a cable or a hard stop makes no ten turns past its working
   range). The envelope is generous: it is there to catch absurd values
   (1e6 rad, 1e200 rad/s), not to clip a real transient.

2. **A bound on the learnt state.** A step is refused, and the controller
   restarts (estimates re-initialised, t = 0 at the next state), when it would
   leave the estimates beyond what any useful command needs. With orthonormal
   bases :math:`\|w\| / \sqrt{T}` is the RMS over one basis period of the
   estimate :math:`w^T b(t)`, and the bounds are

   .. math::

       \frac{\|w_f\|}{\sqrt T} \le R_w\, \bar m\, u_{max}, \qquad
       \frac{\|w_m\|}{\sqrt T} \le R_w\, \bar m, \qquad
       \lambda^4 |\textstyle\int e| \le R_w \frac{\bar m\, u_{max}}{\eta},

       \frac{\|w_3\|}{\sqrt T} \le R_w\, a_{max}, \qquad
       |\xi| \le R_w\, v_{max},

   where :math:`\bar m` is the m_hat ceiling, :math:`\bar m u_{max}` the
   largest f the law can cancel within the limit (12), :math:`\bar m
   u_{max}/\eta` the |s| at which the reaching term alone asks for the full
   torque, :math:`a_{max} = (K \delta_{max} + M g L) / I` the largest link
   acceleration inside the envelope and :math:`v_{max}` its velocity limit.
   R_w = 1000: an estimate past it asks for a thousand times the motor's
   torque, a controller that can only sit on the rail. Over 4 s of the
   report's experiment and of every rig scenario the largest ratio of a learnt
   quantity to its bound is 5e-4, and of a measured state to its envelope
   0.16 (bench/safety_margins.py prints them), so neither guard fires on a
   working controller.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import EstimateBoundError, ImplausibleStateError, InvalidArgumentError
from fjr_control.core.plant import PlantParameters, Vector

ENVELOPE_MARGIN = 10.0  # R_x
ANGLE_MARGIN = 10 * 2.0 * math.pi  # P, rad: ten turns
ESTIMATE_MARGIN = 1000.0  # R_w
# A simulated rig's true state past this (rad, rad/s), or not finite, has diverged: the run stops.
DIVERGENCE_LIMIT = 1.0e6

Array = NDArray[np.float64]


def state_diverged(x: Array) -> Any:
    r"""Whether a true state has left the finite numbers or :math:`\max_i |x_i| >` ``DIVERGENCE_LIMIT``.

    x (4,): one bool; (4, N), component-first: one per column. The one divergence test of the
    offline loop, the batched loop and ``fjr sweep``.
    """
    return ~(np.max(np.abs(x), axis=0) <= DIVERGENCE_LIMIT)


def inside_envelope(
    x1: Any, x2: Any, x3: Any, x4: Any, *, position_limit: Any, velocity_limit: Any, deflection_limit: Any
) -> Any:
    r"""The envelope's test: :math:`|x_1|, |x_3| \le P`, :math:`|x_2|, |x_4| \le V`, :math:`|x_1 - x_3| \le D`.

    Floats for one state, or (N,) arrays of N states with their own limits (a batch); a NaN is
    outside. ``SafetyEnvelope.check_values`` and the batched controller both decide by it.
    """
    return (
        (abs(x1) <= position_limit)
        & (abs(x3) <= position_limit)
        & (abs(x2) <= velocity_limit)
        & (abs(x4) <= velocity_limit)
        & (abs(x1 - x3) <= deflection_limit)
    )


def stacked(limits: Sequence[SafetyEnvelope] | Sequence[EstimateBounds]) -> dict[str, Array]:
    """Each field of N envelopes (or N estimate bounds) as an (N,) array, by its name."""
    names = [f.name for f in dataclasses.fields(limits[0])]
    return {name: np.array([getattr(item, name) for item in limits], dtype=np.float64) for name in names}


@dataclass(frozen=True, kw_only=True)
class SafetyEnvelope:
    """The plausible measured states (rad, rad/s) of a rig; see the module docstring."""

    position_limit: float  # rad, on |x1| and |x3|
    velocity_limit: float  # rad/s, on |x2| and |x4|
    deflection_limit: float  # rad, on |x1 - x3|

    @classmethod
    def from_model(
        cls,
        nominal: PlantParameters,
        *,
        effort_limit: float,
        reference_offset: float,
        reference_amplitude: float,
        reference_frequency: float,
    ) -> SafetyEnvelope:
        """The envelope of the module docstring for a nominal model, a torque limit (N m) and yd."""
        deflection = ENVELOPE_MARGIN * (effort_limit + nominal.gravity_torque) / nominal.stiffness
        omega_n = math.sqrt(nominal.stiffness * (1.0 / nominal.link_inertia + 1.0 / nominal.rotor_inertia))
        reach = abs(reference_offset) + abs(reference_amplitude)
        return cls(
            position_limit=reach + deflection + ANGLE_MARGIN,
            velocity_limit=ENVELOPE_MARGIN * (abs(reference_amplitude * reference_frequency) + omega_n * deflection),
            deflection_limit=deflection,
        )

    def overridden(self, *, position_limit: float, velocity_limit: float, deflection_limit: float) -> SafetyEnvelope:
        """A copy with each limit that is > 0 replaced (a rig's own figures; 0 keeps the derived one)."""
        given = {"position_limit": position_limit, "velocity_limit": velocity_limit}
        given["deflection_limit"] = deflection_limit
        return dataclasses.replace(self, **{k: float(v) for k, v in given.items() if v > 0.0})

    def check(self, x: Vector) -> None:
        """Raise ImplausibleStateError naming the first limit that ``x`` (finite, (4,)) breaks."""
        x1, x2, x3, x4 = (float(v) for v in x)
        self.check_values(x1, x2, x3, x4)

    def check_values(self, x1: float, x2: float, x3: float, x4: float) -> None:
        """``check`` on the four floats of x (the controller's step has them already)."""
        # A state inside every limit (every step of a working rig) passes without building the table.
        if inside_envelope(
            x1,
            x2,
            x3,
            x4,
            position_limit=self.position_limit,
            velocity_limit=self.velocity_limit,
            deflection_limit=self.deflection_limit,
        ):
            return
        for name, value, limit in (
            ("x1 (link angle)", x1, self.position_limit),
            ("x3 (motor angle)", x3, self.position_limit),
            ("x2 (link velocity)", x2, self.velocity_limit),
            ("x4 (motor velocity)", x4, self.velocity_limit),
            ("x1 - x3 (spring deflection)", x1 - x3, self.deflection_limit),
        ):
            if not abs(value) <= limit:
                raise ImplausibleStateError(f"{name} = {value:.6g} is outside the plausible +-{limit:.6g}")


def squared_ratio(squared_norm: Any, *, bound: Any, period: float) -> Any:
    r"""The measure a vector estimate's bound is decided on (floats or arrays alike).

    .. math::

        q = \frac{w^T w}{\bar w^2\, T} = \Big(\frac{\|w\| / \sqrt T}{\bar w}\Big)^2,

    ``squared_norm`` :math:`w^T w`, ``bound`` :math:`\bar w` (the RMS bound), ``period`` T (s).
    The estimate is within its bound when ``within(q)``.
    """
    return squared_norm / (bound * bound * period)


def scalar_ratio(value: Any, *, bound: Any) -> Any:
    """The measure a scalar estimate's bound is decided on: |v| over its bound (floats or arrays alike)."""
    return abs(value) / bound


def within(measure: Any) -> Any:
    """The one boundary test of every estimate bound: a measure at most 1 (NaN is not).

    The measure is ``squared_ratio`` for a vector, |v| over its bound for a scalar; floats or
    arrays alike.
    """
    return measure <= 1.0


@dataclass(frozen=True, kw_only=True)
class EstimateBounds:
    """Largest admissible learnt state; see the module docstring for each bound."""

    f_rms: float  # rad/s^4, on |w_f| / sqrt(T)
    m_rms: float  # rad/(N m s^4), on |w_m| / sqrt(T)
    integral_term: float  # units of s, on lambda^4 |int e|
    bias_rms: float  # rad/s^2, on |w_3| / sqrt(T)
    observer_velocity: float  # rad/s, on |xi|

    @classmethod
    def from_config(
        cls,
        *,
        nominal: PlantParameters,
        envelope: SafetyEnvelope,
        effort_limit: float,
        m_ceiling: float,
        eta: float,
    ) -> EstimateBounds:
        """Bounds from the nominal model, the envelope, the torque limit (N m), the m_hat ceiling and eta."""
        f_full = m_ceiling * effort_limit
        accel = (nominal.stiffness * envelope.deflection_limit + nominal.gravity_torque) / nominal.link_inertia
        return cls(
            f_rms=ESTIMATE_MARGIN * f_full,
            m_rms=ESTIMATE_MARGIN * m_ceiling,
            integral_term=ESTIMATE_MARGIN * f_full / eta,
            bias_rms=ESTIMATE_MARGIN * accel,
            observer_velocity=ESTIMATE_MARGIN * envelope.velocity_limit,
        )

    def measures(
        self,
        *,
        w_f: Vector,
        w_m: Vector,
        integral_term: float,
        period: float,
        w_3: Vector | None = None,
        xi: float | None = None,
    ) -> dict[str, float]:
        """Each quantity's measure, ``within`` its bound when <= 1.

        ``squared_ratio`` for the vectors, |v| over the bound for the scalars; ``past`` (so
        ``check``) and ``ratios`` both read these.
        """
        values = estimate_measures(
            vars(self), w_f=w_f, w_m=w_m, integral_term=integral_term, period=period, w_3=w_3, xi=xi
        )
        return {k: float(v) for k, v in values.items()}

    def ratios(
        self,
        *,
        w_f: Vector,
        w_m: Vector,
        integral_term: float,
        period: float,
        w_3: Vector | None = None,
        xi: float | None = None,
    ) -> dict[str, float]:
        """Each learnt quantity over its bound (NaN for a non-finite one), for reports.

        Decide with ``past``, not with these: a ratio is the square root of a ``measures`` value,
        and a measure a rounding past 1 can have a ratio of exactly 1.
        """
        values = self.measures(w_f=w_f, w_m=w_m, integral_term=integral_term, period=period, w_3=w_3, xi=xi)
        out = {k: (math.sqrt(v) if k in _SQUARED else v) for k, v in values.items()}
        return {k: (v if math.isfinite(v) else math.nan) for k, v in out.items()}

    def past(
        self,
        *,
        w_f: Vector,
        w_m: Vector,
        integral_term: float,
        period: float,
        w_3: Vector | None = None,
        xi: float | None = None,
    ) -> list[str]:
        """The names of the quantities not ``within`` their bounds (empty: the step may go on)."""
        values = self.measures(w_f=w_f, w_m=w_m, integral_term=integral_term, period=period, w_3=w_3, xi=xi)
        return [k for k, v in values.items() if not within(v)]

    def check(
        self,
        *,
        w_f: Vector,
        w_m: Vector,
        integral_term: float,
        period: float,
        w_3: Vector | None = None,
        xi: float | None = None,
    ) -> None:
        """Raise EstimateBoundError naming each quantity that ``past`` names, with its ratio."""
        # The measures ``past`` decides on, once, and without their table (a dict and a call per
        # measure): a step of a working controller is within them all.
        if (
            within(squared_ratio(squared_norm(w_f), bound=self.f_rms, period=period))
            and within(squared_ratio(squared_norm(w_m), bound=self.m_rms, period=period))
            and within(scalar_ratio(integral_term, bound=self.integral_term))
            and (w_3 is None or within(squared_ratio(squared_norm(w_3), bound=self.bias_rms, period=period)))
            and (xi is None or within(scalar_ratio(xi, bound=self.observer_velocity)))
        ):
            return
        over = self.past(w_f=w_f, w_m=w_m, integral_term=integral_term, period=period, w_3=w_3, xi=xi)
        if over:
            ratios = self.ratios(w_f=w_f, w_m=w_m, integral_term=integral_term, period=period, w_3=w_3, xi=xi)
            raise EstimateBoundError(
                "estimates out of bounds: " + ", ".join(f"{k} at {ratios[k]:.3g} of its bound" for k in over)
            )


_SQUARED = frozenset({"w_f", "w_m", "w_3"})  # the measures that are squared ratios


def squared_norm(w: Array) -> Any:
    """w^T w of a vector (a float), or of each row of an (N, n) array (an (N,) array).

    A vector's by ``w.dot(w)``: the bits of ``w @ w`` (core/law.py's ``row_dot`` says why), faster.
    """
    if w.ndim == 1:
        return float(w.dot(w))
    return np.einsum("ij,ij->i", w, w)


def estimate_measures(
    bounds: Mapping[str, Any],
    *,
    w_f: Array,
    w_m: Array,
    integral_term: Any,
    period: float,
    w_3: Array | None = None,
    xi: Any = None,
) -> dict[str, Any]:
    """Each learnt quantity's measure against its bound, ``within`` it when <= 1.

    ``squared_ratio`` for the vectors, |v| over the bound for the scalars. ``bounds``: the fields of
    ``EstimateBounds`` by name, floats for one controller (``vars(bounds)``) or (N,) arrays for N
    (``stacked``); the vectors then (N, n), the scalars (N,). ``w_3`` and ``xi`` None: the z3
    model-error estimator is off, and has no measure.
    """
    values = {
        "w_f": squared_ratio(squared_norm(w_f), bound=bounds["f_rms"], period=period),
        "w_m": squared_ratio(squared_norm(w_m), bound=bounds["m_rms"], period=period),
        "integral": scalar_ratio(integral_term, bound=bounds["integral_term"]),
    }
    if w_3 is not None:
        values["w_3"] = squared_ratio(squared_norm(w_3), bound=bounds["bias_rms"], period=period)
    if xi is not None:
        values["xi"] = scalar_ratio(xi, bound=bounds["observer_velocity"])
    return values


def all_within(measures: Mapping[str, Any]) -> Any:
    """Whether every measure is ``within`` its bound: a bool, or one per member of a batch."""
    result: Any = True
    for measure in measures.values():
        result = result & within(measure)
    return result


class ImplausibleRun:
    """The rule that disarms a controller fed implausible states: ``limit`` refused in a row trip it.

    An accepted state ends the run; once tripped it stays tripped until ``reset`` (the node's
    re-activation). ``limit`` 0: never trips.
    """

    def __init__(self, limit: int) -> None:
        if limit < 0:
            raise InvalidArgumentError(f"limit must be >= 0, got {limit}")
        self.limit = limit
        self.run = 0
        self.tripped = False

    def refused(self) -> bool:
        """Count one implausible state; True when this one trips the rule."""
        self.run += 1
        if self.limit and not self.tripped and self.run >= self.limit:
            self.tripped = True
            return True
        return False

    def accepted(self) -> None:
        self.run = 0

    def reset(self) -> None:
        self.run = 0
        self.tripped = False
