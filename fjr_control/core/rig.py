"""The simulated rig: the true plant plus what a real rig's sensors and motor do.

Shared by the offline runner and the ``fjr_plant_sim`` node so that both
simulate the same thing. The motor clips the torque to its own
``effort_limit``; measurements may carry seeded Gaussian noise, encoder
quantisation, and a delay of whole periods.

Angle noise (``angle_noise_counts``, the std in encoder counts, seeded by
``seed``): Gaussian noise added to both angles before quantisation, as
jitter, electrical noise or a lower-grade sensor would; a rig that
differences its angles then reports velocities with sqrt(2) times that noise
over the period (1.5 rad/s for one count of 4096 at 1 kHz).

Velocities (``velocity_source``): ``true`` reports the plant's x2, x4 (plus
noise); ``difference`` reports what a rig without tachometers computes, the
backward difference of the two sensed (noisy, quantised) angles over one
period, optionally through a first-order low-pass of time constant
``velocity_filter_time`` (discrete: v += T/(tau + T) (v_diff - v)). With 4096
counts per turn a difference at 1 ms is quantised to 1.53 rad/s.

Load (the link mass M of eq. (5), i.e. the gravity torque M g L; I is held):
M(t) = M * (``load_step_factor`` if t >= ``load_step_time``)
       * (1 + ``load_periodic_amplitude`` sin(``load_periodic_frequency`` t)),
held constant over each period. ``true_f_m`` follows it.

``measurement_time`` is the rig time at which the last ``measure()`` was
sampled: ``delay_periods`` periods before ``time``. A rig stamps its states
with it (as a JointState header would), so a controller that keys its
reference on the stamps tracks the right instant; before t = 0 the rig is at
rest in its initial state, so the first delayed samples are stamped < 0.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from fjr_control.core.coordinates import drift_term
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import PlantIntegrator, PlantParameters, Vector
from fjr_control.core.validation import choice, finite_scalar, finite_vector, non_negative, positive

VELOCITY_SOURCES = ("true", "difference")


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """The rig a simulation stands in for."""

    period: float = 1.0e-4  # s, control period
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    plant: PlantParameters = field(default_factory=PlantParameters)
    effort_limit: float = 1.0e6  # N m
    max_step: float = 2.5e-5  # s, largest RK4 sub-step
    noise_std: float = 0.0  # rad (and rad/s), Gaussian, on every measured state
    encoder_counts: int = 0  # counts per turn on both angles, 0 = exact
    delay_periods: int = 0  # whole periods between measurement and publication
    seed: int = 0
    velocity_source: str = "true"  # "true" or "difference" of the sensed angles
    velocity_filter_time: float = 0.0  # s, low-pass time constant of the differenced velocities, 0 = none
    angle_noise_counts: float = 0.0  # counts (std), Gaussian, on both angles before quantisation
    load_step_time: float = 0.0  # s, when the mass steps (used when load_step_factor != 1)
    load_step_factor: float = 1.0  # M multiplier from load_step_time on
    load_periodic_amplitude: float = 0.0  # fraction of M, in [0, 1)
    load_periodic_frequency: float = 0.0  # rad/s

    def __post_init__(self) -> None:
        positive("period", self.period)
        finite_vector("initial_state", self.initial_state, 4)
        positive("effort_limit", self.effort_limit)
        positive("max_step", self.max_step)
        non_negative("noise_std", self.noise_std)
        for name in ("encoder_counts", "delay_periods", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise InvalidArgumentError(f"{name} must be an integer >= 0, got {value!r}")
        choice("velocity_source", self.velocity_source, VELOCITY_SOURCES)
        non_negative("velocity_filter_time", self.velocity_filter_time)
        non_negative("angle_noise_counts", self.angle_noise_counts)
        if self.angle_noise_counts > 0.0 and self.encoder_counts == 0:
            raise InvalidArgumentError("angle_noise_counts > 0 needs encoder_counts > 0 (it is in counts)")
        non_negative("load_step_time", self.load_step_time)
        positive("load_step_factor", self.load_step_factor)
        amplitude = non_negative("load_periodic_amplitude", self.load_periodic_amplitude)
        if amplitude >= 1.0:
            raise InvalidArgumentError(f"load_periodic_amplitude must be < 1 (M stays > 0), got {amplitude}")
        finite_scalar("load_periodic_frequency", self.load_periodic_frequency)

    def mass_factor(self, t: float) -> float:
        """M(t) / M of the time-varying load at rig time t (s)."""
        factor = 1.0
        if self.load_step_factor != 1.0 and t >= self.load_step_time:
            factor *= self.load_step_factor
        if self.load_periodic_amplitude > 0.0:
            factor *= 1.0 + self.load_periodic_amplitude * math.sin(self.load_periodic_frequency * t)
        return factor


class SimulatedRig:
    """Holds the true state; ``measure()`` gives what the sensors report."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.integrator = PlantIntegrator(config.plant, period=config.period, max_step=config.max_step)
        self._rng = np.random.default_rng(config.seed)
        self.reset()

    def reset(self) -> None:
        self.x = np.array(self.config.initial_state, dtype=np.float64)
        self.step_index = 0
        self.applied_effort = 0.0
        self._pending: collections.deque[tuple[float, Vector]] = collections.deque()
        self._last_angles: tuple[float, float] | None = None
        self._velocity = np.zeros(2)
        self.measurement_time = 0.0
        self._sensed_index = -1
        self._set_load(0.0)

    def _set_load(self, t: float) -> None:
        factor = self.config.mass_factor(t)
        if factor != 1.0:
            self.plant = self.config.plant.scaled(mass=factor)
        else:
            self.plant = self.config.plant
        self.integrator.params = self.plant

    @property
    def time(self) -> float:
        """Simulated time of the current state, s (k * period, no accumulated round-off)."""
        return self.step_index * self.config.period

    def true_f_m(self) -> tuple[float, float]:
        """True f(x) and m of eq. (8) at the current state and load."""
        params = self.plant
        return drift_term(self.x, params), params.input_gain

    def clip(self, u: float) -> float:
        limit = self.config.effort_limit
        return max(-limit, min(limit, finite_scalar("u", u)))

    def advance(self, u: float) -> float:
        """Apply u (clipped to the motor's limit) for one period; return the applied torque."""
        applied = self.clip(u)
        self.x = self.integrator.advance(self.x, applied)
        self.step_index += 1
        self.applied_effort = applied
        self._set_load(self.time)
        return applied

    def _sense(self, x: Vector) -> Vector:
        c = self.config
        y = x.copy()
        if c.noise_std > 0.0:
            y += self._rng.normal(0.0, c.noise_std, size=4)
        if c.encoder_counts > 0:
            q = 2.0 * math.pi / c.encoder_counts
            if c.angle_noise_counts > 0.0:
                # Sensor noise (jitter, electrical noise) enters before the counter quantises.
                y[0] += q * c.angle_noise_counts * self._rng.standard_normal()
                y[2] += q * c.angle_noise_counts * self._rng.standard_normal()
            y[0] = q * np.round(y[0] / q)
            y[2] = q * np.round(y[2] / q)
        if c.velocity_source == "difference":
            angles = (float(y[0]), float(y[2]))
            if self._last_angles is None:
                raw = np.zeros(2)  # the rig starts at rest
            else:
                raw = np.array([angles[0] - self._last_angles[0], angles[1] - self._last_angles[1]]) / c.period
            self._last_angles = angles
            if c.velocity_filter_time > 0.0 and self.step_index > 0:
                self._velocity += (c.period / (c.velocity_filter_time + c.period)) * (raw - self._velocity)
            else:
                self._velocity = raw
            y[1], y[3] = self._velocity
        return y

    def measure(self) -> Vector:
        """What the sensors report now: the state ``delay_periods`` periods ago, noisy, quantised.

        Repeated calls within one period return the same sample (the
        velocity difference and the delay line advance once per period).
        """
        delay = self.config.delay_periods
        if self._sensed_index == self.step_index:
            return self._pending[0][1].copy()
        self._sensed_index = self.step_index
        if not self._pending:
            # Before t = 0 the rig rested in its initial state.
            rest = self._sense(self.x)
            for j in range(delay, 0, -1):
                self._pending.append((-j * self.config.period, rest.copy()))
            self._pending.append((self.time, rest))
        else:
            self._pending.append((self.time, self._sense(self.x)))
        while len(self._pending) > delay + 1:
            self._pending.popleft()
        stamp, value = self._pending[0]
        self.measurement_time = stamp
        return value.copy()
