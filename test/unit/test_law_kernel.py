"""law_kernel on a batch of N laws is N laws: each member matches its own AdaptiveSlidingLaw to 1e-12."""

import math

import numpy as np
import pytest

from fjr_control.core import AdaptiveSlidingLaw, ControllerConfig, FourierBasis
from fjr_control.core.bias import AccelerationBiasEstimator, bias_kernel, fourier_derivatives
from fjr_control.core.law import LawGains, frozen_by_saturation, law_kernel

BASIS = FourierBasis(count=7, period=1.5)
# Every option of the law on in some member and off in others, both surfaces in their own batches.
MEMBERS = [
    dict(lambda_=3.0, eta=5.0, gamma_f=2.0, gamma_m=0.05, effort_limit=4.0),
    dict(lambda_=2.0, eta=8.0, gamma_f=0.0, gamma_m=0.1, effort_limit=1.5, adaptation_leakage=0.5),
    dict(lambda_=4.0, eta=2.0, gamma_f=5.0, gamma_m=0.0, adaptation_dead_zone=0.3, adaptation_on_saturation="freeze"),
    dict(lambda_=1.5, eta=4.0, gamma_f=1.0, gamma_m=0.02, adaptation_normalisation=0.5, robust_gain=2.0),
    dict(lambda_=2.5, eta=6.0, gamma_f=3.0, gamma_m=0.2, adaptation_leakage=2.0, adaptation_on_saturation="freeze"),
]


