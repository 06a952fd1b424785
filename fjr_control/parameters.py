"""The ROS parameters of the nodes as plain data, and their mapping to the core.

Both the nodes (which declare each spec with a ParameterDescriptor) and the
offline runner (which reads the same YAML parameter files) go through this
module, so a parameter file means the same thing everywhere. No rclpy here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fjr_control.core.basis import BASIS_TYPES
from fjr_control.core.controller import CONTROL_MODES, ControllerConfig
from fjr_control.core.errors import FjrError, InvalidArgumentError
from fjr_control.core.law import SATURATION_RULES
from fjr_control.core.plant import PlantParameters
from fjr_control.core.rig import VELOCITY_SOURCES, RigConfig
from fjr_control.core.surface import SURFACES


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: its default (which fixes its type), unit and range."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None  # inclusive unless low_open
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False

    @property
    def full_description(self) -> str:
        text = self.description
        if self.unit:
            text += f" [{self.unit}]"
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        elif self.low is not None:
            text += (
                f" ({'>' if self.low_open else '>='} {self.low:g}"
                + (f", <= {self.high:g}" if self.high is not None else "")
                + ")"
            )
        return text

    def check(self, value: Any) -> Any:
        """Return the value if it fits this spec; raise InvalidArgumentError with a reason otherwise."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if expected is list:
            if not isinstance(value, (list, tuple)) or len(value) != len(self.default):
                raise InvalidArgumentError(f"{self.name} must be a list of {len(self.default)} numbers, got {value!r}")
            value = [float(v) for v in value]
            if not all(math.isfinite(v) for v in value):
                raise InvalidArgumentError(f"{self.name} must be finite, got {value!r}")
            return value
        if type(value) is not expected:
            raise InvalidArgumentError(f"{self.name} must be of type {expected.__name__}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidArgumentError(f"{self.name} must be finite, got {value}")
        if self.choices and value not in self.choices:
            raise InvalidArgumentError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        if self.low is not None and isinstance(value, (int, float)):
            if value < self.low or (self.low_open and value == self.low):
                raise InvalidArgumentError(
                    f"{self.name} must be {'>' if self.low_open else '>='} {self.low:g}, got {value}"
                )
            if self.high is not None and value > self.high:
                raise InvalidArgumentError(f"{self.name} must be <= {self.high:g}, got {value}")
        return value


def _positive(name: str, default: float, description: str, unit: str) -> ParamSpec:
    return ParamSpec(name, default, description, unit, low=0.0, low_open=True)


def _non_negative(name: str, default: float, description: str, unit: str) -> ParamSpec:
    return ParamSpec(name, default, description, unit, low=0.0)


_PLANT = PlantParameters()
# A physical floor: a micro-motor's rotor is ~1e-8 kg m^2, and I J must not underflow in K/(I J).
MIN_INERTIA = 1.0e-9  # kg m^2
# A step at 10,000 terms costs ~0.2 ms here (a fifth of a 1 kHz period), 100,000 cost 3.4 ms.
MAX_BASIS_COUNT = 10_000
PLANT_SPECS = (
    _positive("mass", _PLANT.mass, "link mass M", "kg"),
    _positive("com_length", _PLANT.com_length, "distance from the joint to the link's centre of mass L", "m"),
    ParamSpec(
        "link_inertia",
        _PLANT.link_inertia,
        "link inertia I (the floor is a tenth of the smallest micro-motor rotor's)",
        "kg m^2",
        low=MIN_INERTIA,
    ),
    _positive("stiffness", _PLANT.stiffness, "joint spring stiffness K", "N m/rad"),
    ParamSpec(
        "rotor_inertia",
        _PLANT.rotor_inertia,
        "rotor inertia J (link side of the gear; the floor as for I)",
        "kg m^2",
        low=MIN_INERTIA,
    ),
    _positive("gravity", _PLANT.gravity, "gravitational acceleration g", "m/s^2"),
)

_C = ControllerConfig()
CONTROLLER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "control_mode",
        _C.control_mode,
        "control law: adaptive sliding (asmc) or the report's PI baseline",
        choices=CONTROL_MODES,
    ),
    _positive("lambda", _C.lambda_, "sliding-surface bandwidth lambda of eq. (9)", "1/s"),
    _positive("eta", _C.eta, "reaching gain eta of eq. (12)", "1/s"),
    ParamSpec("basis_type", _C.basis_type, "orthonormal basis of the FAT estimates", choices=BASIS_TYPES),
    ParamSpec(
        "basis_count",
        _C.basis_count,
        "number of orthonormal basis functions (the ceiling: a step at 10,000 terms costs ~0.2 ms)",
        "1",
        low=1,
        high=MAX_BASIS_COUNT,
    ),
    _positive("basis_period", _C.basis_period, "window/period T of the basis", "s"),
    _non_negative("gamma_f", _C.gamma_f, "adaptation gain Q_f^-1 of w_f in eq. (17); 0 freezes f_hat", "1"),
    _non_negative("gamma_m", _C.gamma_m, "adaptation gain Q_m^-1 of w_m in eq. (17); 0 freezes m_hat", "1"),
    _non_negative("robust_gain", _C.robust_gain, "robust term gain delta of eq. (24); 0 turns it off", "rad/s^4"),
    _positive("boundary_layer", _C.boundary_layer, "boundary layer phi of sat(s/phi) in the robust term", "rad/s^3"),
    ParamSpec("surface", _C.surface, "sliding surface: eq. (9) or its integral variant", choices=SURFACES),
    _positive("effort_limit", _C.effort_limit, "the command is clipped to +-effort_limit", "N m"),
    _positive("m_hat_floor", _C.m_hat_floor, "lower bound of m_hat as a fraction of the nominal K/(I J)", "1"),
    _positive("m_hat_ceiling", _C.m_hat_ceiling, "upper bound of m_hat as a fraction of the nominal K/(I J)", "1"),
    ParamSpec(
        "model_feedforward",
        _C.model_feedforward,
        "add the nominal model's f(x) to f_hat (FAT then learns the residual)",
    ),
    _non_negative(
        "adaptation_dead_zone",
        _C.adaptation_dead_zone,
        "updates (17) driven by s - d sat(s/d): no adaptation while |s| <= d; 0 = off",
        "rad/s^3",
    ),
    ParamSpec(
        "adaptation_on_saturation",
        _C.adaptation_on_saturation,
        "continue adapting, or freeze the estimates over a step whose command was clipped",
        choices=SATURATION_RULES,
    ),
    _non_negative(
        "adaptation_leakage",
        _C.adaptation_leakage,
        "sigma-modification: the estimates leak back to their initial values at this rate; 0 = off",
        "1/s",
    ),
    _non_negative(
        "adaptation_normalisation",
        _C.adaptation_normalisation,
        "updates (17) divided by 1 + |s|/s0 (bounded rate in big transients); 0 = off",
        "rad/s^3",
    ),
    _non_negative(
        "accel_bias_gain",
        _C.accel_bias_gain,
        "FAT gain of the estimate of the nominal model's error in the link acceleration z3; 0 = off",
        "rad^-1 s^2",
    ),
    _positive(
        "accel_bias_observer_gain",
        _C.accel_bias_observer_gain,
        "gain L of the link-velocity observer that drives that estimate",
        "1/s",
    ),
    _non_negative("pi_kp", _C.pi_kp, "PI baseline proportional gain", "N m/rad"),
    _non_negative("pi_ki", _C.pi_ki, "PI baseline integral gain", "N m/(rad s)"),
    ParamSpec("reference_offset", _C.reference_offset, "a of yd = a + b sin(w t)", "rad"),
    ParamSpec("reference_amplitude", _C.reference_amplitude, "b of yd = a + b sin(w t)", "rad"),
    ParamSpec("reference_frequency", _C.reference_frequency, "w of yd = a + b sin(w t)", "rad/s"),
    _non_negative(
        "reference_ramp_time",
        _C.reference_ramp_time,
        "smooth start from the measured angle over this time; 0 = the report's step",
        "s",
    ),
) + PLANT_SPECS

