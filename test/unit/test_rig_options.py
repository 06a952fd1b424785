"""The rig's velocity source, time-varying load and measurement stamps; the law's bounded-adaptation options."""

import itertools
import math

import numpy as np
import pytest

from fjr_control.core import (
    AdaptiveSlidingLaw,
    ControllerConfig,
    FourierBasis,
    InvalidArgumentError,
    PlantIntegrator,
    PlantParameters,
    drift_term,
    rk4_step,
)
from fjr_control.core.bias import AccelerationBiasEstimator, fourier_derivatives
from fjr_control.parameters import CONTROLLER_SPECS, SIM_SPECS, controller_config, rig_config
from fjr_plant_sim.rig import RigConfig, SimulatedRig

PERIOD = 1.0e-3


def drive(rig, steps, torque=0.3):
    measured = []
    for _ in range(steps):
        measured.append((rig.measure(), rig.measurement_time, rig.x.copy()))
        rig.advance(torque)
    return measured


def test_difference_velocity_is_the_backward_difference_of_the_quantised_angles():
    rig = SimulatedRig(RigConfig(period=PERIOD, encoder_counts=4096, velocity_source="difference"))
    q = 2 * math.pi / 4096
    rows = drive(rig, 200)
    for (prev, _, _), (now, _, x_now) in itertools.pairwise(rows[100:]):
        for angle, velocity in ((0, 1), (2, 3)):
            assert now[angle] == q * round(x_now[angle] / q)
            assert now[velocity] == pytest.approx((now[angle] - prev[angle]) / PERIOD, abs=1e-9)
    # It differs from the true velocity by about one count per period.
    errors = [abs(m[3] - x[3]) for m, _, x in rows[100:]]
    assert max(errors) > 0.1 * q / PERIOD and np.mean(errors) < 2 * q / PERIOD


def test_velocity_filter_is_a_first_order_low_pass():
    tau = 4.0e-3
    raw_rig = SimulatedRig(RigConfig(period=PERIOD, encoder_counts=4096, velocity_source="difference"))
    rig = SimulatedRig(
        RigConfig(period=PERIOD, encoder_counts=4096, velocity_source="difference", velocity_filter_time=tau)
    )
    raw, filtered = drive(raw_rig, 100), drive(rig, 100)
    alpha = PERIOD / (tau + PERIOD)
    for k in range(1, 100):
        expected = filtered[k - 1][0][1] + alpha * (raw[k][0][1] - filtered[k - 1][0][1])
        assert filtered[k][0][1] == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_repeated_measure_in_one_period_gives_the_same_sample():
    rig = SimulatedRig(RigConfig(period=PERIOD, encoder_counts=4096, velocity_source="difference"))
    drive(rig, 50)
    first = rig.measure()
    np.testing.assert_array_equal(rig.measure(), first)


def test_delayed_measurement_is_stamped_with_its_sampling_time():
    rig = SimulatedRig(RigConfig(period=PERIOD, delay_periods=2))
    rows = drive(rig, 20)
    stamps = [stamp for _, stamp, _ in rows]
    np.testing.assert_allclose(stamps, (np.arange(20) - 2) * PERIOD, atol=1e-15)
    for k in range(2, 20):
        np.testing.assert_array_equal(rows[k][0], rows[k - 2][2])
    np.testing.assert_array_equal(rows[0][0], np.zeros(4))  # at rest before t = 0


def test_load_step_and_periodic_load_change_the_mass_the_plant_and_true_f():
    base = PlantParameters()
    step = RigConfig(period=PERIOD, load_step_time=0.05, load_step_factor=1.5, initial_state=(0.4, 0.0, 0.39, 0.0))
    rig = SimulatedRig(step)
    reference = PlantIntegrator(base, period=PERIOD)
    x = np.array(step.initial_state)
    for k in range(100):
        t = k * PERIOD
        factor = 1.5 if t >= 0.05 - 1e-12 else 1.0
        assert rig.plant.mass == pytest.approx(base.mass * factor)
        f, m = rig.true_f_m()
        assert f == pytest.approx(drift_term(rig.x, base.scaled(mass=factor)), rel=1e-12)
        assert m == base.input_gain
        reference.params = base.scaled(mass=factor)
        x = reference.advance(x, 0.1)
        rig.advance(0.1)
        np.testing.assert_allclose(rig.x, x, rtol=1e-13, atol=1e-15)
    periodic = RigConfig(load_periodic_amplitude=0.5, load_periodic_frequency=2.0)
    for t in (0.0, 0.3, 1.1, 2.0):
        assert periodic.mass_factor(t) == pytest.approx(1.0 + 0.5 * math.sin(2.0 * t))
    rig = SimulatedRig(RigConfig(period=0.01, load_periodic_amplitude=0.5, load_periodic_frequency=2.0))
    for _ in range(37):
        rig.advance(0.0)
    assert rig.plant.mass == pytest.approx(base.mass * (1.0 + 0.5 * math.sin(2.0 * 0.37)))


