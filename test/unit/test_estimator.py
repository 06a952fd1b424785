"""The state estimator (core/estimator.py): its discretisation, its Riccati equation, its noise
reduction measured against its own covariance, its transactions, and the noisy-angle targets offline."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import ControllerConfig, FlexibleJointController, PlantParameters
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.estimator import (
    EstimatorSettings,
    StateEstimator,
    discretise,
    expm,
    measurement_variance,
    plant_matrices,
    riccati_step,
)
from fjr_control.core.friction import NominalFriction
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import RigConfig, SimulatedRig

NOISY = Path(__file__).resolve().parents[2] / "config" / "rig_1khz_noisy.yaml"
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
T = 1.0e-3


def test_expm_against_the_series_and_the_semigroup_property():
    a, _ = plant_matrices(PlantParameters())
    phi = expm(a * T)
    # exp(A T) exp(A T) = exp(2 A T), and exp(A T) exp(-A T) = I.
    np.testing.assert_allclose(phi @ phi, expm(2.0 * a * T), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(phi @ expm(-a * T), np.eye(4), atol=1e-11)
    # The rotation of a harmonic oscillator: exp([[0, 1], [-w^2, 0]] t) = [[cos, sin/w], [-w sin, cos]].
    w = 235.0
    rotation = expm(np.array([[0.0, 1.0], [-w * w, 0.0]]) * 0.01)
    c, s = math.cos(w * 0.01), math.sin(w * 0.01)
    np.testing.assert_allclose(rotation, [[c, s / w], [-w * s, c]], rtol=1e-12, atol=1e-14)


def test_zero_order_hold_matches_the_integrated_linear_plant():
    a, inputs = plant_matrices(PlantParameters())
    phi, gamma = discretise(a, inputs, T)
    x0, held = np.array([0.1, -2.0, 0.098, 1.0]), np.array([0.3, -50.0])  # torque (N m), e2 input (rad/s^2)
    # RK4 of x' = A x + inputs held, with 1000 sub-steps: error ~ (h w)^4, far below the tolerance.
    x, h = x0.copy(), T / 1000

    def rhs(v):
        return a @ v + inputs @ held

    for _ in range(1000):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(phi @ x0 + gamma @ held, x, rtol=1e-10, atol=1e-12)


def test_steady_covariance_solves_the_riccati_equation_and_the_filter_converges_to_it():
    estimator = StateEstimator(EstimatorSettings(angle_noise=1.0), PlantParameters())
    phi, _, q = estimator.model(T)
    p, r = estimator.steady_prior, estimator.r
    residual = phi @ p @ phi.T - phi @ p @ H.T @ np.linalg.solve(H @ p @ H.T + r, H @ p @ phi.T) + q - p
    assert np.max(np.abs(residual)) <= 1e-9 * np.max(np.abs(p))
    assert np.all(np.linalg.eigvalsh(p) > 0.0)
    # The time-varying filter from a vague start reaches the same covariance.
    posterior = np.diag([r[0, 0], 1e3, r[0, 0], 1e3])
    for _ in range(2000):
        prior, _, posterior = riccati_step(posterior, phi, q, r)
    np.testing.assert_allclose(prior, p, rtol=1e-8, atol=1e-14)


def test_converges_on_the_noise_free_plant_from_a_wrong_velocity():
    """Exact angles of the true nonlinear plant (5) = the nominal one: the estimate converges to the state."""
    params = PlantParameters()
    rig = SimulatedRig(RigConfig(period=T, plant=params, initial_state=(0.3, 0.0, 0.3 + 0.0005, 0.0)))
    estimator = StateEstimator(EstimatorSettings(encoder_counts=4096, angle_noise=0.0, delay_periods=0), params)
    errors = []
    for k in range(1500):
        x = rig.x.copy()
        measured = x.copy()
        if k == 0:
            measured[1] += 2.0  # a wrong velocity to start from (rad/s)
        u = 0.05 * math.sin(20.0 * k * T)
        proposal = estimator.propose(measured, T if k else 0.0, u_applied=rig.applied_effort if k else None)
        estimator.commit(proposal, u_command=u)
        errors.append(np.abs(proposal.x_hat - x))
        rig.advance(u)
    assert errors[0][1] == pytest.approx(2.0)
    late = np.max(errors[-500:], axis=0)
    # Only the zero-order hold of gravity is not exact; what is left is far below the sensor's q = 1.5e-3 rad.
    assert late[0] < 1e-6 and late[2] < 1e-6 and late[1] < 1e-3 and late[3] < 1e-3, late


@pytest.mark.slow
def test_noise_reduction_is_what_its_covariance_predicts():
    """The linear model driven by the noise the filter assumes: the error covariance is the steady P.

    The noise of the raw backward difference of an angle with measurement
    variance R has variance 2 R / T^2; the filter's link-velocity error
    variance is P_22 of the steady posterior. The measured ratio of the two
    matches the derived one.
    """
    params = PlantParameters()
    settings = EstimatorSettings(angle_noise=1.0, delay_periods=0)
    estimator = StateEstimator(settings, params)
    phi, gamma, q = estimator.model(T)
    p = estimator.steady_posterior
    r = measurement_variance(settings.encoder_counts, settings.angle_noise)
    rng = np.random.default_rng(7)
    n, skip = 20000, 500
    x = np.array([0.2, 0.0, 0.2, 0.0])
    # Q has rank 2 (a white torque on each body): draw w = G_link n1 + G_motor n2.
    g = np.array([0.5 * T * T, T])
    g_link = np.concatenate([g, [0.0, 0.0]]) * settings.torque_noise / params.link_inertia
    g_motor = np.concatenate([[0.0, 0.0], g]) * settings.torque_noise / params.rotor_inertia
    np.testing.assert_allclose(np.outer(g_link, g_link) + np.outer(g_motor, g_motor), q, rtol=1e-12)
    errors, raw = [], []
    last_noise = 0.0
    for k in range(n):
        noise = math.sqrt(r) * rng.standard_normal(2)
        y = H @ x + noise
        proposal = estimator.propose(np.array([y[0], 0.0, y[1], 0.0]), T if k else 0.0, u_applied=0.0)
        estimator.commit(proposal, u_command=0.0)
        if k >= skip:
            errors.append(proposal.x_hat - x)
            raw.append((noise[0] - last_noise) / T)  # the noise part of (y_k - y_k-1) / T
        last_noise = float(noise[0])
        inputs = np.array([0.0, -params.gravity_term * math.sin(x[0])])
        n1, n2 = rng.standard_normal(2)
        x = phi @ x + gamma @ inputs + g_link * n1 + g_motor * n2
    errors_arr = np.array(errors)
    measured = np.var(errors_arr, axis=0)
    # Sampling error of a variance over ~40000 correlated samples: a few per cent.
    np.testing.assert_allclose(measured, np.diag(p), rtol=0.1)
    predicted_ratio = (2.0 * r / T**2) / p[1, 1]
    measured_ratio = float(np.var(raw)) / measured[1]
    assert predicted_ratio > 5.0  # the filter's velocity noise is a fraction of the difference's
    assert measured_ratio == pytest.approx(predicted_ratio, rel=0.15)


def test_a_proposal_not_committed_changes_nothing():
    estimator = StateEstimator(EstimatorSettings(), PlantParameters())
    for k in range(5):
        estimator.commit(estimator.propose([0.1 * k, 0.0, 0.1 * k, 0.0], T if k else 0.0, u_applied=0.1), u_command=0.2)

    def state():
        return (
            estimator.x_hat.copy(),  # type: ignore[union-attr]
            estimator.covariance.copy(),
            estimator.torques,
            estimator.steady,
        )

    before = state()
    first = estimator.propose([0.6, 0.0, 0.61, 0.0], T, u_applied=0.3, link_accel_correction=5.0)
    estimator.propose([50.0, 0.0, -50.0, 0.0], 2 * T, u_applied=-1.0)  # another dt, never committed
    again = estimator.propose([0.6, 0.0, 0.61, 0.0], T, u_applied=0.3, link_accel_correction=5.0)
    after = state()
    for b, a in zip(before, after, strict=True):
        np.testing.assert_array_equal(b, a)
    np.testing.assert_array_equal(first.x_hat, again.x_hat)
    np.testing.assert_array_equal(first.covariance, again.covariance)


def test_a_refused_control_step_leaves_the_estimator_untouched(monkeypatch):
    config = ControllerConfig(
        state_estimator="kalman", lambda_=100.0, eta=100.0, basis_count=5, gamma_f=10.0, reference_ramp_time=1.0
    )
    controller = FlexibleJointController(config)
    for k in range(20):
        controller.step(np.array([0.01 * k, 0.0, 0.01 * k, 0.0]), k * T)
    estimator = controller.estimator
    assert estimator is not None
    x_hat, torques = estimator.x_hat.copy(), estimator.torques  # type: ignore[union-attr]

    def refuse(*args, **kwargs):
        raise InvalidArgumentError("refused after the estimate was proposed")

    monkeypatch.setattr(controller.law, "kernel_step", refuse)  # the controller proposes, then commits
    with pytest.raises(InvalidArgumentError):
        controller.step(np.array([5.0, 0.0, 5.0, 0.0]), 20 * T)
    np.testing.assert_array_equal(estimator.x_hat, x_hat)
    assert estimator.torques == torques


def test_none_ignores_the_estimator_settings_and_changes_are_validated():
    scenario = load_scenario(NOISY)
    base = scenario.controller.with_values(state_estimator="none")
    other = base.with_values(state_estimator_angle_noise=3.0, state_estimator_torque_noise=1.0)
    rig = replace(scenario.rig, angle_noise_counts=0.5)
    a = run_closed_loop(base, rig, duration=0.3)
    b = run_closed_loop(other, rig, duration=0.3)
    np.testing.assert_array_equal(a.series["u"], b.series["u"])
    with pytest.raises(InvalidArgumentError, match="state_estimator"):
        base.with_values(state_estimator="luenberger")
    with pytest.raises(InvalidArgumentError, match="state_estimator_torque_noise"):
        base.with_values(state_estimator="kalman", state_estimator_torque_noise=0.0)
    with pytest.raises(InvalidArgumentError, match="no positive steady state"):
        base.with_values(
            state_estimator="kalman",
            state_estimator_torque_noise=1e6,
            state_estimator_encoder_counts=2**31,
            state_estimator_period=1.0,
        )


def test_rig_angle_noise_is_seeded_gaussian_before_quantisation():
    q = 2.0 * math.pi / 4096

    def sensed(seed, noise):
        rig = SimulatedRig(RigConfig(period=T, encoder_counts=4096, angle_noise_counts=noise, seed=seed))
        out = []
        for _ in range(20000):
            rig.step_index += 1  # a new period for the sensor (the plant stays at rest at 0)
            out.append(rig.measure()[[0, 2]])
        return np.array(out)

    a, b, c = sensed(3, 1.0), sensed(3, 1.0), sensed(4, 1.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.abs(np.round(a / q) * q - a) < 1e-12)  # whole counts
    # At rest on a count boundary: the variance of round(n) for n ~ N(0, 1) is 1 + 1/12 - (small terms).
    assert np.var(a / q) == pytest.approx(1.0 + 1.0 / 12.0, rel=0.05)
    assert np.all(sensed(3, 0.0) == 0.0)
    with pytest.raises(InvalidArgumentError, match="angle_noise_counts"):
        RigConfig(angle_noise_counts=1.0, encoder_counts=0)


def rms(scenario, counts, *, seed=0, adaptive=True):
    controller = scenario.controller.with_values(state_estimator_angle_noise=counts)
    if not adaptive:
        controller = controller.with_values(gamma_f=0.0, gamma_m=0.0, accel_bias_gain=0.0)
    rig = replace(scenario.rig, angle_noise_counts=counts, seed=seed)
    return run_closed_loop(controller, rig, duration=8.0).rms("e", 6.0, 8.0)


@pytest.mark.slow
def test_targets_offline_with_model_error_and_load_step():
    """The noisy-angle targets over [6, 8] s of 8 s: 0.5 count < 3e-3, 1 count < 5e-3 and 3x off, none as today."""
    scenario = load_scenario(NOISY)
    assert scenario.controller.state_estimator == "kalman" and scenario.rig.angle_noise_counts == 1.0
    without_estimator = scenario.controller.with_values(state_estimator="none")
    today = run_closed_loop(without_estimator, replace(scenario.rig, angle_noise_counts=0.0), duration=8.0)
    clean = rms(scenario, 0.0)
    assert clean <= 1.1 * today.rms("e", 6.0, 8.0), (clean, today.rms("e", 6.0, 8.0))
    assert clean < 1.41e-3 * 1.1
    assert rms(scenario, 0.5, seed=1) < 3e-3
    one = rms(scenario, 1.0, seed=2)
    assert one < 5e-3
    # Adaptation off without an estimator (the rig's differenced velocities).
    off = run_closed_loop(
        without_estimator.with_values(gamma_f=0.0, gamma_m=0.0, accel_bias_gain=0.0),
        replace(scenario.rig, seed=2),
        duration=8.0,
    ).rms("e", 6.0, 8.0)
    assert off > 3.0 * one, (off, one)


def test_another_stamp_interval_runs_the_covariance_until_it_is_steady_again():
    estimator = StateEstimator(EstimatorSettings(angle_noise=1.0), PlantParameters())

    def step(k, dt):
        proposal = estimator.propose([0.0, 0.0, 0.0, 0.0], dt if k else 0.0, u_applied=0.0)
        estimator.commit(proposal, u_command=0.0)
        return proposal

    for k in range(400):
        step(k, T * (1.0 + 1e-8 * (-1) ** k))  # stamp jitter far below 1e-6 of the period
    assert estimator.steady
    np.testing.assert_array_equal(estimator.covariance, estimator.steady_posterior)
    # A 3 ms gap: the filter predicts over 3 ms (its covariance grows), then settles back.
    gap = step(400, 3 * T)
    assert not gap.steady and gap.covariance[1, 1] > estimator.steady_posterior[1, 1]
    phi3, _, _ = estimator.model(3 * T)
    phi1, _, _ = estimator.model(T)
    np.testing.assert_allclose(phi3, phi1 @ phi1 @ phi1, rtol=1e-10, atol=1e-12)
    for k in range(401, 1000):
        step(k, T)
    assert estimator.steady


def test_reconfigure_builds_or_drops_the_estimator_from_the_next_step():
    config = ControllerConfig(lambda_=100.0, eta=100.0, basis_count=5, reference_ramp_time=1.0)
    controller = FlexibleJointController(config)
    for k in range(5):
        controller.step(np.array([0.01, 0.0, 0.01, 0.0]), k * T)
    assert controller.estimator is None
    controller.reconfigure(config.with_values(state_estimator="kalman", state_estimator_angle_noise=1.0))
    assert controller.estimator is not None and controller.estimator.x_hat is None
    measured = np.array([0.02, 0.5, 0.021, 0.4])
    out = controller.step(measured, 5 * T)
    # A fresh filter starts from the measurement: z is that of the measured state.
    np.testing.assert_array_equal(controller.estimator.x_hat, measured)
    assert out.z[1] == measured[1]
    controller.reconfigure(config)
    assert controller.estimator is None


def _rk4_with_friction(x, u, params, friction, period, *, substeps=20):
    """Eq. (5) with the nominal friction of core/friction.py, classical RK4 (the test's own reference)."""

    def rhs(v):
        spring = v[0] - v[2]
        return np.array(
            [
                v[1],
                -params.gravity_term * math.sin(v[0])
                - params.link_stiffness * spring
                - friction.link_torque(v[1]) / params.link_inertia,
                v[3],
                params.motor_stiffness * spring + (u - friction.motor_torque(v[3])) / params.rotor_inertia,
            ]
        )

    h = period / substeps
    for _ in range(substeps):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_the_nominal_friction_is_in_the_estimators_model():
    """On exact angles of a plant with viscous and Coulomb friction, the model with them tracks the velocities."""
    params = PlantParameters()
    friction = NominalFriction(link_friction=2e-4, motor_friction=5e-3, link_coulomb=0.002, motor_coulomb=0.05)
    settings = EstimatorSettings(encoder_counts=4096, angle_noise=0.0, delay_periods=0)

    def late_error(model_friction):
        estimator = StateEstimator(settings, params, friction=model_friction)
        x = np.array([0.3, 0.0, 0.3005, 0.0])
        errors = []
        u_last = 0.0
        for k in range(600):
            u = 0.3 * math.sin(20.0 * k * T)
            proposal = estimator.propose(x, T if k else 0.0, u_applied=u_last)
            estimator.commit(proposal, u_command=u)
            errors.append(np.abs(proposal.x_hat - x))
            x = _rk4_with_friction(x, u, params, friction, T)
            u_last = u
        return np.max(errors[-300:], axis=0)

    # What is left with the friction modelled is its Coulomb part held over the period near v = 0.
    with_friction, without = late_error(friction), late_error(None)
    assert without[1] > 4.0 * with_friction[1] and without[3] > 8.0 * with_friction[3], (with_friction, without)
    assert with_friction[1] < 0.05 and with_friction[3] < 0.05, with_friction
