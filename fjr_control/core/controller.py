"""The controller a node runs: measured x and a time stamp in, a torque out.

It turns x into the linearised coordinates z of eq. (7) with the *nominal*
parameters, builds the reference at the first state it sees (t = 0 there),
and runs either the adaptive sliding law (``asmc``) or the report's PI
baseline (``pi``). With ``state_estimator: kalman`` the measured x is first
replaced by the estimate of core/estimator.py (committed only with the step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from fjr_control.core.basis import FourierBasis, make_basis
from fjr_control.core.bias import AccelerationBiasEstimator, BiasStep
from fjr_control.core.config import BASIS_FIELDS, ControllerConfig
from fjr_control.core.coordinates import coordinates_and_drift
from fjr_control.core.errors import EstimateBoundError, InvalidArgumentError
from fjr_control.core.estimator import EstimatorProposal, StateEstimator
from fjr_control.core.excitation import ExcitationRun
from fjr_control.core.law import AdaptiveSlidingLaw, input_gain_bounds, row_dot
from fjr_control.core.pi import PIController
from fjr_control.core.plant import Vector
from fjr_control.core.reference import SineReference, SmoothStartReference
from fjr_control.core.safety import EstimateBounds, SafetyEnvelope
from fjr_control.core.surface import integral_term, sliding_surface
from fjr_control.core.validation import finite_scalar, finite_vector_values


class ControlOutput(NamedTuple):
    """One control step: the command and the internals a user debugs the law with.

    A NamedTuple rather than a dataclass: one is built every step, and a tuple costs a
    quarter of a frozen dataclass's construction.

    In ``pi`` mode s, ebar are still the surface of the error; f_hat and m_hat are NaN.
    In ``excitation`` mode yd is the link angle at the start of the run (held),
    s, ebar, f_hat and m_hat are NaN.
    """

    t: float  # s since the reference start
    dt: float  # s, step length used by the update laws
    yd: Vector  # [yd, yd', yd'', yd''', yd'''']
    z: Vector  # linearised coordinates (nominal parameters)
    e: Vector  # [e, e', e'', e'''], e'' and e''' corrected by the z3 model-error estimate when it is on
    s: float
    ebar: float
    f_hat: float
    m_hat: float
    u: float  # N m, within +-effort_limit
    u_raw: float  # N m, before the limit
    u_robust: float
    saturated: bool


class FlexibleJointController:
    """Measured state + stamp in, torque out; the reference starts at the first state.

    Every step is a transaction (doc/control-law.md, "Safety of a step"): the
    state is checked completely (finite, inside the envelope of
    core/safety.py, every derived quantity finite) and the law, the bias
    estimator and the PI integrator compute their next state without changing
    anything; only then is it committed. A refused state leaves the controller
    as if it had never seen it. A step that would leave the learnt state past
    the bounds of core/safety.py restarts the controller and raises
    EstimateBoundError: it can never sit on the rail with runaway estimates.
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self._nominal_terms: tuple[object, float, float, float, Any] = (None, 0.0, 0.0, 0.0, None)
        self.law, self.bias = self._build_law(config)
        self.pi = PIController(kp=config.pi_kp, ki=config.pi_ki, effort_limit=config.effort_limit)
        self.envelope, self.bounds = safety_limits(config)
        self.excitation_run = ExcitationRun(config.excitation, config.nominal, effort_limit=config.effort_limit)
        self.estimator = self._build_estimator(config)
        self._derivatives: FourierDerivatives | None = None  # b' and b'' of the bias estimator's basis
        self.restart()

    @staticmethod
    def _build_estimator(config: ControllerConfig) -> StateEstimator | None:
        """The state estimator (core/estimator.py, doc/estimator.md), or None for ``state_estimator: none``."""
        return (
            StateEstimator(config.estimator, config.nominal, friction=config.friction)
            if config.state_estimator != "none"
            else None
        )

    @staticmethod
    def _build_law(config: ControllerConfig) -> tuple[AdaptiveSlidingLaw, AccelerationBiasEstimator | None]:
        c = config
        m_nominal, m_floor, m_ceiling = config_input_gain_bounds(c)
        law = AdaptiveSlidingLaw(
            c,
            make_basis(c.basis_type, count=c.basis_count, period=c.basis_period),
            m_nominal=m_nominal,
            m_floor=m_floor,
            m_ceiling=m_ceiling,
        )
        basis = law.basis
        bias = (
            AccelerationBiasEstimator(basis, gain=c.accel_bias_gain, observer_gain=c.accel_bias_observer_gain)
            if isinstance(basis, FourierBasis)
            else None
        )
        return law, bias

    def restart(self) -> None:
        """Forget the reference start, the estimates and the integrators."""
        # check_state's last array with its f, the config they were computed with and z
        self._checked: tuple[Vector, float, ControllerConfig, list[float]] | None = None
        self.start_stamp: float | None = None
        self.last_t: float | None = None
        self.reference: SineReference | SmoothStartReference | None = None
        # A warm start (core/warmstart.py) holds the loaded estimates until this t (s).
        self.hold_estimates_until = 0.0
        self.law.reset()
        if self.bias is not None:
            self.bias.reset()
        self.pi.reset()
        self.excitation_run.restart()
        if self.estimator is not None:
            self.estimator.reset()

    @property
    def started(self) -> bool:
        return self.start_stamp is not None

    def prepare(self, config: ControllerConfig) -> Reconfiguration:
        """Build everything ``config`` needs (basis, law, safety limits) without applying it.

        Raises InvalidArgumentError with a reason when it cannot be built; a
        node calls this in its parameter validation, so an accepted change
        cannot fail when applied.
        """
        old = self.config
        rebuild = any(getattr(old, name) != getattr(config, name) for name in BASIS_FIELDS)
        try:
            law, bias = self._build_law(config) if rebuild else (None, None)
            input_gain = config_input_gain_bounds(config)  # the law's own check, for what apply() sets
            ExcitationRun(config.excitation, config.nominal, effort_limit=config.effort_limit)
            estimator_changed = (config.state_estimator, config.estimator, config.nominal, config.friction) != (
                old.state_estimator,
                old.estimator,
                old.nominal,
                old.friction,
            )
            # A new estimator restarts from the next measurement.
            estimator = self._build_estimator(config) if estimator_changed else self.estimator
            limits = safety_limits(config)
        except (ArithmeticError, MemoryError) as exc:
            raise InvalidArgumentError(f"these settings cannot be built: {type(exc).__name__}: {exc}") from exc
        return Reconfiguration(
            config=config,
            rebuild=rebuild,
            law=law,
            bias=bias,
            input_gain=input_gain,
            limits=limits,
            estimator=estimator,
        )

    def apply(self, change: Reconfiguration) -> None:
        """Apply a ``prepare``d configuration from the next step on (see ``reconfigure``)."""
        config = change.config
        old, self.config = self.config, config
        if change.rebuild:
            assert change.law is not None
            self.law, self.bias = change.law, change.bias
        else:
            self.law.gains = config
            self.law.m_nominal, self.law.m_floor, self.law.m_ceiling = change.input_gain
            if self.bias is not None:
                self.bias.gain = config.accel_bias_gain
                self.bias.observer_gain = config.accel_bias_observer_gain
        self.pi.kp, self.pi.ki, self.pi.effort_limit = config.pi_kp, config.pi_ki, config.effort_limit
        if (config.excitation, config.nominal, config.effort_limit) != (old.excitation, old.nominal, old.effort_limit):
            # A parameter change keeps the run's start angles and never revives a run that has ended.
            self.excitation_run = self.excitation_run.reconfigured(
                config.excitation, config.nominal, effort_limit=config.effort_limit
            )
        self.envelope, self.bounds = change.limits
        self.estimator = change.estimator

    def reconfigure(self, config: ControllerConfig) -> None:
        """Apply new settings from the next step on.

        Gains take effect at once and keep the estimates. A change of the
        basis (type, count or period) rebuilds it and re-initialises the
        estimates to f_hat = 0, m_hat = nominal. A change of the nominal
        parameters changes z, f_offset and the projection bounds; the
        estimates are kept. Reference settings apply at the next restart.
        """
        self.apply(self.prepare(config))

    def _make_reference(self, y0: float) -> SineReference | SmoothStartReference:
        c = self.config
        base = SineReference(
            offset=c.reference_offset, amplitude=c.reference_amplitude, frequency=c.reference_frequency
        )
        if c.reference_ramp_time > 0.0:
            return SmoothStartReference(base, start=y0, ramp_time=c.reference_ramp_time)
        return base

    def reference_at(self, stamp: float) -> float:
        """The reference angle yd at a stamp (s, same clock as ``step``); NaN before the first step."""
        if self.reference is None or self.start_stamp is None:
            return math.nan
        return float(self.reference.derivatives(finite_scalar("stamp", stamp) - self.start_stamp)[0])

    def _coordinates(self, x1: float, x2: float, x3: float, x4: float) -> tuple[list[float], float]:
        """(z of (7), f of (8)) under the nominal model (and its friction), on floats."""
        config = self.config
        terms = self._nominal_terms
        if terms[0] is not config:  # the constants of (7)-(8), once per configuration
            nominal, friction = config.nominal, config.friction
            terms = self._nominal_terms = (
                config,
                nominal.gravity_term,
                nominal.link_stiffness,
                nominal.motor_stiffness,
                (friction, nominal) if friction.any else None,
            )
        return coordinates_and_drift(
            x1,
            x2,
            x3,
            x4,
            gravity_term=terms[1],
            link_stiffness=terms[2],
            motor_stiffness=terms[3],
            friction=terms[4],
        )

    def check_state(self, x: Vector | Sequence[float]) -> Vector:
        """``x`` (four numbers) as a float64 (4,) if a step may use it; raise InvalidArgumentError otherwise.

        Refused: non-finite values, a state outside the envelope of
        core/safety.py (ImplausibleStateError), and a state whose z of (7) or
        f of (8) under the nominal model is not finite. Changes nothing.
        """
        x, values = finite_vector_values("x", x, 4)
        x1, x2, x3, x4 = values
        self.envelope.check_values(x1, x2, x3, x4)
        z_values, f = self._coordinates(x1, x2, x3, x4)
        # z1, z2 are x1, x2 (finite): z3, z4 and f are what can overflow.
        if not (math.isfinite(z_values[2]) and math.isfinite(z_values[3]) and math.isfinite(f)):
            raise InvalidArgumentError(f"x = {values} gives a non-finite z = {z_values} or f = {f}")
        # The array returned is read-only and fresh: step() recognises it and reuses z and f rather
        # than check and compute them again (a node checks each state before its stamp rules).
        x.setflags(write=False)  # (flags.writeable = False calls this method by name: slower)
        self._checked = (x, f, self.config, z_values)
        return x

    def step(self, x: Vector, stamp: float, *, u_applied: float | None = None) -> ControlOutput:
        """One control step for the state x measured at ``stamp`` (s).

        The first call sets t = 0. Later stamps must increase: a repeated or
        earlier stamp raises InvalidArgumentError and changes nothing; so does
        any state ``check_state`` refuses. EstimateBoundError: the step would
        have left the estimates past their bounds; the controller has restarted.

        The pieces compute without changing anything until the mode's piece commits: the
        time base (``_time_base``: t, dt, the reference), the estimate of x (``_estimate``),
        the error e = z - yd of (7), then the mode's step (``_pi_step``, ``_excitation_step``
        or ``_law_step``).
        """
        checked = self._checked
        if checked is None or x is not checked[0] or checked[2] is not self.config:
            self.check_state(x)
            checked = self._checked
            assert checked is not None
        # From here on every number is checked once, where it enters; the law's kernel takes them as they are.
        x, f_measured, _, z_values = checked
        stamp = finite_scalar("stamp", stamp)
        t, dt, reference = self._time_base(stamp, x)
        if u_applied is not None:
            u_applied = finite_scalar("u_applied", u_applied)
        yd_values = reference.derivative_values(t)
        mode = self.config.control_mode
        # b(t), evaluated once for every piece that uses it (the law; the z3 error with the estimator).
        shared = mode == "asmc" or (self.bias is not None and self.estimator is not None)
        b = self.law.basis.evaluate_shared(t) if shared else None  # read, never kept: the basis's buffer
        estimate = self._estimate(x, t, dt, u_applied, b)
        f_model = f_measured
        if estimate is not None:  # x_measured -> x_hat; committed once the step is accepted
            x = estimate.x_hat  # finite: the estimator refuses any other
            x1, x2, x3, x4 = estimate.values
            z_values, f_model = self._coordinates(x1, x2, x3, x4)
        z = np.array(z_values)
        e_values = [z_values[0] - yd_values[0], z_values[1] - yd_values[1], z_values[2] - yd_values[2]]
        e_values.append(z_values[3] - yd_values[3])
        _check_finite("e", e_values)
        step = _Step(stamp, t, dt, reference, yd_values, x, z, z_values, e_values, estimate)
        if mode == "pi":
            return self._pi_step(step)
        if mode == "excitation":
            return self._excitation_step(step)
        assert b is not None
        return self._law_step(step, f_model, u_applied, b)

    def _time_base(self, stamp: float, x: Vector) -> tuple[float, float, SineReference | SmoothStartReference]:
        """(t, dt, reference) of a step at ``stamp``: t = 0 and a new reference at the first one."""
        if self.start_stamp is None:
            return 0.0, 0.0, self._make_reference(float(x[0]))
        t = stamp - self.start_stamp
        assert self.last_t is not None and self.reference is not None
        if not math.isfinite(t):
            raise InvalidArgumentError(f"t must be finite, got {t}")
        dt = t - self.last_t
        if not dt > 0.0:
            raise InvalidArgumentError(f"stamp {stamp} does not advance past the previous one (dt = {dt})")
        return t, dt, self.reference

    def _estimate(
        self, x: Vector, t: float, dt: float, u_applied: float | None, b: Vector | None
    ) -> EstimatorProposal | None:
        """The state estimator's proposal of x_hat for the measured x (core/estimator.py); None without one.

        ``b`` is b(t) (None only without the bias estimator).
        """
        if self.estimator is None:
            return None
        # The learnt z3 model error (core/bias.py) is a known input of the link acceleration.
        d3 = row_dot(self.bias.w, b) if self.bias is not None and b is not None else 0.0
        return self.estimator.propose_checked(x, dt, u_applied=u_applied, link_accel_correction=d3)

    def _pi_step(self, step: _Step) -> ControlOutput:
        """The report's PI baseline on e (s and ebar are still the surface of the error)."""
        c, e_values = self.config, step.e_values
        e = np.array(e_values)
        s, ebar = sliding_surface(c.surface, e, self.law.integral_e, c.lambda_)
        pi_step = self.pi.propose(e_values[0], step.dt)
        self._commit(step.stamp, step.t, step.reference)
        u = self.pi.commit(pi_step)
        self._commit_estimate(step.estimate, u)
        raw = self.pi.last_raw
        return ControlOutput(
            step.t, step.dt, np.array(step.yd_values), step.z, e, s, ebar, math.nan, math.nan, u, raw, 0.0, u != raw
        )

    def _excitation_step(self, step: _Step) -> ControlOutput:
        """The identification run, no tracking (core/excitation.py)."""
        self._commit(step.stamp, step.t, step.reference)  # the state passed every check: the run's step is its commit
        ex = self.excitation_run.step(step.x, step.t)
        self._commit_estimate(step.estimate, ex.u)
        yd = np.array([self.excitation_run.start_angle, 0.0, 0.0, 0.0, 0.0])
        nan, z = math.nan, step.z
        return ControlOutput(step.t, step.dt, yd, z, z - yd[:4], nan, nan, nan, nan, ex.u, ex.u_raw, 0.0, ex.saturated)

    def _law_step(self, step: _Step, f_model: float, u_applied: float | None, b: Vector) -> ControlOutput:
        """The adaptive sliding law (12)-(25), with the z3 model-error estimate when it is on.

        ``f_model`` is f of (8) under the nominal model at the state the law uses (the measured x,
        or x_hat with the estimator): the feedforward of ``model_feedforward``. ``b`` is b(t).
        """
        c, t, dt, z_values, e_values = self.config, step.t, step.dt, step.z_values, step.e_values
        if not c.model_feedforward:
            f_offset = 0.0
        else:
            f_offset = f_model
        adapt = t >= self.hold_estimates_until
        bias_step = None
        # count_nonzero: the test of w.any() (NaN counts) without the ufunc reduction, 0.5 against 1.5 us.
        if self.bias is not None and (c.accel_bias_gain > 0.0 or np.count_nonzero(self.bias.w)):
            # z3, z4 corrected by the learnt model error; its second derivative is a known part of z4'.
            # z2 is x2 (the same float): the observer's velocity.
            bias_step = self._bias_proposal(z_values[1], z_values[2], t, dt, b, adapt=adapt)
            e_values[2] -= bias_step.delta3
            e_values[3] -= bias_step.delta4
            f_offset -= bias_step.delta5
            _check_finite("e", e_values)
        yd4 = step.yd_values[4]
        if not math.isfinite(yd4):
            raise InvalidArgumentError(f"yd4 must be finite, got {yd4}")
        if not math.isfinite(f_offset):
            raise InvalidArgumentError(f"f_offset must be finite, got {f_offset}")
        u_prev = self.law.last_u if u_applied is None else u_applied
        # The law's kernel on the step's b(t) (checked numbers, as ``kernel_step`` takes them).
        k = self.law.kernel_step(e_values, yd4, 0.0, dt, f_offset=f_offset, u_prev=u_prev, adapt=adapt, b=b)
        try:
            self.bounds.check(
                w_f=k.w_f,
                w_m=k.w_m,
                integral_term=integral_term(c.lambda_, k.integral_e),
                period=self.law.basis.period,
                w_3=None if bias_step is None else bias_step.w,
                xi=None if bias_step is None else bias_step.xi,
            )
        except EstimateBoundError:
            self.restart()
            raise
        self._commit(step.stamp, t, step.reference)
        if bias_step is not None:
            assert self.bias is not None
            self.bias.commit(bias_step)
        self.law.commit_kernel(k)
        self._commit_estimate(step.estimate, k.u)
        e = np.array(e_values)
        yd = np.array(step.yd_values)
        return ControlOutput(t, dt, yd, step.z, e, k.s, k.ebar, k.f_hat, k.m_hat, k.u, k.u_raw, k.u_robust, k.saturated)

    def _bias_proposal(self, x2: float, z3: float, t: float, dt: float, b: Vector, *, adapt: bool) -> BiasStep:
        """``AccelerationBiasEstimator.propose`` on the step's b(t) and its derivatives (x2, z3 finite floats)."""
        bias = self.bias
        assert bias is not None
        derivatives = self._derivatives
        if derivatives is None or derivatives.basis is not bias.basis:  # built once per basis
            assert isinstance(bias.basis, FourierBasis)
            derivatives = self._derivatives = FourierDerivatives(bias.basis)
        d1, d2 = derivatives.at(t, b)
        return bias.propose_on(x2, z3, dt, b=b, d1=d1, d2=d2, adapt=adapt)

    def _commit_estimate(self, estimate: EstimatorProposal | None, u: float) -> None:
        """The step is accepted: the estimator takes its proposal, with the command it gave."""
        if estimate is not None and self.estimator is not None:
            self.estimator.commit(estimate, u_command=u)

    def _commit(self, stamp: float, t: float, reference: SineReference | SmoothStartReference) -> None:
        if self.start_stamp is None:
            self.start_stamp = stamp
            self.reference = reference
        self.last_t = t


