"""The adaptive sliding law (9)-(25), proved on its own terms."""

import itertools
import math

import numpy as np
import pytest

from fjr_control.core import (
    AdaptiveSlidingLaw,
    ControllerConfig,
    FourierBasis,
    InvalidArgumentError,
    SineReference,
    integral_surface,
    proportional_surface,
)

BASIS = FourierBasis(count=5, period=2.0)
W_F = np.array([1.0, 0.5, -0.3, 0.2, 0.1])
W_M = np.array([2.0 * math.sqrt(2.0), 0.3, 0.0, -0.1, 0.0])  # m(t) in [1.6, 2.4]


def ideal_run(gains, *, dt, duration, w_f=W_F, w_m=W_M):
    """z'''' = f(t) + m(t) u with f, m exactly in the span of the basis; returns s and V of (15)."""
    reference = SineReference(offset=0.0, amplitude=1.0, frequency=1.0)
    law = AdaptiveSlidingLaw(gains, BASIS, m_nominal=1.0, m_floor=0.2)

    def field(t, z, u):
        b = BASIS.evaluate(t)
        return np.array([z[1], z[2], z[3], w_f @ b + (w_m @ b) * u])

    z = np.array([0.5, 0.0, 0.0, 0.0])
    s_values, v_values = [], []
    steps = round(duration / dt)
    for k in range(steps):
        t = k * dt
        yd = reference.derivatives(t)
        out = law.step(z - yd[:4], yd[4], t, dt if k else 0.0)
        v = 0.5 * out.s**2
        v += np.sum((w_f - law.w_f) ** 2) / (2 * gains.gamma_f) + np.sum((w_m - law.w_m) ** 2) / (2 * gains.gamma_m)
        s_values.append(out.s)
        v_values.append(v)
        # RK4 with the command held over the step (zero-order hold).
        k1 = field(t, z, out.u)
        k2 = field(t + dt / 2, z + dt / 2 * k1, out.u)
        k3 = field(t + dt / 2, z + dt / 2 * k2, out.u)
        k4 = field(t + dt, z + dt * k3, out.u)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(s_values), np.array(v_values), law


GAINS = ControllerConfig(lambda_=2.0, eta=5.0, gamma_f=1.0, gamma_m=0.02, effort_limit=1e9)


def test_lyapunov_function_does_not_increase_and_s_goes_to_zero():
    dt = 1e-3
    s, v, _ = ideal_run(GAINS, dt=dt, duration=20.0)
    increments = np.diff(v)
    # Eq. (18): V' = -eta s^2 <= 0. The sampled loop may only add O(dt^2) per step.
    assert np.max(increments) <= 1e-5 * v[0], np.max(increments) / v[0]
    assert v[0] - v[-1] == pytest.approx(np.sum(GAINS.eta * s[:-1] ** 2 * dt), rel=0.02)
    # The decrease matches eq. (18) step by step: V_k+1 - V_k ~ -eta s^2 dt.
    predicted = -GAINS.eta * s[:-1] ** 2 * dt
    big = np.abs(predicted) > 1e-3 * np.max(np.abs(predicted))
    np.testing.assert_allclose(increments[big], predicted[big], rtol=0.05, atol=2e-5 * v[0])
    # s -> 0 (Barbalat): each 5 s the peak of |s| falls.
    peaks = [np.max(np.abs(s[k * 5000 : (k + 1) * 5000])) for k in range(4)]
    assert all(later < earlier for earlier, later in itertools.pairwise(peaks)), peaks
    assert peaks[-1] < 0.05 * peaks[0]


def test_halving_the_step_shrinks_the_lyapunov_violation():
    worst = []
    for dt in (4e-3, 2e-3):
        _, v, _ = ideal_run(GAINS, dt=dt, duration=5.0)
        worst.append(max(np.max(np.diff(v)), 1e-300))
    # With V' = -eta s^2 exactly in continuous time, any increase is a sampling artefact.
    assert worst[1] < worst[0] or worst[1] <= 1e-12


@pytest.mark.parametrize("surface", ["proportional", "integral"])
def test_surface_derivative_is_e4_plus_ebar(surface):
    # On e(t) = sin(1.3 t) + 0.2 t^2: s' = e'''' + ebar for both surfaces (11).
    lam = 3.0

    def e_derivs(t):
        w = 1.3
        return np.array(
            [
                math.sin(w * t) + 0.2 * t * t,
                w * math.cos(w * t) + 0.4 * t,
                -w * w * math.sin(w * t) + 0.4,
                -(w**3) * math.cos(w * t),
                w**4 * math.sin(w * t),
            ]
        )

    def integral_e(t):
        return (1 - math.cos(1.3 * t)) / 1.3 + 0.2 * t**3 / 3

    def s_of(t):
        if surface == "proportional":
            return proportional_surface(e_derivs(t)[:4], lam)[0]
        return integral_surface(e_derivs(t)[:4], integral_e(t), lam)[0]

    for t in (0.3, 1.1, 2.7):
        h = 1e-5
        numeric = (s_of(t + h) - s_of(t - h)) / (2 * h)
        d = e_derivs(t)
        if surface == "proportional":
            ebar = proportional_surface(d[:4], lam)[1]
        else:
            ebar = integral_surface(d[:4], integral_e(t), lam)[1]
        assert numeric == pytest.approx(d[4] + ebar, rel=1e-6)


