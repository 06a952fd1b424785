r"""What a rig's sensors report of its true state: one implementation for one rig and for N.

The simulated rig (fjr_plant_sim/rig.py, N = 1) and the batched rigs
(fjr_control/batch/rig.py) both sense through :class:`Sensors` and delay
through :class:`DelayLine`; states are component-first, (4, N). Per rig
(one entry each): the noise, the encoder, the angle noise, the velocity
filter and the seed; shared: the velocity source and the period.

For one sensing of the true x, with :math:`q = 2\pi / n` the encoder's step
(n counts per turn), :math:`\nu \sim N(0, 1)`:

.. math::

    y = x + \sigma \nu_{1..4}, \qquad
    y_{1,3} \leftarrow q \,\mathrm{round}\big((y_{1,3} + q\, c\, \nu_{5,6}) / q\big)

(:math:`\sigma` ``noise_std``, c ``angle_noise_counts``; no quantisation for
n = 0). Differenced velocities are the backward difference of the sensed
angles over the interval dt (zero at the first sensing: the rig starts at
rest), optionally low-passed:

.. math::

    v_k = v_{k-1} + \frac{dt}{\tau + dt} (\Delta y / dt - v_{k-1}).

Each rig's normals come from its own ``default_rng(seed)``, drawn a block of
sensings at a time in a fixed order within a sensing (4 for ``noise_std``,
then 2 for the angles): the same numbers as one draw a sensing.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
NOISE_BLOCK = 256  # sensings of noise drawn per rig at a time


def encoder_step(counts: Array) -> tuple[Array, NDArray[np.bool_]]:
    """(q = 2 pi / counts rad, quantised) per rig; q is 1 where counts is 0 (exact, not quantised)."""
    quantised = counts > 0
    return np.where(quantised, 2.0 * math.pi / np.where(quantised, counts, 1.0), 1.0), quantised


def filter_gain(dt: float, filter_time: Array) -> Array:
    """The low-pass's gain dt / (tau + dt) over an interval dt (s) for a time constant tau (s)."""
    gain: Array = dt / (filter_time + dt)
    return gain


class Sensors:
    """The sensors of N rigs: ``sense`` a true state (4, N) into what they report.

    Every argument has one entry per rig but ``period`` (s) and ``difference`` (velocities
    from the angles), which the rigs share. ``encoder_counts`` 0: exact angles;
    ``velocity_filter_time`` 0: no low-pass.
    """

    def __init__(
        self,
        *,
        period: float,
        difference: bool,
        noise_std: Sequence[float],
        encoder_counts: Sequence[int],
        angle_noise_counts: Sequence[float],
        velocity_filter_time: Sequence[float],
        seeds: Sequence[int],
    ) -> None:
        self.n = len(seeds)
        self.period = period
        self.difference = difference
        self.noise_std = np.array(noise_std, dtype=np.float64)
        self.q, self.quantised = encoder_step(np.array(encoder_counts, dtype=np.float64))
        self.all_quantised = bool(self.quantised.all())
        self.angle_noise = np.array(angle_noise_counts, dtype=np.float64)
        self.filter_time = np.array(velocity_filter_time, dtype=np.float64)
        self.filtered = self.filter_time > 0.0
        self.all_filtered = bool(self.filtered.all())
        # The gain over the period, as tau = 0 has it (1: no filter).
        self.period_gain = np.where(self.filtered, filter_gain(period, self.filter_time), 1.0)
        # Draws per sensing of each rig's generator: 4 normals, then 2 for the angles.
        self._draws = [
            (4 if s > 0.0 else 0) + (2 if a > 0.0 else 0) for s, a in zip(noise_std, angle_noise_counts, strict=True)
        ]
        self._noisy = [i for i, d in enumerate(self._draws) if d]
        self._seeds = list(seeds)
        self.reset()

    def reset(self) -> None:
        self._rngs = {i: np.random.default_rng(self._seeds[i]) for i in self._noisy}
        self._block: Array | None = None
        self._block_start = 0
        self._sample = 0
        self._last_angles: Array | None = None
        self._velocity = np.zeros((2, self.n))

    def _noise(self) -> tuple[Array, Array]:
        """(white (4, N), angle (2, N)) standard normals of every rig for this sensing (zeros without noise)."""
        offset = self._sample - self._block_start
        if self._block is None or offset >= NOISE_BLOCK:
            self._block_start, offset = self._sample, 0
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

    def sense(self, x: Array, *, interval: float | None) -> Array:
        """What the sensors report of the true x (4, N).

        ``interval``: the true interval since the last sensing (s; None: the period).
        """
        y = x.copy()
        if self._noisy:
            white, angle = self._noise()
            # normal(0, std) is 0 + std * standard_normal: one rig's numbers whether drawn one by one or in blocks.
            y += self.noise_std * white
            y[0] += self.q * self.angle_noise * angle[0]
            y[2] += self.q * self.angle_noise * angle[1]
        for k in (0, 2):
            if self.all_quantised:
                y[k] = self.q * np.round(y[k] / self.q)
            elif self.quantised.any():
                y[k] = np.where(self.quantised, self.q * np.round(y[k] / self.q), y[k])
        if self.difference:
            y[1], y[3] = self._differenced(np.stack((y[0], y[2])), interval)
        self._sample += 1
        return y

    def _differenced(self, angles: Array, interval: float | None) -> Array:
        """The velocities (2, N) from the sensed angles: backward difference, low-passed where a filter is set."""
        dt = self.period if interval is None else interval
        raw = np.zeros((2, self.n)) if self._last_angles is None else (angles - self._last_angles) / dt
        first = self._last_angles is None
        self._last_angles = angles
        if first or not self.filtered.any():
            self._velocity = raw
            return raw
        gain = self.period_gain if interval is None else filter_gain(interval, self.filter_time)
        filtered = self._velocity + gain * (raw - self._velocity)
        self._velocity = filtered if self.all_filtered else np.where(self.filtered, filtered, raw)
        return self._velocity


class DelayLine:
    """A measurement delay of ``delay`` whole sensings: each ``push`` returns the sample ``delay`` before it.

    Before the first push the rig rested in its first sample's state: the line starts full of it,
    stamped ``delay`` periods and less before the first time (< 0 from t = 0).
    """

    def __init__(self, delay: int, *, period: float, period_ns: int) -> None:
        self.delay, self.period, self.period_ns = delay, period, period_ns
        self._line: deque[tuple[float, int, Array]] = deque()

    def push(self, sample: Array, time: float, time_ns: int) -> tuple[float, int, Array]:
        """Add the sample sensed at ``time`` (s, and in ns); return (time, time_ns, sample) of the one delayed."""
        if not self._line:
            for j in range(self.delay, 0, -1):
                self._line.append((-j * self.period, -j * self.period_ns, sample.copy()))
        self._line.append((time, time_ns, sample))
        while len(self._line) > self.delay + 1:
            self._line.popleft()
        return self._line[0]

    @property
    def oldest(self) -> tuple[float, int, Array]:
        """The last ``push``'s answer."""
        return self._line[0]
