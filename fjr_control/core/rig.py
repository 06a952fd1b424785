"""The simulated rig: the true plant plus what a real rig's sensors and motor do.

Shared by the offline runner and the ``fjr_plant_sim`` node so that both
simulate the same thing. The motor clips the torque to its own
``effort_limit``; measurements may carry seeded Gaussian noise, encoder
quantisation, and a delay of whole periods.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from fjr_control.core.coordinates import drift_term
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import PlantIntegrator, PlantParameters, Vector
from fjr_control.core.validation import finite_scalar, finite_vector, non_negative, positive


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
        self._pending: collections.deque[Vector] = collections.deque()

    @property
    def time(self) -> float:
        """Simulated time of the current state, s (k * period, no accumulated round-off)."""
        return self.step_index * self.config.period

    def true_f_m(self) -> tuple[float, float]:
        """True f(x) and m of eq. (8) at the current state."""
        params = self.config.plant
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
        return applied

    def _sense(self, x: Vector) -> Vector:
        c = self.config
        y = x.copy()
        if c.noise_std > 0.0:
            y += self._rng.normal(0.0, c.noise_std, size=4)
        if c.encoder_counts > 0:
            q = 2.0 * math.pi / c.encoder_counts
            y[0] = q * np.round(y[0] / q)
            y[2] = q * np.round(y[2] / q)
        return y

    def measure(self) -> Vector:
        """What the sensors report now: the state ``delay_periods`` periods ago, noisy, quantised."""
        self._pending.append(self._sense(self.x))
        while len(self._pending) > self.config.delay_periods + 1:
            self._pending.popleft()
        return self._pending[0].copy()