@pytest.mark.parametrize("surface", ["proportional", "integral"])
def test_a_batch_of_laws_is_each_law_alone(surface):
    configs = [ControllerConfig(surface=surface, **m) for m in MEMBERS]
    floors, ceilings = [0.5 + 0.1 * i for i in range(5)], [3.0 + i for i in range(5)]
    laws = [
        AdaptiveSlidingLaw(c, BASIS, m_nominal=1.2, m_floor=f, m_ceiling=u)
        for c, f, u in zip(configs, floors, ceilings, strict=True)
    ]
    g = LawGains.stacked(configs, m_floor=floors, m_ceiling=ceilings)
    n = len(configs)
    w_f = np.stack([law.w_f for law in laws])
    w_m = np.stack([law.w_m for law in laws])
    w_f0, w_m0 = w_f.copy(), w_m.copy()
    integral_e, last_u, last_sat = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    rng = np.random.default_rng(3)
    dt = 0.01
    moved = clipped = 0
    for k in range(300):
        t = k * dt
        e = rng.normal(0.0, 0.5, size=(4, n))
        yd4 = rng.normal(0.0, 5.0, size=n)
        f_offset = rng.normal(0.0, 1.0, size=n)
        # The motor clips some steps (applied != commanded): the freeze rule must see it.
        u_applied = np.where(rng.random(n) < 0.2, 0.5 * last_u, last_u)
        adapt = rng.random(n) < 0.9
        b = BASIS.evaluate(t)
        step = law_kernel(
            g,
            w_f=w_f,
            w_m=w_m,
            w_f0=w_f0,
            w_m0=w_m0,
            integral_e=integral_e,
            frozen=frozen_by_saturation(g, u_applied, last_u, last_sat),
            e=e,
            yd4=yd4,
            b=b,
            bb=float(b @ b),
            dt=dt if k else 0.0,
            f_offset=f_offset,
            u_prev=u_applied,
            adapt=adapt,
        )
        for i, law in enumerate(laws):
            law.last_u = float(last_u[i])  # the batch's own history, so both see the same clipping
            out = law.commit(
                law.propose(
                    e[:, i],
                    float(yd4[i]),
                    t,
                    dt if k else 0.0,
                    f_offset=float(f_offset[i]),
                    u_applied=float(u_applied[i]),
                    adapt=bool(adapt[i]),
                )
            )
            got = (step.u[i], step.u_raw[i], step.s[i], step.ebar[i], step.f_hat[i], step.m_hat[i])
            want = (out.u, out.u_raw, out.s, out.ebar, out.f_hat, out.m_hat)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
            assert bool(step.saturated[i]) == out.saturated
            np.testing.assert_allclose(step.w_f[i], law.w_f, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(step.w_m[i], law.w_m, rtol=1e-12, atol=1e-12)
            assert math.isclose(step.integral_e[i], law.integral_e, rel_tol=1e-12, abs_tol=1e-12)
        moved += int(np.sum(np.isclose(step.m_hat, floors, rtol=1e-12) | np.isclose(step.m_hat, ceilings, rtol=1e-12)))
        clipped += int(np.sum(step.saturated))
        w_f, w_m, integral_e = step.w_f, step.w_m, step.integral_e
        last_u, last_sat = step.u, step.saturated
    # The test went through the projection and the clipping, not only the linear part of the law.
    assert clipped > 50 and moved > 0


def test_a_batch_of_bias_estimators_is_each_alone():
    gains, observers = np.array([0.0, 5.0, 20.0]), np.array([3.0, 6.0, 9.0])
    estimators = [
        AccelerationBiasEstimator(BASIS, gain=g, observer_gain=o) for g, o in zip(gains, observers, strict=True)
    ]
    rng = np.random.default_rng(4)
    w, xi, rate = np.zeros((3, BASIS.count)), np.zeros(3), np.zeros(3)
    for k in range(200):
        t, dt = k * 0.01, 0.01 if k else 0.0
        x2, z3 = rng.normal(size=3), rng.normal(size=3)
        b, d1, d2 = fourier_derivatives(BASIS, t)
        adapt = rng.random(3) < 0.8
        step = bias_kernel(
            gain=gains,
            observer_gain=observers,
            w=w,
            xi=x2 if k == 0 else xi,
            rate=rate,
            x2=x2,
            z3=z3,
            b=b,
            d1=d1,
            d2=d2,
            dt=dt,
            adapt=adapt,
        )
        for i, est in enumerate(estimators):
            one = est.propose(float(x2[i]), float(z3[i]), t, dt, adapt=bool(adapt[i]))
            est.commit(one)
            np.testing.assert_allclose(
                (step.delta3[i], step.delta4[i], step.delta5[i], step.xi[i]),
                (one.delta3, one.delta4, one.delta5, one.xi),
                rtol=1e-12,
                atol=1e-12,
            )
            np.testing.assert_allclose(step.w[i], one.w, rtol=1e-12, atol=1e-12)
        w, xi, rate = step.w, step.xi, step.rate
    assert np.any(w[2] != 0.0) and np.all(w[0] == 0.0)


def test_the_zero_leakage_target_is_left_out_only_while_it_is_the_laws_own():
    """With leakage, the law's own zero target (reset) skips w_f - w_f0 (w - 0 is w, bit for bit):
    the same bits as a fresh zero target that takes the subtraction; a replaced nonzero target is used."""
    config = ControllerConfig(lambda_=3.0, eta=5.0, gamma_f=2.0, gamma_m=0.05, adaptation_leakage=0.5)
    laws = [AdaptiveSlidingLaw(config, BASIS, m_nominal=1.2, m_floor=0.5) for _ in range(3)]
    laws[1].w_f0 = np.zeros(BASIS.count)  # another array: the subtraction runs
    laws[2].w_f0 = np.full(BASIS.count, 0.3)
    rng = np.random.default_rng(11)
    for k in range(200):
        e, yd4, dt = rng.normal(0.0, 0.5, size=4), float(rng.normal(0.0, 5.0)), 0.01 if k else 0.0
        outs = [law.step(e, yd4, k * 0.01, dt) for law in laws]
        assert outs[0] == outs[1]
    np.testing.assert_array_equal(laws[0].w_f, laws[1].w_f)
    assert np.all(np.isfinite(laws[2].w_f)) and not np.array_equal(laws[2].w_f, laws[0].w_f)