class FourierDerivatives:
    r"""b(t), b'(t), b''(t) of a Fourier set at one t: core/bias.py's ``fourier_derivatives``, bit for bit.

    .. math::

        b'_{2k-1} = -\sqrt{2/T}\,\omega_k \sin(k\theta),\quad
        b'_{2k} = \sqrt{2/T}\,\omega_k \cos(k\theta),\quad
        b''_i = -\omega_k^2\, b_i,\qquad \omega_k = 2\pi k / T,\ \theta = 2\pi (t \bmod T) / T

    What ``fourier_derivatives`` builds per call and does not depend on t (the ks, their
    frequencies and the scaled ones) is built once here, and k theta is the basis's own
    (``FourierBasis.angles``, computed once a step for b(t)); every number that depends on t
    comes from the same operation on the same operands, so the three arrays are the same bits
    (a control step evaluates them once: the estimator's z3 correction, the bias estimator and
    the law share b(t)).
    """

    def __init__(self, basis: FourierBasis) -> None:
        self.basis = basis
        period, count = basis.period, basis.count
        scale = math.sqrt(2.0 / period)
        k_cos = np.arange(1, count // 2 + 1, dtype=np.float64)
        k_sin = np.arange(1, (count - 1) // 2 + 1, dtype=np.float64)
        w_cos = 2.0 * math.pi * k_cos / period
        w_sin = 2.0 * math.pi * k_sin / period
        self._sin_count = k_sin.size
        self._d1_cos, self._d1_sin = -scale * w_cos, scale * w_sin
        # -omega_k^2 in b's order (0 for b_0): b'' is one product with b. A product is the correctly
        # rounded one whatever the layout, so these are the bits of the cosines' and sines' halves.
        self._d2_scale = np.zeros(count)
        self._d2_scale[1::2], self._d2_scale[2::2] = -(w_cos**2), -(w_sin**2)
        # The outputs and the sines and cosines they scale, written in place each call (b'_0 = b''_0 = 0).
        self._d1, self._d2 = np.zeros(count), np.zeros(count)
        self._sin, self._cos = np.empty(k_cos.size), np.empty(k_sin.size)
        self._out = (self._d1[1::2], self._d1[2::2])  # views, built once
        self._angles: tuple[Vector, Vector] | None = None  # the basis's k theta buffer and its sines' head

    def at(self, t: float, b: Vector) -> tuple[Vector, Vector]:
        """(b'(t), b''(t)) for a checked t (a finite float) and b = ``basis.evaluate(t)``.

        Buffers that the next call overwrites: read them before (the bias estimator's step does).
        The sines and cosines keep their operands' and outputs' layouts (numpy may take another
        loop, so other bits, for another layout); the out arguments are positional (no keyword
        parsing).
        """
        k_theta = self.basis.angles(t)
        angles = self._angles
        if angles is None or angles[0] is not k_theta:  # the basis's one buffer: its head's view once
            angles = self._angles = (k_theta, k_theta[: self._sin_count])
        d1_cos, d1_sin = self._out
        np.multiply(self._d1_cos, np.sin(k_theta, self._sin), d1_cos)
        np.multiply(self._d1_sin, np.cos(angles[1], self._cos), d1_sin)
        np.multiply(self._d2_scale, b, self._d2)
        return self._d1, self._d2


class _Step(NamedTuple):
    """What the pieces of one step share: its time base, the state it uses and the error of (7)."""

    stamp: float  # s, as given
    t: float  # s since the reference start
    dt: float  # s
    reference: SineReference | SmoothStartReference
    yd_values: list[float]  # yd and its four derivatives
    x: Vector  # the measured x, or x_hat with the estimator
    z: Vector  # linearised coordinates of x (nominal parameters)
    z_values: list[float]
    e_values: list[float]  # e and its three derivatives (the law's piece corrects the upper two in place)
    estimate: EstimatorProposal | None


def _check_finite(name: str, values: list[float]) -> None:
    """InvalidArgumentError unless every value is finite (the message of ``finite_vector``)."""
    if not all(map(math.isfinite, values)):
        raise InvalidArgumentError(f"{name} must be finite, got {values}")


@dataclass(frozen=True)
class Reconfiguration:
    """What ``FlexibleJointController.prepare`` built for a new configuration."""

    config: ControllerConfig
    rebuild: bool  # the basis changed: a new law and bias estimator (estimates re-initialised)
    law: AdaptiveSlidingLaw | None
    bias: AccelerationBiasEstimator | None
    input_gain: tuple[float, float, float]  # m_nominal, m_floor, m_ceiling of the m_hat projection
    limits: tuple[SafetyEnvelope, EstimateBounds]
    estimator: StateEstimator | None  # the one to use from the next step (rebuilt when its settings changed)


def config_input_gain_bounds(config: ControllerConfig) -> tuple[float, float, float]:
    """The nominal m = K/(I J) of (8) and the m_hat bounds (fractions of it) that ``config`` sets."""
    m_nominal = config.nominal.input_gain
    return input_gain_bounds(m_nominal, config.m_hat_floor * m_nominal, config.m_hat_ceiling * m_nominal)


def safety_limits(config: ControllerConfig) -> tuple[SafetyEnvelope, EstimateBounds]:
    """The state envelope and the estimate bounds of core/safety.py for ``config``."""
    envelope = SafetyEnvelope.from_model(
        config.nominal,
        effort_limit=config.effort_limit,
        reference_offset=config.reference_offset,
        reference_amplitude=config.reference_amplitude,
        reference_frequency=config.reference_frequency,
    ).overridden(
        position_limit=config.position_limit,
        velocity_limit=config.velocity_limit,
        deflection_limit=config.deflection_limit,
    )
    bounds = EstimateBounds.from_config(
        nominal=config.nominal,
        envelope=envelope,
        effort_limit=config.effort_limit,
        m_ceiling=config_input_gain_bounds(config)[2],
        eta=config.eta,
    )
    for name, value in (*vars(envelope).items(), *vars(bounds).items()):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidArgumentError(f"these settings give a safety limit {name} of {value!r}")
    return envelope, bounds