_R = RigConfig()
MIN_PERIOD = 1.0e-6  # s: 1 MHz, far above any rig driver; a period in ns must be >= 1
SIM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "mode",
        "lockstep",
        "lockstep (wait for each command) or realtime (wall-clock period)",
        choices=("lockstep", "realtime"),
    ),
    ParamSpec(
        "period",
        _R.period,
        "state publishing period = control period",
        "s",
        low=MIN_PERIOD,
        high=1.0,
    ),
    ParamSpec("initial_state", list(_R.initial_state), "x1..x4 at t = 0", "rad, rad/s, rad, rad/s"),
    _positive("effort_limit", _R.effort_limit, "the torque the motor can give", "N m"),
    _non_negative(
        "command_timeout",
        0.1,  # a dead controller's last command must not be held forever by default
        "steady-clock time without a fresh command before zero effort is applied; 0 = never (unsafe on a rig)",
        "s",
    ),
    ParamSpec(
        "max_step",
        _R.max_step,
        "largest RK4 sub-step of the plant integration (at most 100,000 sub-steps a period)",
        "s",
        low=MIN_PERIOD / 100.0,
        high=1.0,
    ),
    _non_negative(
        "noise_std", _R.noise_std, "standard deviation of Gaussian measurement noise on every state", "rad, rad/s"
    ),
    ParamSpec("encoder_counts", _R.encoder_counts, "encoder counts per turn on both angles; 0 = exact", "1", low=0),
    ParamSpec("delay_periods", _R.delay_periods, "measurement delay in whole periods", "1", low=0),
    ParamSpec("seed", _R.seed, "seed of the measurement noise", "1", low=0),
    ParamSpec(
        "velocity_source",
        _R.velocity_source,
        "reported velocities: the plant's (true) or the backward difference of the sensed angles over one period",
        choices=VELOCITY_SOURCES,
    ),
    _non_negative(
        "velocity_filter_time",
        _R.velocity_filter_time,
        "time constant of a first-order low-pass on differenced velocities; 0 = none",
        "s",
    ),
    _non_negative("load_step_time", _R.load_step_time, "time at which the link mass steps", "s"),
    _positive("load_step_factor", _R.load_step_factor, "link mass multiplier from load_step_time on; 1 = none", "1"),
    ParamSpec(
        "load_periodic_amplitude",
        _R.load_periodic_amplitude,
        "link mass varies as M (1 + a sin(w t)); this is a",
        "1",
        low=0.0,
        high=0.95,
    ),
    ParamSpec("load_periodic_frequency", _R.load_periodic_frequency, "w of the periodic link-mass variation", "rad/s"),
    _non_negative("duration", 0.0, "stop cleanly after this much simulated time; 0 = run until stopped", "s"),
) + PLANT_SPECS

