"""N simulated rigs advancing together: fjr_plant_sim/rig.py on a batch axis.

Each member is one ``RigConfig``; what one batch shares is what fixes the
shape of its loop: the period, the plant's sub-step count (``plant_substeps``), the measurement delay,
the velocity source and the initial state. Per member: the true plant, the
motor's limit, friction (viscous and Coulomb), loads, noise, quantisation, velocity filter, seed.

Arrays are component-first, x of shape (4, N), as ``coordinates_of`` takes
them. The arithmetic is the one of ``SimulatedRig`` / ``PlantIntegrator``
operation for operation (the plant's is one function, ``lawson_substeps``,
called on arrays), so a member matches its own rig to round-off
(test/unit/test_batch_loop.py). Each member's noise comes from its own
``default_rng(seed)`` drawn in the same order as the single rig's, a block
of steps at a time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import coulomb_max_step, lawson_coefficients, lawson_substeps, substep_count
from fjr_plant_sim.rig import RigConfig

Array = NDArray[np.float64]
SHARED = ("period", "max_step", "delay_periods", "velocity_source", "initial_state")
NOISE_BLOCK = 256  # steps of noise drawn per member at a time


def plant_substeps(config: RigConfig) -> int:
    """The sub-steps a period of this rig's plant integrator (``PlantIntegrator``'s own count)."""
    limit = coulomb_max_step(config.plant, link_coulomb=config.link_coulomb, motor_coulomb=config.motor_coulomb)
    return substep_count(config.period, min(config.max_step, limit))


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
        self.difference = first.velocity_source == "difference"
        # Each member's sub-step count as its own rig's integrator takes it (Coulomb friction may shorten it).
        substeps = {plant_substeps(c) for c in configs}
        if len(substeps) != 1:
            raise InvalidArgumentError(f"one batch shares its plant's sub-step count, got {sorted(substeps)}")
        self.substeps = substeps.pop()
        self._h = self.period / self.substeps

        def col(values: list[float]) -> Array:
            return np.array(values, dtype=np.float64)

        plants = [c.plant for c in configs]
        self.mass = col([p.mass for p in plants])
        self.gravity = col([p.gravity for p in plants])
        self.com_length = col([p.com_length for p in plants])
        self.link_inertia = col([p.link_inertia for p in plants])
        self.effort_limit = col([c.effort_limit for c in configs])
        # Each member's constants of the plant's step, as its own PlantIntegrator computes them.
        self.coefficients = list(
            lawson_coefficients(
                plants,
                self._h,
                link_friction=[c.link_friction for c in configs],
                motor_friction=[c.motor_friction for c in configs],
            )
        )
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
        self.noise_std = col([c.noise_std for c in configs])
        counts = col([float(c.encoder_counts) for c in configs])
        self.quantised = counts > 0
        self.q = np.where(self.quantised, 2.0 * math.pi / np.where(self.quantised, counts, 1.0), 1.0)
        self.angle_noise = col([c.angle_noise_counts for c in configs])
        self.filter_gain = col(
            [c.period / (c.velocity_filter_time + c.period) if c.velocity_filter_time > 0.0 else 1.0 for c in configs]
        )
        self._filtered = np.array([c.velocity_filter_time > 0.0 for c in configs])
        # Draws per step of each member's generator: 4 normals, then 2 for the angles.
        self._draws = [(4 if c.noise_std > 0.0 else 0) + (2 if c.angle_noise_counts > 0.0 else 0) for c in configs]
        self._noisy = [i for i, d in enumerate(self._draws) if d]
        self._rngs = {i: np.random.default_rng(configs[i].seed) for i in self._noisy}
        self.reset()

    def reset(self) -> None:
        self.x = np.repeat(np.array(self.configs[0].initial_state, dtype=np.float64)[:, None], self.n, axis=1)
        self.step_index = 0
        self.applied = np.zeros(self.n)
        self._pending: list[Array] = []
        self._last_angles: Array | None = None
        self._velocity = np.zeros((2, self.n))
        self._block: Array | None = None
        self._noise_start = 0
        self._set_load(0.0)

    @property
    def time(self) -> float:
        return self.step_index * self.period

    @property
    def measurement_time(self) -> float:
        """Rig time of the sample ``measure`` returns: ``delay`` periods before ``time``."""
        return (self.step_index - self.delay) * self.period

    def _set_load(self, t: float) -> None:
        factor = np.where((self.step_factor != 1.0) & (t >= self.step_time), self.step_factor, 1.0)
        factor = factor * (1.0 + self.periodic_amplitude * np.sin(self.periodic_frequency * t))
        mass = self.mass * factor
        self.gravity_term = mass * self.gravity * self.com_length / self.link_inertia

    def _noise_row(self, sample: int) -> tuple[Array, Array]:
        """(white (4, N), angle (2, N)) standard normals of every member for its ``sample``-th sensing.

        Each noisy member's generator is drawn NOISE_BLOCK sensings at a time, in the single
        rig's order within a sensing (4 for ``noise_std``, then 2 for the angles); members
        without noise get zeros.
        """
        offset = sample - self._noise_start
        if self._block is None or offset >= NOISE_BLOCK:
            self._noise_start, offset = sample, 0
            block = np.zeros((NOISE_BLOCK, 6, self.n))
            for i in self._noisy:
                draws = self._rngs[i].standard_normal(self._draws[i] * NOISE_BLOCK).reshape(NOISE_BLOCK, -1)
                if self.noise_std[i] > 0.0:
                    block[:, :4, i] = draws[:, :4]
                if self.angle_noise[i] > 0.0:
                    block[:, 4:, i] = draws[:, -2:]
            self._block = block
        row = self._block[offset]
        return row[:4], row[4:]

    def _sense(self, sample: int) -> Array:
        y = self.x.copy()
        if self._noisy:
            white, angle = self._noise_row(sample)
            # normal(0, std) is 0 + std * standard_normal: the single rig's numbers.
            y += self.noise_std * white
            y[0] += self.q * self.angle_noise * angle[0]
            y[2] += self.q * self.angle_noise * angle[1]
        for k in (0, 2):
            y[k] = np.where(self.quantised, self.q * np.round(y[k] / self.q), y[k])
        if self.difference:
            angles = np.stack((y[0], y[2]))
            if self._last_angles is None:
                raw = np.zeros((2, self.n))
            else:
                raw = (angles - self._last_angles) / self.period
            self._last_angles = angles
            if self.step_index > 0:
                filtered = self._velocity + self.filter_gain * (raw - self._velocity)
                self._velocity = np.where(self._filtered, filtered, raw)
            else:
                self._velocity = raw
            y[1], y[3] = self._velocity
        return y

    def measure(self) -> Array:
        """What the sensors report now (4, N): the state ``delay`` periods ago, noisy, quantised."""
        if not self._pending:
            rest = self._sense(0)
            self._pending = [rest.copy() for _ in range(self.delay)] + [rest]
        else:
            self._pending.append(self._sense(self.step_index))
        while len(self._pending) > self.delay + 1:
            self._pending.pop(0)
        return self._pending[0].copy()

    def advance(self, u: Array) -> Array:
        """Apply u (N,) clipped to each motor's limit for one period; return the applied torques.

        ``PlantIntegrator.advance`` on every member at once: the same ``lawson_substeps`` on (N,) arrays.
        """
        applied = np.minimum(np.maximum(u, -self.effort_limit), self.effort_limit)
        x1, x2, x3, x4 = lawson_substeps(
            self.x[0],
            self.x[1],
            self.x[2],
            self.x[3],
            torque=applied,
            minus_a=-self.gravity_term,
            coefficients=self.coefficients,
            substeps=self.substeps,
            sin=np.sin,
            link_coulomb=self.coulomb[0],
            motor_coulomb=self.coulomb[1],
        )
        self.x = np.array([x1, x2, x3, x4])
        self.step_index += 1
        self.applied = applied
        self._set_load(self.time)
        return applied