def test_proportional_surface_is_lambda_cubed_binomial():
    s, ebar = proportional_surface(np.array([1.0, 0.0, 0.0, 0.0]), 10.0)
    assert s == 1000.0 and ebar == 0.0
    s, ebar = proportional_surface(np.array([0.0, 1.0, 0.0, 0.0]), 10.0)
    assert s == 300.0 and ebar == 1000.0


def fresh_law(**gains):
    return AdaptiveSlidingLaw(ControllerConfig(**gains), BASIS, m_nominal=2.0, m_floor=0.5, m_ceiling=10.0)


def test_robust_term_opposes_s():
    law = fresh_law(robust_gain=3.0, boundary_layer=0.1, gamma_f=0.0, gamma_m=0.0)
    for e0 in (-1.0, -0.01, 0.0, 0.004, 2.0):
        out = law.step(np.array([e0, 0, 0, 0]), 0.0, 0.0, 0.0)
        assert out.s * out.u_robust <= 0.0
        assert abs(out.u_robust) <= 3.0
        if abs(out.s) >= 0.1:
            assert abs(out.u_robust) == 3.0  # outside the boundary layer: -delta sgn(s)


def test_control_is_eq_12():
    law = fresh_law(lambda_=2.0, eta=5.0, gamma_f=0.0, gamma_m=0.0)
    e = np.array([0.1, -0.2, 0.3, 0.05])
    out = law.step(e, 1.5, 0.0, 0.0)
    s, ebar = proportional_surface(e, 2.0)
    assert out.m_hat == pytest.approx(2.0) and out.f_hat == 0.0
    assert out.u == pytest.approx((1.5 - ebar - 5.0 * s) / 2.0, rel=1e-14)


def test_effort_is_clipped_and_m_hat_projected():
    law = fresh_law(gamma_f=10.0, gamma_m=1e3, effort_limit=2.0)
    rng = np.random.default_rng(3)
    for k in range(2000):
        e = rng.normal(0, 10, size=4)
        out = law.step(e, rng.normal(0, 100), k * 1e-2, 1e-2, u_applied=rng.uniform(-2, 2))
        assert math.isfinite(out.u) and abs(out.u) <= 2.0
        assert 0.5 - 1e-9 <= out.m_hat <= 10.0 + 1e-9
        assert np.all(np.isfinite(law.w_f)) and np.all(np.isfinite(law.w_m))


def test_projection_cannot_move_the_estimate_away_from_a_feasible_truth():
    # |w_m - w*| does not grow under projection when m*(t) is inside the bounds.
    law = fresh_law(gamma_f=0.0, gamma_m=0.0)
    rng = np.random.default_rng(5)
    w_star = np.array([1.0 * math.sqrt(2.0), 0.1, 0.0, 0.0, 0.05])  # m* ~ 1 in [0.5, 10]
    for _ in range(200):
        law.w_m = rng.normal(0, 3, size=5)
        t = rng.uniform(0, 2)
        before = np.linalg.norm(law.w_m - w_star)
        law.w_m = law._project_m(law.w_m, BASIS.evaluate(t), float(BASIS.evaluate(t) @ BASIS.evaluate(t)))
        assert np.linalg.norm(law.w_m - w_star) <= before + 1e-12
        assert law.w_m @ BASIS.evaluate(t) >= 0.5 - 1e-12


@pytest.mark.parametrize(
    "call",
    [
        lambda: ControllerConfig(lambda_=0.0),
        lambda: ControllerConfig(lambda_=-700.0),
        lambda: ControllerConfig(eta=math.nan),
        lambda: ControllerConfig(gamma_f=-1.0),
        lambda: ControllerConfig(effort_limit=0.0),
        lambda: ControllerConfig(surface="cubic"),
        lambda: AdaptiveSlidingLaw(ControllerConfig(), BASIS, m_nominal=1.0, m_floor=2.0, m_ceiling=1.0),
        lambda: fresh_law().step(np.array([0.0, 0.0, np.nan, 0.0]), 0.0, 0.0, 0.0),
        lambda: fresh_law().step(np.zeros(3), 0.0, 0.0, 0.0),
        lambda: fresh_law().step(np.zeros(4), 0.0, 0.0, -1e-3),
        lambda: fresh_law().step(np.zeros(4), math.inf, 0.0, 1e-3),
    ],
)
def test_bad_arguments_are_refused(call):
    with pytest.raises(InvalidArgumentError):
        call()
