"""N simulated rigs advancing together: fjr_plant_sim/rig.py on a batch axis.

Each member is one ``RigConfig``; what one batch shares is what fixes the
shape of its loop: the period, the plant's sub-step count (``plant_substeps``), the measurement delay,
the velocity source and the initial state. Per member: the true plant, the
motor's limit, friction (viscous and Coulomb), loads, noise, quantisation, velocity filter, seed.

Arrays are component-first, x of shape (4, N), as ``coordinates_of`` takes
them. The arithmetic is the one of ``SimulatedRig`` / ``PlantIntegrator``
operation for operation (the plant's is one function, ``lawson_substeps``,
called on arrays), so a member matches its own rig to round-off
(test/unit/test_batch_loop.py). The sensing, the delay line and the load
are the single rig's own: core/sensing.py's ``Sensors`` and ``DelayLine``
and core/load.py's ``mass_factor``, here with one entry per member.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.load import mass_factor
from fjr_control.core.plant import (
    IntervalLadder,
    PlantIntegrator,
    coulomb_max_step,
    gravity_torque,
    lawson_coefficients,
    lawson_substeps,
    linear_part,
    split_interval,
    substep_count,
    substep_ns,
)
from fjr_control.core.sensing import DelayLine
from fjr_plant_sim.rig import RigClock, RigConfig, rig_sensors

Array = NDArray[np.float64]
SHARED = ("period", "max_step", "delay_periods", "velocity_source", "initial_state")


def plant_max_step(config: RigConfig) -> float:
    """The largest sub-step of this rig's plant integrator (``PlantIntegrator.max_step``: Coulomb may shorten it)."""
    limit = coulomb_max_step(config.plant, link_coulomb=config.link_coulomb, motor_coulomb=config.motor_coulomb)
    return min(config.max_step, limit)


def timing_key(config: RigConfig) -> tuple[float, float, int | None]:
    """What fixes a rig's clock and wire (``RigClock``): one batch shares them, so its members share one time."""
    faulty = config.stamp_jitter > 0.0 or config.state_loss > 0.0
    return (config.stamp_jitter, config.state_loss, config.seed if faulty else None)


