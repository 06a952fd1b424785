"""A rig's clock and wire in the sim: jittered sampling intervals and lost states, seeded and deterministic."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.plant import PlantIntegrator
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import RigConfig, SimulatedRig
from fjr_plant_sim.sequencing import lost_state, measurement_stamp_ns, preroll

CONFIG = Path(__file__).resolve().parents[2] / "config"
RIG = load_scenario(CONFIG / "rig_1khz_model_error.yaml")
PERIOD = 1e-3


def test_the_intervals_are_the_period_plus_seeded_gaussian_jitter_clipped_and_in_whole_ns():
    rig = SimulatedRig(RigConfig(period=PERIOD, stamp_jitter=50e-6, seed=4))
    stamps = []
    for _ in range(4000):
        rig.measure()
        stamps.append(rig.measurement_time_ns)
        rig.advance(0.0)
    intervals = np.diff(stamps) * 1e-9
    assert abs(np.mean(intervals) - PERIOD) < 5e-6 and 45e-6 < np.std(intervals) < 55e-6
    assert np.all(intervals >= 0.5 * PERIOD) and np.all(intervals <= 1.5 * PERIOD)
    # Wide jitter is clipped to [0.5, 1.5] periods.
    wide = SimulatedRig(RigConfig(period=PERIOD, stamp_jitter=2e-3, seed=4))
    times = [0]
    for _ in range(500):
        wide.advance(0.0)
        times.append(wide.time_ns)
    gaps = np.diff(times)
    assert gaps.min() == 500_000 and gaps.max() == 1_500_000
    # Seeded: the same seed the same clock, another seed another.
    again = SimulatedRig(RigConfig(period=PERIOD, stamp_jitter=50e-6, seed=4))
    other = SimulatedRig(RigConfig(period=PERIOD, stamp_jitter=50e-6, seed=5))
    for r in (again, other):
        for _ in range(10):
            r.advance(0.0)
    first = SimulatedRig(RigConfig(period=PERIOD, stamp_jitter=50e-6, seed=4))
    for _ in range(10):
        first.advance(0.0)
    assert again.time_ns == first.time_ns != other.time_ns


def test_the_physics_runs_over_the_true_interval_and_the_noise_is_the_same_with_or_without_the_clock():
    base = replace(RIG.rig, seed=3, angle_noise_counts=0.5)
    plain = SimulatedRig(base)
    jittered = SimulatedRig(replace(base, stamp_jitter=50e-6, state_loss=0.1))
    integrator = PlantIntegrator(base.plant, period=PERIOD)
    x = np.array(base.initial_state)
    for k in range(50):
        y_plain, y_jit = plain.measure(), jittered.measure()
        if k == 0:
            # The noise stream is the seed's own: the clock's draws come from another generator.
            np.testing.assert_allclose(y_plain, y_jit, rtol=0, atol=1e-15)
        u = 0.3 * np.sin(0.2 * k)
        before = jittered.time_ns
        jittered.advance(u)
        x = integrator.advance(x, u, interval=(jittered.time_ns - before) * 1e-9)
        plain.advance(u)
    np.testing.assert_allclose(jittered.x, x, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(jittered.x - plain.x)) > 1e-6  # the jitter moved the physics


def test_defaults_keep_todays_clock_and_stamps():
    rig = SimulatedRig(replace(RIG.rig, delay_periods=2))
    assert preroll(rig) == 2
    rig.measure()
    assert rig.time_ns == 2_000_000 and rig.measurement_time_ns == 0
    assert measurement_stamp_ns(rig.time_ns, rig, 1_000_000) == 0
    for _ in range(5):
        rig.advance(0.1)
        assert not rig.state_lost and rig.time == rig.step_index * PERIOD


def test_a_delayed_jittered_state_is_stamped_with_its_true_sampling_time():
    rig = SimulatedRig(replace(RIG.rig, delay_periods=1, stamp_jitter=50e-6, seed=2))
    times = {}
    for _ in range(20):
        rig.measure()
        times[rig.step_index] = rig.time_ns
        if rig.step_index:
            assert rig.measurement_time_ns == times[rig.step_index - 1]
            assert measurement_stamp_ns(rig.time_ns, rig, 1_000_000) == times[rig.step_index - 1]
        rig.advance(0.0)


def test_lost_states_are_seeded_never_the_last_and_the_controller_does_not_see_them():
    config = replace(RIG.rig, state_loss=0.2, seed=6, delay_periods=0)  # stamps are the rig's time
    rig = SimulatedRig(config)
    lost = []
    for _ in range(2000):
        rig.advance(0.0)
        lost.append(lost_state(rig, last_step=2000))
    assert 0.17 < np.mean(lost) < 0.23 and not lost[-1]
    steps = []

    class Counting(FlexibleJointController):
        def step(self, x, t, **kwargs):
            steps.append(t)
            return super().step(x, t, **kwargs)

    controller = Counting(RIG.controller)
    run = run_closed_loop(RIG.controller, config, duration=0.5, controller=controller)
    again = run_closed_loop(RIG.controller, config, duration=0.5)
    rows = len(run.series["t"])
    assert rows == 501 and 60 < rows - len(steps) < 140
    np.testing.assert_array_equal(run.series["u"], again.series["u"])  # seeded: the same run
    # A lost state's row holds the last command (the rig applied it over the next interval).
    u = run.series["u"]
    t_seen = set(steps)
    held = [k for k, t in enumerate(run.series["t"]) if k and t not in t_seen]
    assert held and all(u[k] == u[k - 1] for k in held)


def test_bad_clock_options_are_refused():
    with pytest.raises(InvalidArgumentError, match="stamp_jitter"):
        RigConfig(stamp_jitter=-1e-6)
    with pytest.raises(InvalidArgumentError, match="state_loss"):
        RigConfig(state_loss=1.0)
