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

Friction (``link_friction`` b1, ``motor_friction`` b3, default 0): viscous
torques -b1 x2 on the link and -b3 x4 on the motor added to eq. (5), as a
real rig has. Coulomb friction (``link_coulomb`` c1, ``motor_coulomb`` c3, N m,
default 0): -c tanh(v / v_s) on each, smoothed over v_s = 0.02 rad/s
(core/plant.py ``coulomb_friction``, the law's and the identification's too).

Load (the link mass M of eq. (5), i.e. the gravity torque M g L; I is held):
M(t) = M * (``load_step_factor`` if t >= ``load_step_time``)
       * (1 + ``load_periodic_amplitude`` sin(``load_periodic_frequency`` t)),
held constant over each period. ``true_f_m`` follows it.

Clock and wire (``stamp_jitter``, ``state_loss``, default 0; drawn from their
own generator seeded by ``seed``, so the noise is the same with or without
them): each sampling interval is period + N(0, stamp_jitter), clipped to [0.5,
1.5] periods and rounded to the ns; the plant is integrated over it, ``time``
is the sum of the intervals and the state is stamped with it. After each
period the rig draws whether the new state is lost (``state_lost``): the
caller does not publish it, the controller does not answer it, and the rig
holds the last command over the next interval. Draw order per period: the
interval, then the loss. Differenced velocities divide by the true interval.

``measurement_time`` is the rig time at which the last ``measure()`` was
sampled: ``delay_periods`` periods before ``time``. A rig stamps its states
with it (as a JointState header would), so a controller that keys its
reference on the stamps tracks the right instant; before t = 0 the rig is at
rest in its initial state, so the first delayed samples are stamped < 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fjr_control.core.coordinates import drift_term
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.load import mass_factor
from fjr_control.core.plant import DEFAULT_MAX_STEP, PlantIntegrator, PlantParameters, Vector
from fjr_control.core.safety import DIVERGENCE_LIMIT, state_diverged
from fjr_control.core.sensing import DelayLine, Sensors
from fjr_control.core.spec import POSITIVE, check_fields, needs, param
from fjr_control.core.validation import finite_scalar

VELOCITY_SOURCES = ("true", "difference")


MIN_PERIOD = 1.0e-6  # s: 1 MHz, far above any rig driver; a period in ns must be >= 1


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """The rig a simulation stands in for; ROS names as the fields' (``plant``: PlantParameters' own)."""

    period: float = param(1.0e-4, "state publishing period = control period", "s", low=MIN_PERIOD, high=1.0)
    initial_state: tuple[float, float, float, float] = param(
        (0.0, 0.0, 0.0, 0.0), "x1..x4 at t = 0", "rad, rad/s, rad, rad/s"
    )
    plant: PlantParameters = field(default_factory=PlantParameters)
    effort_limit: float = param(1.0e6, "the torque the motor can give", "N m", positive=True)
    max_step: float = param(
        DEFAULT_MAX_STEP,
        "largest sub-step of the plant's integrating-factor RK4 (at most 100,000 sub-steps a period)",
        "s",
        low=MIN_PERIOD / 100.0,
        high=1.0,
    )
    noise_std: float = param(
        0.0, "standard deviation of Gaussian measurement noise on every state", "rad, rad/s", low=0.0
    )
    encoder_counts: int = param(0, "encoder counts per turn on both angles; 0 = exact", "1", low=0)
    delay_periods: int = param(0, "measurement delay in whole periods", "1", low=0)
    seed: int = param(0, "seed of the measurement noise", "1", low=0)
    velocity_source: str = param(
        "true",
        "reported velocities: the plant's (true) or the backward difference of the sensed angles over one period",
        choices=VELOCITY_SOURCES,
    )
    velocity_filter_time: float = param(
        0.0, "time constant of a first-order low-pass on differenced velocities; 0 = none", "s", low=0.0
    )
    angle_noise_counts: float = param(
        0.0,
        "standard deviation of Gaussian noise added to both angles before quantisation (it is in counts)",
        "counts",
        low=0.0,
        rules=(needs("encoder_counts", POSITIVE),),
    )
    load_step_time: float = param(0.0, "time at which the link mass steps", "s", low=0.0)
    load_step_factor: float = param(1.0, "link mass multiplier from load_step_time on; 1 = none", "1", positive=True)
    load_periodic_amplitude: float = param(
        0.0, "link mass varies as M (1 + a sin(w t)); this is a", "1", low=0.0, high=0.95
    )
    load_periodic_frequency: float = param(0.0, "w of the periodic link-mass variation", "rad/s")
    link_friction: float = param(0.0, "viscous friction b1 on the link (torque -b1 x2); 0 = none", "N m s/rad", low=0.0)
    motor_friction: float = param(
        0.0, "viscous friction b3 on the motor (torque -b3 x4); 0 = none", "N m s/rad", low=0.0
    )
    stamp_jitter: float = param(
        0.0,
        "std of each sampling interval about the period (interval = period + N(0, stamp_jitter), clipped to "
        "[0.5, 1.5] periods, seeded by seed); the physics runs over it and the state is stamped with its true "
        "sampling time; 0 = none",
        "s",
        low=0.0,
        high=1.0,
    )
    state_loss: float = param(
        0.0,
        "probability that a state is lost on the wire, seeded by seed (the rig holds its last command; the "
        "first and last state of a run are never lost); 0 = none",
        "1",
        low=0.0,
        high=0.99,
    )
    link_coulomb: float = param(
        0.0, "Coulomb friction c1 on the link (torque -c1 tanh(x2 / 0.02 rad/s)); 0 = none", "N m", low=0.0
    )
    motor_coulomb: float = param(
        0.0, "Coulomb friction c3 on the motor (torque -c3 tanh(x4 / 0.02 rad/s)); 0 = none", "N m", low=0.0
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.plant, PlantParameters):
            raise InvalidArgumentError("plant must be a PlantParameters")

    def mass_factor(self, t: float) -> float:
        """M(t) / M of the time-varying load at rig time t (s): core/load.py's ``mass_factor``."""
        return mass_factor(
            t,
            step_time=self.load_step_time,
            step_factor=self.load_step_factor,
            periodic_amplitude=self.load_periodic_amplitude,
            periodic_frequency=self.load_periodic_frequency,
        )