class BatchRig:
    """The true states of N rigs and what their sensors report; ``measure`` then ``advance`` each period."""

    def __init__(self, configs: Sequence[RigConfig]) -> None:
        if not configs:
            raise InvalidArgumentError("a batch needs at least one rig")
        first = configs[0]
        for name in SHARED:
            values = {getattr(c, name) for c in configs}
            if len(values) != 1:
                raise InvalidArgumentError(f"one batch shares its {name}, got {sorted(map(str, values))}")
        self.configs = list(configs)
        self.n = len(configs)
        self.period = first.period
        self.delay = first.delay_periods
        # Each member's sub-step as its own rig's integrator takes it (Coulomb friction may shorten it),
        # and its clock and wire: one batch shares them.
        for name, key in (
            ("plant's largest sub-step", plant_max_step),
            ("stamp_jitter, state_loss and seed", timing_key),
        ):
            keys = {key(c) for c in configs}
            if len(keys) != 1:
                raise InvalidArgumentError(f"one batch shares its {name}, got {sorted(map(str, keys))}")
        self.max_step = plant_max_step(first)
        self.substeps = substep_count(self.period, self.max_step)
        self._h = self.period / self.substeps
        self._h_ns = substep_ns(self.period, self.substeps)
        self._intervals: dict[int, list[Array]] = {}
        self._ladder: IntervalLadder | None = None

        def col(values: list[float]) -> Array:
            return np.array(values, dtype=np.float64)

        plants = [c.plant for c in configs]
        self.mass = col([p.mass for p in plants])
        self.gravity = col([p.gravity for p in plants])
        self.com_length = col([p.com_length for p in plants])
        self.link_inertia = col([p.link_inertia for p in plants])
        self.effort_limit = col([c.effort_limit for c in configs])
        # Each member's constants of the plant's step, as its own PlantIntegrator computes them.
        self._plants = plants
        self.coefficients = self._coefficients(self._h)
        # Coulomb friction per inertia, c1 / I and c3 / J (rad/s^2); None: no member has any.
        link_coulomb = col([c.link_coulomb for c in configs])
        motor_coulomb = col([c.motor_coulomb for c in configs])
        self.coulomb: tuple[Array, Array] | tuple[None, None] = (None, None)
        if np.any(link_coulomb > 0.0) or np.any(motor_coulomb > 0.0):
            self.coulomb = (link_coulomb / self.link_inertia, motor_coulomb / col([p.rotor_inertia for p in plants]))
        self.step_factor = col([c.load_step_factor for c in configs])
        self.step_time = col([c.load_step_time for c in configs])
        self.periodic_amplitude = col([c.load_periodic_amplitude for c in configs])
        self.periodic_frequency = col([c.load_periodic_frequency for c in configs])
        self.sensors = rig_sensors(configs)  # the single rig's sensors, one entry per member
        self.period_ns = round(self.period * 1e9)
        self.reset()

    def _coefficients(self, h: float) -> list[Array]:
        return list(
            lawson_coefficients(
                self._plants,
                h,
                link_friction=[c.link_friction for c in self.configs],
                motor_friction=[c.motor_friction for c in self.configs],
            )
        )

    def rest_coefficients(self, rest_ns: int) -> list[Array]:
        """Each member's constants of one sub-step of ``rest_ns`` ns, as its ``PlantIntegrator`` has them."""
        cached = self._intervals.get(rest_ns)
        if cached is None:
            if self._ladder is None:
                rotor = np.array([p.rotor_inertia for p in self._plants])
                a = linear_part(
                    np.array([p.link_stiffness for p in self._plants]),
                    np.array([p.motor_stiffness for p in self._plants]),
                    rotor,
                    np.array([c.link_friction for c in self.configs]) / self.link_inertia,
                    np.array([c.motor_friction for c in self.configs]) / rotor,
                )
                self._ladder = IntervalLadder(a, rotor_inertia=rotor, h0_ns=self._h_ns)
            if len(self._intervals) >= PlantIntegrator.INTERVAL_CACHE:
                self._intervals.clear()
            cached = self._intervals[rest_ns] = list(self._ladder.coefficients(rest_ns))
        return cached

    def reset(self) -> None:
        self.x = np.repeat(np.array(self.configs[0].initial_state, dtype=np.float64)[:, None], self.n, axis=1)
        self.step_index = 0
        self.clock = RigClock(self.configs[0])
        self.applied = np.zeros(self.n)
        self.sensors.reset()
        self._delayed = DelayLine(self.delay, period=self.period, period_ns=self.period_ns)
        self._set_load(0.0)

    @property
    def time(self) -> float:
        if self.clock.jittered:
            return self.clock.time_ns * 1e-9
        return self.step_index * self.period

    @property
    def time_ns(self) -> int:
        """``time`` in whole ns, as ``SimulatedRig.time_ns``."""
        return self.clock.time_ns if self.clock.jittered else self.step_index * self.period_ns

    @property
    def measurement_time(self) -> float:
        """Rig time of the sample ``measure`` returns: ``delay`` periods (jittered: samples) before ``time``."""
        return self._delayed.oldest[0]

    @property
    def state_lost(self) -> bool:
        """Whether the current state is lost on the wire (the batch's shared ``RigClock``)."""
        return self.clock.lost

    def _set_load(self, t: float) -> None:
        factor = mass_factor(
            t,
            step_time=self.step_time,
            step_factor=self.step_factor,
            periodic_amplitude=self.periodic_amplitude,
            periodic_frequency=self.periodic_frequency,
        )
        self.gravity_term = gravity_torque(self.mass * factor, self.gravity, self.com_length) / self.link_inertia

    def measure(self) -> Array:
        """What the sensors report now (4, N): the state ``delay`` periods ago, noisy, quantised."""
        sensed = self.sensors.sense(self.x, interval=self.clock.interval)
        return self._delayed.push(sensed, self.time, self.time_ns)[2].copy()

    def advance(self, u: Array) -> Array:
        """Apply u (N,) clipped to each motor's limit for one period; return the applied torques.

        ``PlantIntegrator.advance`` on every member at once: the same ``lawson_substeps`` on (N,) arrays.
        """
        applied = np.minimum(np.maximum(u, -self.effort_limit), self.effort_limit)
        interval = self.clock.tick()
        if interval is None:
            pieces = [(self.substeps, self.coefficients)]
        else:
            m, rest = split_interval(interval, self._h_ns)
            pieces = [(m, self.coefficients)] if m else []
            if rest:
                pieces.append((1, self.rest_coefficients(rest)))
        x1, x2, x3, x4 = self.x[0], self.x[1], self.x[2], self.x[3]
        for substeps, coefficients in pieces:
            x1, x2, x3, x4 = lawson_substeps(
                x1,
                x2,
                x3,
                x4,
                torque=applied,
                minus_a=-self.gravity_term,
                coefficients=coefficients,
                substeps=substeps,
                sin=np.sin,
                link_coulomb=self.coulomb[0],
                motor_coulomb=self.coulomb[1],
            )
        self.x = np.array([x1, x2, x3, x4])
        self.step_index += 1
        self.applied = applied
        self._set_load(self.time)
        return applied
