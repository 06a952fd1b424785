"""One implementation for one rig and N: each rule on N members is the same rule on each member alone.

The sensors, the load, the divergence test, the envelope and the estimate bounds are array-aware
functions of the core; the single rig and controller call them on one member, the batched loop on
N with each member's own settings. Mixed batches (quantised or exact, filtered or not, noisy or
clean, inside or outside their limits) must give every member what it gets alone.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import safety_limits
from fjr_control.core.errors import ImplausibleStateError
from fjr_control.core.load import mass_factor
from fjr_control.core.safety import (
    DIVERGENCE_LIMIT,
    all_within,
    estimate_measures,
    inside_envelope,
    stacked,
    state_diverged,
)
from fjr_control.core.sensing import DelayLine
from fjr_plant_sim.rig import RigConfig, rig_sensors

# Every sensing option on or off in some member; they share the period and the velocity source.
MEMBERS = [
    RigConfig(period=1e-3, velocity_source="difference"),
    RigConfig(period=1e-3, velocity_source="difference", encoder_counts=4096, angle_noise_counts=0.5, seed=3),
    RigConfig(period=1e-3, velocity_source="difference", encoder_counts=1024, velocity_filter_time=2e-3, seed=4),
    RigConfig(period=1e-3, velocity_source="difference", noise_std=1e-3, velocity_filter_time=5e-4, seed=5),
    RigConfig(period=1e-3, velocity_source="difference", noise_std=2e-4, encoder_counts=2048, seed=6),
]


def true_states(steps: int, n: int) -> np.ndarray:
    """Smooth, different true trajectories (steps, 4, n)."""
    t = np.arange(steps)[:, None] * 1e-3
    phase = np.arange(n)[None, :]
    angle = 0.3 * np.sin(2.0 * t + phase)
    motor = angle + 0.01 * np.cos(5.0 * t + phase)
    return np.stack([angle, 0.6 * np.cos(2.0 * t + phase), motor, np.gradient(motor, axis=0) / 1e-3], axis=1)


@pytest.mark.parametrize("jittered", [False, True], ids=["period", "jittered"])
def test_a_mixed_batch_of_sensors_gives_each_rig_its_own_readings(jittered):
    steps = 300  # past the first block of drawn noise
    states = true_states(steps, len(MEMBERS))
    batch = rig_sensors(MEMBERS)
    alone = [rig_sensors([m]) for m in MEMBERS]
    intervals = np.random.default_rng(2).uniform(0.6e-3, 1.4e-3, size=steps)
    readings = []
    for k in range(steps):
        interval = float(intervals[k]) if jittered and k else None
        together = batch.sense(states[k], interval=interval)
        for i, sensors in enumerate(alone):
            own = sensors.sense(states[k][:, i : i + 1], interval=interval)
            np.testing.assert_allclose(together[:, i], own[:, 0], rtol=0, atol=1e-12)
        readings.append(together)
    y = np.array(readings)
    # The members differ as their settings say: exact angles, quantised ones, filtered velocities.
    assert np.array_equal(y[:, 0, 0], states[:, 0, 0])
    step = 2.0 * math.pi / 4096
    assert np.allclose(y[:, 0, 1] / step, np.round(y[:, 0, 1] / step), rtol=0, atol=1e-9)
    assert not np.allclose(y[:, 0, 1], states[:, 0, 1], rtol=0, atol=step / 4)  # the angle noise
    raw = np.diff(y[:, 0, 2]) / 1e-3
    assert np.std(np.diff(y[1:, 1, 2])) < 0.5 * np.std(np.diff(raw))  # the low-pass smooths the difference


def test_a_reset_sensor_repeats_its_readings():
    x = true_states(300, len(MEMBERS))
    sensors = rig_sensors(MEMBERS)
    first = [sensors.sense(s, interval=None) for s in x]
    sensors.reset()
    again = [sensors.sense(s, interval=None) for s in x]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_the_delay_line_gives_the_sample_delay_sensings_before_and_rests_before_the_first():
    line = DelayLine(2, period=1e-3, period_ns=1_000_000)
    out = [line.push(np.array([float(k)]), k * 1e-3, k * 1_000_000) for k in range(5)]
    assert [o[1] for o in out] == [-2_000_000, -1_000_000, 0, 1_000_000, 2_000_000]
    assert [float(o[2][0]) for o in out] == [0.0, 0.0, 0.0, 1.0, 2.0]  # at rest in the first sample before t = 0


def test_the_load_of_a_batch_is_each_rigs_own():
    rigs = [
        RigConfig(),
        RigConfig(load_step_factor=1.4, load_step_time=0.5),
        RigConfig(load_periodic_amplitude=0.3, load_periodic_frequency=7.0),
        RigConfig(load_step_factor=0.6, load_step_time=0.2, load_periodic_amplitude=0.5, load_periodic_frequency=2.0),
    ]

    def column(name):
        return np.array([getattr(r, name) for r in rigs])

    for t in np.linspace(0.0, 1.0, 101):
        together = mass_factor(
            float(t),
            step_time=column("load_step_time"),
            step_factor=column("load_step_factor"),
            periodic_amplitude=column("load_periodic_amplitude"),
            periodic_frequency=column("load_periodic_frequency"),
        )
        np.testing.assert_allclose(together, [r.mass_factor(float(t)) for r in rigs], rtol=1e-15, atol=0)
        assert together[0] == 1.0  # no load: M stays exactly M
    assert rigs[1].mass_factor(0.6) == pytest.approx(1.4) and rigs[1].mass_factor(0.4) == 1.0


def test_divergence_is_decided_per_member_as_for_one_state():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(4, 12))
    x[1, 2], x[3, 5], x[0, 7], x[2, 9] = np.nan, np.inf, -3.0 * DIVERGENCE_LIMIT, 2.0 * DIVERGENCE_LIMIT
    together = state_diverged(x)
    assert [bool(d) for d in together] == [bool(state_diverged(x[:, i])) for i in range(12)]
    assert np.flatnonzero(together).tolist() == [2, 5, 7, 9]


def configs():
    """Controllers with different envelopes and bounds (limits, nominal model, gains)."""
    base = ControllerConfig(effort_limit=2.0, reference_amplitude=1.0, reference_frequency=3.0)
    heavier = replace(base.nominal, mass=0.5)
    return [
        base,
        base.with_values(effort_limit=0.5, eta=40.0),
        replace(base, nominal=heavier),
        base.with_values(position_limit=2.0, velocity_limit=30.0, deflection_limit=0.05),
    ]


def test_the_envelope_of_a_batch_refuses_what_each_members_envelope_refuses():
    envelopes = [safety_limits(c)[0] for c in configs()]
    limits = stacked(envelopes)
    rng = np.random.default_rng(5)
    refused_any = 0
    for _ in range(200):
        # States about the smallest limits, so that some members refuse what others accept.
        scale = np.array([2.0, 30.0, 2.0, 30.0])[:, None]
        x = rng.normal(size=(4, len(envelopes))) * scale
        x[2] = x[0] + rng.normal(size=len(envelopes)) * 0.05
        if rng.random() < 0.1:
            x[rng.integers(4), rng.integers(len(envelopes))] = np.nan
        inside = inside_envelope(x[0], x[1], x[2], x[3], **limits)
        for i, envelope in enumerate(envelopes):
            try:
                envelope.check(x[:, i])
                alone = True
            except ImplausibleStateError:
                alone = False
            assert bool(inside[i]) == alone
        refused_any += int((~inside).sum())
    assert 0 < refused_any < 200 * len(envelopes)


@pytest.mark.parametrize("bias", [True, False], ids=["with_w3", "without_w3"])
def test_the_estimate_bounds_of_a_batch_stop_the_members_each_controllers_bounds_stop(bias):
    bounds = [safety_limits(c)[1] for c in configs()]
    limits = stacked(bounds)
    rng = np.random.default_rng(6)
    period, n, count = 4.0, len(bounds), 7
    stopped_any = 0
    for _ in range(200):
        # Each quantity at a random fraction (0.3 to 3) of its own bound.
        def scaled(bound, size):
            w = rng.normal(size=(n, size))
            w /= np.linalg.norm(w, axis=1, keepdims=True)
            return w * (bound * math.sqrt(period) * rng.uniform(0.3, 3.0, size=n))[:, None]

        w_f, w_m = scaled(limits["f_rms"], count), scaled(limits["m_rms"], count)
        integral = limits["integral_term"] * rng.uniform(-3.0, 3.0, size=n)
        w_3 = scaled(limits["bias_rms"], count) if bias else None
        xi = limits["observer_velocity"] * rng.uniform(-3.0, 3.0, size=n) if bias else None
        measures = estimate_measures(limits, w_f=w_f, w_m=w_m, integral_term=integral, period=period, w_3=w_3, xi=xi)
        together = ~all_within(measures)
        for i, b in enumerate(bounds):
            past = b.past(
                w_f=w_f[i],
                w_m=w_m[i],
                integral_term=float(integral[i]),
                period=period,
                w_3=None if w_3 is None else w_3[i],
                xi=None if xi is None else float(xi[i]),
            )
            assert bool(together[i]) == bool(past)
        stopped_any += int(together.sum())
    assert 0 < stopped_any < 200 * n