def rig_sensors(configs: Sequence[RigConfig]) -> Sensors:
    """The sensors of these rigs (core/sensing.py); they share the period and the velocity source."""
    first = configs[0]
    return Sensors(
        period=first.period,
        difference=first.velocity_source == "difference",
        noise_std=[c.noise_std for c in configs],
        encoder_counts=[c.encoder_counts for c in configs],
        angle_noise_counts=[c.angle_noise_counts for c in configs],
        velocity_filter_time=[c.velocity_filter_time for c in configs],
        seeds=[c.seed for c in configs],
    )


TIMING_STREAM = 1  # the clock and wire's generator: default_rng([seed, TIMING_STREAM]), apart from the noise's


class RigClock:
    """A rig's clock and wire: the next sampling interval and whether the next state is lost.

    ``tick()`` is called once a period, before the plant is advanced: it returns the interval
    (s, None without jitter: the period) and sets ``lost`` for the state at its end. One
    generator, seeded by ``seed`` apart from the noise's, drawn in a fixed order per period
    (a normal for the interval if ``stamp_jitter`` > 0, then a uniform if ``state_loss`` > 0):
    the single rig, the lockstep node and the batched rigs draw the same numbers.
    """

    def __init__(self, config: RigConfig) -> None:
        self.jitter = config.stamp_jitter
        self.loss = config.state_loss
        self.jittered = self.jitter > 0.0
        self.period_ns = round(config.period * 1e9)
        self._low_ns = max(1, round(0.5 * config.period * 1e9))
        self._high_ns = round(1.5 * config.period * 1e9)
        self._rng = np.random.default_rng([config.seed, TIMING_STREAM])
        self.time_ns = 0  # the sum of the intervals, ns (jittered only)
        self.interval: float | None = None  # s, the last interval (None without jitter)
        self.lost = False

    def tick(self) -> float | None:
        if self.jittered:
            drawn = self.period_ns + self.jitter * 1e9 * float(self._rng.standard_normal())
            interval_ns = min(self._high_ns, max(self._low_ns, round(drawn)))
            self.time_ns += interval_ns
            self.interval = interval_ns * 1e-9
        if self.loss > 0.0:
            self.lost = float(self._rng.random()) < self.loss
        return self.interval


class SimulatedRig:
    """Holds the true state; ``measure()`` gives what the sensors report."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.integrator = PlantIntegrator(
            config.plant,
            period=config.period,
            max_step=config.max_step,
            link_friction=config.link_friction,
            motor_friction=config.motor_friction,
            link_coulomb=config.link_coulomb,
            motor_coulomb=config.motor_coulomb,
        )
        self.sensors = rig_sensors([config])  # one rig of core/sensing.py's Sensors
        self.period_ns = round(config.period * 1e9)
        self.reset()

    def reset(self) -> None:
        self.x = np.array(self.config.initial_state, dtype=np.float64)
        self.step_index = 0
        self.clock = RigClock(self.config)
        self.applied_effort = 0.0
        self.sensors.reset()
        self._delayed = DelayLine(self.config.delay_periods, period=self.config.period, period_ns=self.period_ns)
        self.measurement_time = 0.0
        self.measurement_time_ns = 0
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
        """Simulated time of the current state, s (k * period, no round-off; jittered: the sum of the intervals)."""
        if self.clock.jittered:
            return self.clock.time_ns * 1e-9
        return self.step_index * self.config.period

    @property
    def time_ns(self) -> int:
        """``time`` in whole ns (k * the period in ns without jitter)."""
        return self.clock.time_ns if self.clock.jittered else self.step_index * self.period_ns

    @property
    def state_lost(self) -> bool:
        """Whether the current state is lost on the wire (``state_loss``): not published, not answered."""
        return self.clock.lost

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
        interval = self.clock.tick()
        self.x = self.integrator.advance(self.x, applied, interval=interval)
        self.step_index += 1
        self.applied_effort = applied
        self._set_load(self.time)
        return applied

    def advance_checked(self, u: float) -> str | None:
        r""":meth:`advance`, then None, or why the true state diverged and the run must stop.

        The one divergence rule of a simulated rig (``state_diverged``, core/safety.py): the state
        left the finite numbers, or :math:`\max_i |x_i|` passed ``DIVERGENCE_LIMIT``.
        """
        try:
            self.advance(u)
        except FloatingPointError as exc:
            return str(exc)
        if state_diverged(self.x):
            return f"|x| > {DIVERGENCE_LIMIT:g}"
        return None

    def measure(self) -> Vector:
        """What the sensors report now: the state ``delay_periods`` periods ago, noisy, quantised.

        Repeated calls within one period return the same sample (the
        velocity difference and the delay line advance once per period).
        """
        if self._sensed_index != self.step_index:
            self._sensed_index = self.step_index
            sensed = self.sensors.sense(self.x[:, None], interval=self.clock.interval)
            self._delayed.push(sensed[:, 0], self.time, self.time_ns)
        stamp, stamp_ns, value = self._delayed.oldest
        self.measurement_time, self.measurement_time_ns = stamp, stamp_ns
        return value.copy()