# Parameters only the controller node has (not ControllerConfig fields).
CONTROLLER_NODE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "ros2_control_topic",
        "",
        "also publish std_msgs/Float64MultiArray [u] on this topic (e.g. effort_controller/commands); '' = off",
        read_only=True,
    ),
    ParamSpec("start_enabled", True, "armed at start; fjr_controller/enable (std_srvs/SetBool) arms and disarms"),
    _non_negative(
        "time_jump_restart",
        1.0,
        "a state stamp this far before or after the previous one restarts the controller (t = 0, estimates "
        "re-initialised); smaller steps back are skipped (3 in a row restart); 0 = never restart on a jump",
        "s",
    ),
)
CONTROLLER_NODE_SPECS += (
    ParamSpec(
        "state_queue_depth",
        10,
        "keep-last depth of the joint_states subscription (reliable); 1 answers only the newest state "
        "when the controller falls behind a realtime rig",
        "1",
        low=1,
        read_only=True,
    ),
)
CONTROLLER_SPECS = CONTROLLER_SPECS + CONTROLLER_NODE_SPECS
_CONTROLLER_NODE_NAMES = frozenset(spec.name for spec in CONTROLLER_NODE_SPECS)

# Parameters only the sim node uses (rig_config ignores them, like mode).
SIM_NODE_SPECS: tuple[ParamSpec, ...] = (
    _positive("lockstep_timeout", 10.0, "lockstep: stop with an error after this long without a matching command", "s"),
    _positive(
        "resend_interval",
        0.1,
        "lockstep: republish the pending state when its command has not come within this time",
        "s",
    ),
)
SIM_NODE_SPECS += (
    ParamSpec(
        "start_subscribers",
        1,
        "lockstep: wait for this many joint_states subscribers (controller, recorder, ...) before the first state",
        "1",
        low=1,
    ),
)
SIM_SPECS = SIM_SPECS + SIM_NODE_SPECS

