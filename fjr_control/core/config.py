"""ControllerConfig: every tuning knob of the controller, declared once (core/spec.py).

Each field carries its ROS name, unit, range and description; the ROS
parameters, their descriptors, the tables of doc/parameters.md and the one check of each
value all come from these declarations. The law (core/law.py) reads its gains
from this object directly, so no second copy of a field exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from fjr_control.core.basis import BASIS_TYPES
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.estimator import STATE_ESTIMATORS, EstimatorSettings, StateEstimator
from fjr_control.core.excitation import ExcitationSettings
from fjr_control.core.friction import NominalFriction
from fjr_control.core.plant import PlantParameters
from fjr_control.core.spec import above, check_fields, field_specs, needs, param
from fjr_control.core.surface import SURFACES

CONTROL_MODES = ("asmc", "pi", "excitation")
SATURATION_RULES = ("continue", "freeze")

# Fields whose change rebuilds the basis and so re-initialises the estimates.
BASIS_FIELDS = ("basis_type", "basis_count", "basis_period")

# A step at 10,000 terms costs ~0.2 ms here (a fifth of a 1 kHz period), 100,000 cost 3.4 ms.
MAX_BASIS_COUNT = 10_000


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Every tuning knob of the controller; ROS names as the fields' (``lambda_`` is ``lambda``)."""

    control_mode: str = param(
        "asmc",
        "control law: adaptive sliding (asmc), the report's PI baseline, or the identification run (excitation)",
        choices=CONTROL_MODES,
    )
    lambda_: float = param(700.0, "sliding-surface bandwidth lambda of eq. (9)", "1/s", name="lambda", positive=True)
    eta: float = param(2000.0, "reaching gain eta of eq. (12)", "1/s", positive=True)
    basis_type: str = param("fourier", "orthonormal basis of the FAT estimates", choices=BASIS_TYPES)
    basis_count: int = param(
        300,
        "number of orthonormal basis functions (the ceiling: a step at 10,000 terms costs ~0.2 ms)",
        "1",
        low=1,
        high=MAX_BASIS_COUNT,
    )
    basis_period: float = param(2.0 * math.pi / 5.0, "window/period T of the basis", "s", positive=True)
    gamma_f: float = param(1.0, "adaptation gain Q_f^-1 of w_f in eq. (17); 0 freezes f_hat", "1", low=0.0)
    gamma_m: float = param(1.0, "adaptation gain Q_m^-1 of w_m in eq. (17); 0 freezes m_hat", "1", low=0.0)
    robust_gain: float = param(0.0, "robust term gain delta of eq. (24); 0 turns it off", "rad/s^4", low=0.0)
    boundary_layer: float = param(1.0, "boundary layer phi of sat(s/phi) in the robust term", "rad/s^3", positive=True)
    surface: str = param("proportional", "sliding surface: eq. (9) or its integral variant", choices=SURFACES)
    effort_limit: float = param(1.0e6, "the command is clipped to +-effort_limit", "N m", positive=True)
    m_hat_floor: float = param(0.1, "lower bound of m_hat as a fraction of the nominal K/(I J)", "1", positive=True)
    m_hat_ceiling: float = param(
        10.0,
        "upper bound of m_hat as a fraction of the nominal K/(I J)",
        "1",
        positive=True,
        rules=(above("m_hat_floor"),),
    )
    model_feedforward: bool = param(False, "add the nominal model's f(x) to f_hat (FAT then learns the residual)")
    adaptation_dead_zone: float = param(
        0.0,
        "updates (17) driven by s - d sat(s/d): no adaptation while |s| <= d; 0 = off",
        "rad/s^3",
        low=0.0,
    )
    adaptation_on_saturation: str = param(
        "continue",
        "continue adapting, or freeze the estimates over a step whose command was clipped",
        choices=SATURATION_RULES,
    )
    adaptation_leakage: float = param(
        0.0,
        "sigma-modification: the estimates leak back to their initial values at this rate; 0 = off",
        "1/s",
        low=0.0,
    )
    adaptation_normalisation: float = param(
        0.0,
        "updates (17) divided by 1 + |s|/s0 (bounded rate in big transients); 0 = off",
        "rad/s^3",
        low=0.0,
    )
    accel_bias_gain: float = param(
        0.0,
        "FAT gain of the estimate of the nominal model's error in the link acceleration z3 (it uses b' and b'' "
        "of the Fourier basis); 0 = off",
        "rad^-1 s^2",
        low=0.0,
        rules=(needs("basis_type", "fourier"),),
    )
    accel_bias_observer_gain: float = param(
        50.0, "gain L of the link-velocity observer that drives that estimate", "1/s", positive=True
    )
    pi_kp: float = param(2.0, "PI baseline proportional gain", "N m/rad", low=0.0)
    pi_ki: float = param(0.001, "PI baseline integral gain", "N m/(rad s)", low=0.0)
    reference_offset: float = param(2.0 * math.pi, "a of yd = a + b sin(w t)", "rad")
    reference_amplitude: float = param(2.0 * math.pi, "b of yd = a + b sin(w t)", "rad")
    reference_frequency: float = param(5.0, "w of yd = a + b sin(w t)", "rad/s")
    reference_ramp_time: float = param(
        0.0, "smooth start from the measured angle over this time; 0 = the report's step", "s", low=0.0
    )
    # The rig's envelope (core/safety.py): a state outside it gets no command. 0 = derived from the model.
    position_limit: float = param(
        0.0, "plausible |x1| and |x3|; 0 = derived from the nominal model, limit and reference", "rad", low=0.0
    )
    velocity_limit: float = param(
        0.0, "plausible |x2| and |x4|; 0 = derived from the nominal model, limit and reference", "rad/s", low=0.0
    )
    deflection_limit: float = param(
        0.0, "plausible spring deflection |x1 - x3|; 0 = derived from the nominal model and limit", "rad", low=0.0
    )
    # State estimator (core/estimator.py, doc/estimator.md): x_measured -> x_hat before z of eq. (7).
    state_estimator: str = param(
        "none",
        "estimate the state from the measured angles and the applied torque before the law uses it; none = as "
        "measured, kalman = Kalman filter on the nominal linear model of eq. (5)",
        choices=STATE_ESTIMATORS,
    )
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    nominal: PlantParameters = field(default_factory=PlantParameters)
    # The nominal model's friction (core/friction.py): in z, f of (7)-(8) and in the estimator's model.
    friction: NominalFriction = field(default_factory=NominalFriction)
    # control_mode excitation: the identification run of the bring-up (core/excitation.py, doc/identification.md).
    excitation: ExcitationSettings = field(default_factory=ExcitationSettings)

    def __post_init__(self) -> None:
        check_fields(self)  # each field's range and the rules across fields
        if not isinstance(self.nominal, PlantParameters):
            raise InvalidArgumentError("nominal must be a PlantParameters")
        if not isinstance(self.friction, NominalFriction):
            raise InvalidArgumentError("friction must be a NominalFriction")
        if not isinstance(self.excitation, ExcitationSettings):
            raise InvalidArgumentError("excitation must be an ExcitationSettings")
        if not isinstance(self.estimator, EstimatorSettings):
            raise InvalidArgumentError("estimator must be an EstimatorSettings")
        if self.state_estimator != "none":
            # refuses settings without a steady filter
            StateEstimator(self.estimator, self.nominal, friction=self.friction)

    def with_values(self, **values: Any) -> ControllerConfig:
        """A validated copy with some settings changed, by field name or by ROS name (unknown names refused).

        The nested settings take their ROS names: ``state_estimator_angle_noise=1.0`` changes
        ``estimator.angle_noise``, ``excitation_amplitude=0.3`` ``excitation.amplitude``.
        """
        own = {item.name for item in fields(self)}
        nested: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        unknown = []
        for name, value in values.items():
            if name in own:
                top[name] = value
                continue
            for attribute in ("estimator", "excitation", "nominal", "friction"):
                field_name = _ros_field(type(getattr(self, attribute)), name)
                if field_name is not None:
                    nested.setdefault(attribute, {})[field_name] = value
                    break
            else:
                unknown.append(name)
        if unknown:
            raise InvalidArgumentError(f"unknown controller settings: {', '.join(sorted(unknown))}")
        for attribute, changes in nested.items():
            top[attribute] = replace(getattr(self, attribute), **changes)
        return replace(self, **top)


def _ros_field(cls: type, ros_name: str) -> str | None:
    """The field of ``cls`` whose ROS name is ``ros_name``, if any."""
    for field_name, spec in field_specs(cls):
        if spec.name == ros_name:
            return field_name
    return None