@pytest.mark.parametrize(
    "values",
    [
        {"velocity_source": "kalman"},
        {"velocity_filter_time": -1.0},
        {"load_step_factor": 0.0},
        {"load_step_time": -1.0},
        {"load_periodic_amplitude": 1.0},
        {"load_periodic_frequency": math.inf},
    ],
)
def test_bad_rig_options_are_refused(values):
    with pytest.raises(InvalidArgumentError):
        RigConfig(**values)
    with pytest.raises(InvalidArgumentError):
        rig_config(values)


@pytest.mark.parametrize(
    "values",
    [
        {"adaptation_dead_zone": -1.0},
        {"adaptation_leakage": math.nan},
        {"adaptation_normalisation": -2.0},
        {"adaptation_on_saturation": "reset"},
        {"accel_bias_gain": -1.0},
        {"accel_bias_observer_gain": 0.0},
        {"accel_bias_gain": 1.0, "basis_type": "legendre"},
    ],
)
def test_bad_law_options_are_refused(values):
    with pytest.raises(InvalidArgumentError):
        controller_config(values)


def test_new_parameters_have_units_in_their_specs():
    names = {
        "adaptation_dead_zone",
        "adaptation_on_saturation",
        "adaptation_leakage",
        "adaptation_normalisation",
        "accel_bias_gain",
        "accel_bias_observer_gain",
        "velocity_source",
        "velocity_filter_time",
        "load_step_time",
        "load_step_factor",
        "load_periodic_amplitude",
        "load_periodic_frequency",
    }
    specs = {s.name: s for s in CONTROLLER_SPECS + SIM_SPECS if s.name in names}
    assert set(specs) == names
    for spec in specs.values():
        assert spec.description and (spec.unit or spec.choices)


BASIS = FourierBasis(count=5, period=2.0)


def law(**gains):
    return AdaptiveSlidingLaw(ControllerConfig(**gains), BASIS, m_nominal=2.0, m_floor=0.5, m_ceiling=10.0)


def test_dead_zone_stops_adaptation_inside_and_subtracts_the_layer_outside():
    dz = law(gamma_f=1.0, gamma_m=0.0, adaptation_dead_zone=5.0, lambda_=1.0)
    dz.step(np.array([2.0, 0, 0, 0]), 0.0, 0.1, 0.01)  # s = 2 < 5
    assert not np.any(dz.w_f)
    dz.step(np.array([8.0, 0, 0, 0]), 0.0, 0.2, 0.01)  # s = 8: drives by 8 - 5
    np.testing.assert_allclose(dz.w_f, 3.0 * 0.01 * BASIS.evaluate(0.2), rtol=1e-12)


def test_normalisation_bounds_the_step_of_an_estimate():
    n = law(gamma_f=1.0, gamma_m=0.0, adaptation_normalisation=10.0, lambda_=1.0)
    for s in (1e3, 1e6, 1e9):
        n.reset()
        n.step(np.array([s, 0, 0, 0]), 0.0, 0.3, 0.01)
        b = BASIS.evaluate(0.3)
        np.testing.assert_allclose(n.w_f, s / (1 + s / 10.0) * 0.01 * b, rtol=1e-12)
        assert np.linalg.norm(n.w_f) <= 10.0 * 0.01 * np.linalg.norm(b)


def test_leakage_pulls_the_estimates_back_to_their_initial_values():
    leak = law(gamma_f=0.0, gamma_m=0.0, adaptation_leakage=2.0)
    leak.w_f[:] = 1.0
    leak.gains = ControllerConfig(gamma_f=1e-300, gamma_m=0.0, adaptation_leakage=2.0)
    for k in range(1, 501):
        leak.step(np.zeros(4), 0.0, k * 1e-3, 1e-3)
    assert np.all(np.abs(leak.w_f - np.exp(-2.0 * 0.5)) < 2e-3)