# ROS parameter name -> ControllerConfig field, where they differ.
_CONTROLLER_FIELD = {"lambda": "lambda_"}
_PLANT_NAMES = tuple(spec.name for spec in PLANT_SPECS)


def defaults(specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    return {spec.name: spec.default for spec in specs}


def checked(specs: tuple[ParamSpec, ...], values: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults overlaid with ``values``, each checked; unknown names refused."""
    by_name = {spec.name: spec for spec in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise InvalidArgumentError(f"unknown parameters: {', '.join(unknown)}")
    merged = defaults(specs)
    for name, value in values.items():
        merged[name] = by_name[name].check(value)
    return merged


def _plant(values: Mapping[str, Any]) -> PlantParameters:
    return PlantParameters(**{name: values[name] for name in _PLANT_NAMES})


def controller_config(values: Mapping[str, Any]) -> ControllerConfig:
    """ControllerConfig from ROS-style controller parameters (missing ones take defaults)."""
    merged = checked(CONTROLLER_SPECS, values)
    fields = {
        _CONTROLLER_FIELD.get(k, k): v
        for k, v in merged.items()
        if k not in _PLANT_NAMES and k not in _CONTROLLER_NODE_NAMES
    }
    try:
        return ControllerConfig(nominal=_plant(merged), **fields)
    except FjrError:
        raise
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(str(exc)) from exc


def rig_config(values: Mapping[str, Any]) -> RigConfig:
    """RigConfig from ROS-style sim parameters (node-only ones such as mode are ignored here)."""
    merged = checked(SIM_SPECS, values)
    return RigConfig(
        period=merged["period"],
        initial_state=tuple(merged["initial_state"]),
        plant=_plant(merged),
        effort_limit=merged["effort_limit"],
        max_step=merged["max_step"],
        noise_std=merged["noise_std"],
        encoder_counts=merged["encoder_counts"],
        delay_periods=merged["delay_periods"],
        seed=merged["seed"],
        velocity_source=merged["velocity_source"],
        velocity_filter_time=merged["velocity_filter_time"],
        load_step_time=merged["load_step_time"],
        load_step_factor=merged["load_step_factor"],
        load_periodic_amplitude=merged["load_periodic_amplitude"],
        load_periodic_frequency=merged["load_periodic_frequency"],
    )


# fjr_recorder: read-only (a bag's folder, storage and topics are fixed when it is created).
from fjr_control.wire import RUN_TOPICS as RECORDER_TOPICS  # noqa: E402 - the run's topics, defined on the wire

RECORDER_SPECS = (
    ParamSpec(
        "output",
        "",
        "bag folder to create (an existing path is refused); empty = fjr_run_<date>-<time> in the working directory",
        read_only=True,
    ),
    ParamSpec("storage", "sqlite3", "rosbag2 storage plugin", choices=("sqlite3", "mcap"), read_only=True),
    ParamSpec("topics", list(RECORDER_TOPICS), "topics to record (names as the node resolves them)", read_only=True),
    ParamSpec(
        "split_period",
        2.0,
        "steady-clock time after which the open bag file is closed into the bag; bounds the loss on SIGKILL",
        "s",
        low=0.0,
        low_open=True,
        read_only=True,
    ),
)
