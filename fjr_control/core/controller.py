"""The controller a node runs: measured x and a time stamp in, a torque out.

It turns x into the linearised coordinates z of eq. (7) with the *nominal*
parameters, builds the reference at the first state it sees (t = 0 there),
and runs either the adaptive sliding law (``asmc``) or the report's PI
baseline (``pi``). With ``state_estimator: kalman`` the measured x is first
replaced by the estimate of core/estimator.py (committed only with the step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from fjr_control.core.basis import BASIS_TYPES, FourierBasis, make_basis
from fjr_control.core.bias import AccelerationBiasEstimator
from fjr_control.core.coordinates import drift_term, linearising_coordinates
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.estimator import STATE_ESTIMATORS, EstimatorProposal, EstimatorSettings, StateEstimator
from fjr_control.core.law import SATURATION_RULES, AdaptiveSlidingLaw, SlidingGains
from fjr_control.core.pi import PIController
from fjr_control.core.plant import PlantParameters, Vector
from fjr_control.core.reference import SineReference, SmoothStartReference
from fjr_control.core.surface import SURFACES
from fjr_control.core.validation import choice, finite_scalar, finite_vector, non_negative, positive, positive_int

CONTROL_MODES = ("asmc", "pi")

# Fields whose change rebuilds the basis and so re-initialises the estimates.
BASIS_FIELDS = ("basis_type", "basis_count", "basis_period")
# Fields whose change rebuilds the state estimator (it restarts from the next measurement).
ESTIMATOR_FIELDS = (
    "state_estimator",
    "state_estimator_encoder_counts",
    "state_estimator_angle_noise",
    "state_estimator_torque_noise",
    "state_estimator_delay_periods",
    "state_estimator_period",
)
# Fields that only matter when the reference is built (at the first state).
REFERENCE_FIELDS = ("reference_offset", "reference_amplitude", "reference_frequency", "reference_ramp_time")


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Every tuning knob of the controller; names follow the ROS parameters."""

    control_mode: str = "asmc"
    lambda_: float = 700.0  # 1/s
    eta: float = 2000.0  # 1/s
    basis_type: str = "fourier"
    basis_count: int = 300
    basis_period: float = 2.0 * math.pi / 5.0  # s
    gamma_f: float = 1.0
    gamma_m: float = 1.0
    robust_gain: float = 0.0
    boundary_layer: float = 1.0
    surface: str = "proportional"
    effort_limit: float = 1.0e6  # N m
    m_hat_floor: float = 0.1  # fraction of the nominal m
    m_hat_ceiling: float = 10.0  # fraction of the nominal m
    model_feedforward: bool = False
    adaptation_dead_zone: float = 0.0  # units of s
    adaptation_on_saturation: str = "continue"
    adaptation_leakage: float = 0.0  # 1/s
    adaptation_normalisation: float = 0.0  # units of s
    accel_bias_gain: float = 0.0  # gamma_3 of core/bias.py; 0 = no estimate of the z3 model error
    accel_bias_observer_gain: float = 50.0  # L of core/bias.py, 1/s
    pi_kp: float = 2.0  # N m / rad
    pi_ki: float = 0.001  # N m / (rad s)
    reference_offset: float = 2.0 * math.pi  # rad
    reference_amplitude: float = 2.0 * math.pi  # rad
    reference_frequency: float = 5.0  # rad/s
    reference_ramp_time: float = 0.0  # s; > 0 starts smoothly from the measured angle
    # State estimator (core/estimator.py): x_measured -> x_hat before z of eq. (7); "none" = x as measured.
    state_estimator: str = "none"
    state_estimator_encoder_counts: int = 4096  # counts per turn of the rig's angle sensors
    state_estimator_angle_noise: float = 0.5  # counts, std of the angle noise beyond quantisation
    state_estimator_torque_noise: float = 0.03  # N m, std of the torque the nominal model misses
    state_estimator_delay_periods: int = 1  # the rig's measurement delay, periods
    state_estimator_period: float = 1.0e-3  # s, the rig's sampling period
    nominal: PlantParameters = field(default_factory=PlantParameters)

    def __post_init__(self) -> None:
        choice("control_mode", self.control_mode, CONTROL_MODES)
        choice("basis_type", self.basis_type, BASIS_TYPES)
        choice("surface", self.surface, SURFACES)
        choice("adaptation_on_saturation", self.adaptation_on_saturation, SATURATION_RULES)
        positive_int("basis_count", self.basis_count)
        for name in ("lambda_", "eta", "basis_period", "boundary_layer", "effort_limit", "m_hat_floor"):
            object.__setattr__(self, name, positive(name.rstrip("_"), getattr(self, name)))
        for name in (
            "gamma_f",
            "gamma_m",
            "robust_gain",
            "pi_kp",
            "pi_ki",
            "reference_ramp_time",
            "adaptation_dead_zone",
            "adaptation_leakage",
            "adaptation_normalisation",
            "accel_bias_gain",
        ):
            object.__setattr__(self, name, non_negative(name, getattr(self, name)))
        for name in ("reference_offset", "reference_amplitude", "reference_frequency"):
            object.__setattr__(self, name, finite_scalar(name, getattr(self, name)))
        ceiling = positive("m_hat_ceiling", self.m_hat_ceiling)
        if ceiling <= self.m_hat_floor:
            raise InvalidArgumentError(f"m_hat_ceiling must be > m_hat_floor ({self.m_hat_floor}), got {ceiling}")
        object.__setattr__(
            self, "accel_bias_observer_gain", positive("accel_bias_observer_gain", self.accel_bias_observer_gain)
        )
        if self.accel_bias_gain > 0.0 and self.basis_type != "fourier":
            raise InvalidArgumentError("accel_bias_gain > 0 needs basis_type fourier (it uses b' and b'')")
        if not isinstance(self.model_feedforward, bool):
            raise InvalidArgumentError(f"model_feedforward must be a bool, got {self.model_feedforward!r}")
        if not isinstance(self.nominal, PlantParameters):
            raise InvalidArgumentError("nominal must be a PlantParameters")
        choice("state_estimator", self.state_estimator, STATE_ESTIMATORS)
        if self.state_estimator != "none":
            StateEstimator(self.estimator_settings(), self.nominal)  # refuses settings without a steady filter

    def estimator_settings(self) -> EstimatorSettings:
        """The estimator's settings (validated); only meaningful when state_estimator is not none."""
        return EstimatorSettings(
            kind=self.state_estimator,
            encoder_counts=self.state_estimator_encoder_counts,
            angle_noise=self.state_estimator_angle_noise,
            torque_noise=self.state_estimator_torque_noise,
            delay_periods=self.state_estimator_delay_periods,
            period=self.state_estimator_period,
        )

    @property
    def gains(self) -> SlidingGains:
        return SlidingGains(
            lambda_=self.lambda_,
            eta=self.eta,
            gamma_f=self.gamma_f,
            gamma_m=self.gamma_m,
            robust_gain=self.robust_gain,
            boundary_layer=self.boundary_layer,
            effort_limit=self.effort_limit,
            surface=self.surface,
            adaptation_dead_zone=self.adaptation_dead_zone,
            adaptation_on_saturation=self.adaptation_on_saturation,
            adaptation_leakage=self.adaptation_leakage,
            adaptation_normalisation=self.adaptation_normalisation,
        )

    def with_values(self, **values: Any) -> ControllerConfig:
        """A validated copy with some fields changed (unknown names refused)."""
        known = {item.name for item in fields(self)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InvalidArgumentError(f"unknown controller settings: {', '.join(unknown)}")
        return replace(self, **values)


@dataclass(frozen=True)
class ControlOutput:
    """One control step: the command and the internals a user debugs the law with.

    In ``pi`` mode s, ebar are still the surface of the error; f_hat and m_hat are NaN.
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
    """Measured state + stamp in, torque out; the reference starts at the first state."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self._build_law()
        self.pi = PIController(kp=config.pi_kp, ki=config.pi_ki, effort_limit=config.effort_limit)
        self._build_estimator()
        self.restart()

    def _build_estimator(self) -> None:
        c = self.config
        self.estimator = StateEstimator(c.estimator_settings(), c.nominal) if c.state_estimator != "none" else None

    def _build_law(self) -> None:
        c = self.config
        m_nominal = c.nominal.input_gain
        self.law = AdaptiveSlidingLaw(
            c.gains,
            make_basis(c.basis_type, count=c.basis_count, period=c.basis_period),
            m_nominal=m_nominal,
            m_floor=c.m_hat_floor * m_nominal,
            m_ceiling=c.m_hat_ceiling * m_nominal,
        )
        basis = self.law.basis
        self.bias = (
            AccelerationBiasEstimator(basis, gain=c.accel_bias_gain, observer_gain=c.accel_bias_observer_gain)
            if isinstance(basis, FourierBasis)
            else None
        )

    def restart(self) -> None:
        """Forget the reference start, the estimates and the integrators."""
        self.start_stamp: float | None = None
        self.last_t: float | None = None
        self.reference: SineReference | SmoothStartReference | None = None
        self.law.reset()
        if self.bias is not None:
            self.bias.reset()
        self.pi.reset()
        if self.estimator is not None:
            self.estimator.reset()

    @property
    def started(self) -> bool:
        return self.start_stamp is not None

    def reconfigure(self, config: ControllerConfig) -> None:
        """Apply new settings from the next step on.

        Gains take effect at once and keep the estimates. A change of the
        basis (type, count or period) rebuilds it and re-initialises the
        estimates to f_hat = 0, m_hat = nominal. A change of the nominal
        parameters changes z, f_offset and the projection bounds; the
        estimates are kept. Reference settings apply at the next restart.
        """
        old = self.config
        self.config = config
        if any(getattr(old, name) != getattr(config, name) for name in BASIS_FIELDS):
            self._build_law()
        else:
            m_nominal = config.nominal.input_gain
            self.law.gains = config.gains
            self.law.m_nominal = m_nominal
            self.law.m_floor = config.m_hat_floor * m_nominal
            self.law.m_ceiling = config.m_hat_ceiling * m_nominal
            if self.bias is not None:
                self.bias.gain = config.accel_bias_gain
                self.bias.observer_gain = config.accel_bias_observer_gain
        self.pi.kp, self.pi.ki, self.pi.effort_limit = config.pi_kp, config.pi_ki, config.effort_limit
        if (
            any(getattr(old, name) != getattr(config, name) for name in ESTIMATOR_FIELDS)
            or old.nominal != config.nominal
        ):
            self._build_estimator()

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

    def step(self, x: Vector, stamp: float, *, u_applied: float | None = None) -> ControlOutput:
        """One control step for the state x measured at ``stamp`` (s).

        The first call sets t = 0. Later stamps must increase: a repeated or
        earlier stamp raises InvalidArgumentError and changes nothing.
        """
        x = finite_vector("x", x, 4)
        stamp = finite_scalar("stamp", stamp)
        if self.start_stamp is None:
            t = 0.0
            dt = 0.0
        else:
            t = stamp - self.start_stamp
            assert self.last_t is not None
            dt = t - self.last_t
            if not dt > 0.0:
                raise InvalidArgumentError(f"stamp {stamp} does not advance past the previous one (dt = {dt})")
        if self.start_stamp is None:
            self.start_stamp = stamp
            self.reference = self._make_reference(float(x[0]))
        assert self.reference is not None
        self.last_t = t
        c = self.config
        yd = self.reference.derivatives(t)
        # --- state estimator (issue 16): x_measured -> x_hat; committed once the step has its command.
        proposal: EstimatorProposal | None = None
        if self.estimator is not None:
            # The learnt z3 model error (core/bias.py) is a known input of the link acceleration.
            d3 = float(self.bias.w @ self.law.basis.evaluate(t)) if self.bias is not None else 0.0
            proposal = self.estimator.propose(x, dt, u_applied=u_applied, link_accel_correction=d3)
            x = proposal.x_hat
        # ---
        z = linearising_coordinates(x, c.nominal)
        e = z - yd[:4]
        if c.control_mode == "pi":
            s, ebar = self.law.surface(e)
            u = self.pi.step(float(e[0]), dt)
            self._commit_estimate(proposal, u)
            return ControlOutput(
                t, dt, yd, z, e, s, ebar, math.nan, math.nan, u, self.pi.last_raw, 0.0, u != self.pi.last_raw
            )
        f_offset = drift_term(x, c.nominal) if c.model_feedforward else 0.0
        if self.bias is not None and (c.accel_bias_gain > 0.0 or np.any(self.bias.w)):
            # z3, z4 corrected by the learnt model error; its second derivative is a known part of z4'.
            d3, d4, d5 = self.bias.step(float(x[1]), float(z[2]), t, dt)
            e = e.copy()
            e[2] -= d3
            e[3] -= d4
            f_offset -= d5
        out = self.law.step(e, float(yd[4]), t, dt, f_offset=f_offset, u_applied=u_applied)
        self._commit_estimate(proposal, out.u)
        return ControlOutput(
            t, dt, yd, z, e, out.s, out.ebar, out.f_hat, out.m_hat, out.u, out.u_raw, out.u_robust, out.saturated
        )

    def _commit_estimate(self, proposal: EstimatorProposal | None, u: float) -> None:
        """The step is accepted: the estimator takes its proposal (issue 16's transactional rule)."""
        if proposal is not None and self.estimator is not None:
            self.estimator.commit(proposal, u_command=u)