def test_freeze_skips_the_update_after_a_clipped_step():
    frozen = law(gamma_f=1.0, gamma_m=1.0, effort_limit=0.1, adaptation_on_saturation="freeze", lambda_=1.0)
    out = frozen.step(np.array([100.0, 0, 0, 0]), 0.0, 0.0, 0.0)
    assert out.saturated
    before_f, before_m = frozen.w_f.copy(), frozen.w_m.copy()
    frozen.step(np.array([100.0, 0, 0, 0]), 0.0, 0.01, 0.01)
    np.testing.assert_array_equal(frozen.w_f, before_f)
    np.testing.assert_array_equal(frozen.w_m, before_m)
    # A motor that clipped the command (applied < commanded) freezes it too.
    calm = law(gamma_f=1.0, gamma_m=0.0, adaptation_on_saturation="freeze", lambda_=1.0)
    calm.step(np.array([0.01, 0, 0, 0]), 0.0, 0.0, 0.0)
    calm.last_u = 5.0
    calm.step(np.array([0.01, 0, 0, 0]), 0.0, 0.01, 0.01, u_applied=2.0)
    assert not np.any(calm.w_f)
    calm.step(np.array([0.01, 0, 0, 0]), 0.0, 0.02, 0.01, u_applied=calm.last_u)
    assert np.any(calm.w_f)


def test_fourier_derivatives_match_finite_differences():
    basis = FourierBasis(count=9, period=1.3)
    h = 1e-5
    for t in (0.1, 0.77, 2.9):
        b, d1, d2 = fourier_derivatives(basis, t)
        np.testing.assert_allclose(d1, (basis.evaluate(t + h) - basis.evaluate(t - h)) / (2 * h), atol=1e-5)
        numeric = (basis.evaluate(t + h) - 2 * b + basis.evaluate(t - h)) / h**2
        np.testing.assert_allclose(d2, numeric, atol=2e-3 * np.max(np.abs(d2)))


def test_acceleration_bias_estimator_learns_a_periodic_bias_with_decreasing_lyapunov_function():
    basis = FourierBasis(count=5, period=1.0)
    w_star = np.array([3.0, 1.0, -2.0, 0.5, 0.0])
    gain, observer_gain, dt = 20.0, 10.0, 1e-3
    est = AccelerationBiasEstimator(basis, gain=gain, observer_gain=observer_gain)
    x2 = 0.0
    v = []
    for k in range(20000):
        t = k * dt
        z3 = 5.0 * math.sin(3.0 * t)  # the nominal link acceleration
        est.step(x2, z3, t, dt if k else 0.0)
        eps = x2 - est.xi
        v.append(0.5 * eps**2 + np.sum((est.w - w_star) ** 2) / (2 * gain))
        x2 += dt * (z3 - w_star @ basis.evaluate(t))  # the true one: z3 minus the bias
    v = np.array(v)
    assert v[-1] < 1e-3 * v[0]
    assert np.max(np.diff(v)) <= 1e-4 * v[0]  # V3' = -L eps^2, up to the Euler step
    np.testing.assert_allclose(est.w, w_star, atol=0.05)


def test_controller_default_has_every_new_option_off():
    c = ControllerConfig()
    assert (c.adaptation_dead_zone, c.adaptation_leakage, c.adaptation_normalisation, c.accel_bias_gain) == (0,) * 4
    assert c.adaptation_on_saturation == "continue"
    r = RigConfig()
    assert r.velocity_source == "true" and r.load_step_factor == 1.0 and r.load_periodic_amplitude == 0.0


def test_float_integrator_is_eq_5_as_rk4_step_integrates_it():
    # The integrating-factor step (core/plant.py) against eq. (5)'s own rk4_step on a 25 us grid, a load on.
    params = PlantParameters().scaled(mass=1.3)
    integrator = PlantIntegrator(params, period=PERIOD)
    x = np.array([0.3, -2.0, 0.25, 1.5])
    expected = x.copy()
    fine = math.ceil(PERIOD / 2.5e-5 - 1e-9)
    for _ in range(fine):
        expected = rk4_step(expected, 0.7, PERIOD / fine, params)
    # Angles to 1e-11 rad, velocities to 1e-8 rad/s: the sampling error of the gravity term in one period.
    np.testing.assert_allclose(integrator.advance(x, 0.7), expected, rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(integrator.advance(x, 0.7)[::2], expected[::2], rtol=0.0, atol=1e-11)
