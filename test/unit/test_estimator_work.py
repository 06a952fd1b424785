"""The estimator's work does not depend on stamp jitter: counts of its matrix exponentials and covariance
cycles over 1000 steps of every shipped configuration, with and without jitter (no wall clock)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fjr_control.core import FlexibleJointController
from fjr_control.core.estimator import EstimatorSettings, StateEstimator
from fjr_control.core.plant import PlantParameters
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "config").glob("*.yaml"))
STEPS = 1000


def _work(config, states, torques, stamps):
    """(exponentials, covariance cycles, steady at the end) of the file's estimator over the states.

    A file with an estimator runs its controller; one without runs the estimator alone on the
    file's nominal model and period (the controller would not use it).
    """
    if config.state_estimator != "none":
        controller = FlexibleJointController(config)
        for k, (x, stamp) in enumerate(zip(states, stamps, strict=True)):
            controller.step(x, stamp, u_applied=torques[k] if k else None)
        estimator = controller.estimator
        assert estimator is not None
    else:
        estimator = StateEstimator(config.estimator, config.nominal, friction=config.friction)
        for k, (x, stamp) in enumerate(zip(states, stamps, strict=True)):
            dt = stamp - stamps[k - 1] if k else 0.0
            estimator.commit(estimator.propose(x, dt, u_applied=torques[k]), u_command=torques[k])
    return estimator.discretisations, estimator.riccati_steps, estimator.steady


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_jittered_stamps_cost_no_more_work_than_a_fixed_period(path):
    scenario = load_scenario(path)
    config = scenario.controller
    if config.state_estimator == "none":
        config = config.with_values(state_estimator_period=scenario.rig.period)
    rig = SimulatedRig(scenario.rig)
    controller = FlexibleJointController(config)
    states, torques = [], []
    for k in range(STEPS):
        x = rig.measure()
        out = controller.step(x, rig.measurement_time, u_applied=rig.applied_effort if k else None)
        states.append(x)
        torques.append(rig.applied_effort)
        rig.advance(out.u)
    period = scenario.rig.period
    fixed = [k * period for k in range(STEPS)]
    rng = np.random.default_rng(5)
    # 5 % of the period, and a running sum rounded to the nanosecond (the knife edge of 1e-6 relative).
    intervals = np.clip(period + rng.normal(0.0, 0.05 * period, STEPS), 0.5 * period, 1.5 * period)
    jittered = np.round(np.concatenate([[0.0], np.cumsum(intervals[1:])]), 9).tolist()
    fixed_work = _work(config, states, torques, fixed)
    jittered_work = _work(config, states, torques, jittered)
    if scenario.controller.state_estimator != "none":  # the shipped filters are steady within 1000 steps
        assert fixed_work[2] and jittered_work[2], (fixed_work, jittered_work)
    assert jittered_work[0] <= fixed_work[0], (jittered_work, fixed_work)
    assert jittered_work[1] <= fixed_work[1], (jittered_work, fixed_work)


def test_lost_states_take_a_cached_model_and_the_filter_settles_again():
    estimator = StateEstimator(EstimatorSettings(angle_noise=1.0), PlantParameters())
    t = 1.0e-3

    def step(k, dt):
        estimator.commit(estimator.propose([0.0, 0.0, 0.0, 0.0], dt if k else 0.0, u_applied=0.0), u_command=0.0)

    for k in range(600):
        step(k, t)
    assert estimator.steady
    before = estimator.discretisations
    for k in range(600, 2000):
        # a lost state every 100 steps (2 T, jittered), the others jittered by 5 %
        dt = 2.0 * t + 3e-5 * np.sin(k) if k % 100 == 0 else t * (1.0 + 0.05 * np.sin(7.0 * k))
        step(k, dt)
    # One exponential for 2 T, whatever the jitter around it; then steady again on jittered intervals.
    assert estimator.discretisations == before + 1
    assert not estimator.steady or estimator.riccati_steps > 0
    for k in range(2000, 3000):
        step(k, t * (1.0 + 0.05 * np.sin(7.0 * k)))
    assert estimator.steady
    assert estimator.discretisations == before + 1
