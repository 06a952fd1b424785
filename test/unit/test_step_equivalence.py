"""The fast step is the straightforward step, bit for bit, with every option.

``straightforward_step`` below is the controller's step as it was written before the fast step: each
layer checks its arguments, z and f by the numpy formulas of (7)-(8), yd as an array, the law by
its checked ``propose``/``commit``. Two controllers of the same configuration run the same closed
loop (the simulated rig, the second one's states fed from the first one's commands); every output
of every step must be equal to the bit.
"""

import math

import numpy as np
import pytest

from fjr_control.core import ControllerConfig, FlexibleJointController
from fjr_control.core.coordinates import coordinates_of, drift_of, drift_term, linearising_coordinates
from fjr_control.core.errors import EstimateBoundError, InvalidArgumentError
from fjr_control.core.surface import sliding_surface
from fjr_control.core.validation import finite_scalar, finite_vector
from fjr_plant_sim.rig import RigConfig, SimulatedRig


def straightforward_step(ctl, x, stamp, u_applied=None):
    """The step before the fast step, on the public pieces; returns the 23 numbers of its output."""
    c = ctl.config
    x = finite_vector("x", x, 4)
    ctl.envelope.check(x)
    z_measured = np.asarray(coordinates_of(x, c.nominal), dtype=np.float64)
    f_measured = float(drift_of(x, c.nominal))
    assert np.all(np.isfinite(z_measured)) and math.isfinite(f_measured)
    stamp = finite_scalar("stamp", stamp)
    if ctl.start_stamp is None:
        t, dt, reference = 0.0, 0.0, ctl._make_reference(float(x[0]))
    else:
        t = stamp - ctl.start_stamp
        dt, reference = t - ctl.last_t, ctl.reference
        assert dt > 0.0
    if u_applied is not None:
        u_applied = finite_scalar("u_applied", u_applied)
    yd = reference.derivatives(t)
    estimate = None
    if ctl.estimator is not None:
        d3 = float(ctl.bias.w @ ctl.law.basis.evaluate(t)) if ctl.bias is not None else 0.0
        estimate = ctl.estimator.propose(x, dt, u_applied=u_applied, link_accel_correction=d3)
        x = finite_vector("x_hat", estimate.x_hat, 4)
        z = linearising_coordinates(x, c.nominal)
    else:
        z = z_measured
    e = finite_vector("e", z - yd[:4], 4)
    if c.control_mode == "pi":
        s, ebar = sliding_surface(c.surface, e, ctl.law.integral_e, c.lambda_)
        pi_step = ctl.pi.propose(float(e[0]), dt)
        ctl._commit(stamp, t, reference)
        u = ctl.pi.commit(pi_step)
        if estimate is not None:
            ctl.estimator.commit(estimate, u_command=u)
        raw = ctl.pi.last_raw
        return [t, dt, *yd, *z, *e, s, ebar, math.nan, math.nan, u, raw, 0.0, u != raw]
    if c.control_mode == "excitation":
        ctl._commit(stamp, t, reference)
        ex = ctl.excitation_run.step(x, t)
        if estimate is not None:
            ctl.estimator.commit(estimate, u_command=ex.u)
        yd = np.array([ctl.excitation_run.start_angle, 0.0, 0.0, 0.0, 0.0])
        nan = math.nan
        return [t, dt, *yd, *z, *(z - yd[:4]), nan, nan, nan, nan, ex.u, ex.u_raw, 0.0, ex.saturated]
    f_offset = 0.0 if not c.model_feedforward else (f_measured if estimate is None else drift_term(x, c.nominal))
    bias_step = None
    if ctl.bias is not None and (c.accel_bias_gain > 0.0 or np.any(ctl.bias.w)):
        bias_step = ctl.bias.propose(float(x[1]), float(z[2]), t, dt, adapt=t >= ctl.hold_estimates_until)
        e = e.copy()
        e[2] -= bias_step.delta3
        e[3] -= bias_step.delta4
        f_offset -= bias_step.delta5
    law_step = ctl.law.propose(
        e, float(yd[4]), t, dt, f_offset=f_offset, u_applied=u_applied, adapt=t >= ctl.hold_estimates_until
    )
    ctl.bounds.check(
        w_f=law_step.w_f,
        w_m=law_step.w_m,
        integral_term=c.lambda_**4 * law_step.integral_e,
        period=ctl.law.basis.period,
        w_3=None if bias_step is None else bias_step.w,
        xi=None if bias_step is None else bias_step.xi,
    )
    ctl._commit(stamp, t, reference)
    if bias_step is not None:
        ctl.bias.commit(bias_step)
    out = ctl.law.commit(law_step)
    if estimate is not None:
        ctl.estimator.commit(estimate, u_command=out.u)
    return [t, dt, *yd, *z, *e, out.s, out.ebar, out.f_hat, out.m_hat, out.u, out.u_raw, out.u_robust, out.saturated]


OPTIONS = {
    "report": {},
    "300 terms": {"basis_count": 300, "gamma_f": 1e3, "gamma_m": 1e-9},
    "even count": {"basis_count": 30},
    "integral surface": {"surface": "integral", "basis_count": 41},
    "feedforward": {"model_feedforward": True},
    "bias estimator": {"accel_bias_gain": 1e-3, "basis_count": 21},
    "kalman, bias, feedforward": {
        "state_estimator": "kalman",
        "accel_bias_gain": 1e-3,
        "model_feedforward": True,
        "basis_count": 21,
    },
    "pi": {"control_mode": "pi"},
    "excitation": {"control_mode": "excitation"},
    "legendre": {"basis_type": "legendre", "basis_count": 12},
    "rig options, clipped": {
        "adaptation_dead_zone": 1.0,
        "adaptation_leakage": 0.5,
        "adaptation_normalisation": 100.0,
        "adaptation_on_saturation": "freeze",
        "effort_limit": 0.3,
    },
    "m_hat projection": {"m_hat_floor": 0.9, "m_hat_ceiling": 1.1, "gamma_m": 1e-3},
    "smooth start": {"reference_ramp_time": 0.05},
}


# The Kalman case discretises its model at every one of its 1500 steps (its 0.1 ms rig is not the
# estimator's period): seconds, so slow.
KALMAN = "kalman, bias, feedforward"


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n == KALMAN else n for n in [*OPTIONS, "learnt w_3, gain 0"]]
)
def test_the_fast_step_is_the_straightforward_step_bit_for_bit(name):
    config = ControllerConfig(**OPTIONS.get(name, {"basis_count": 21}))
    fast, plain = FlexibleJointController(config), FlexibleJointController(config)
    if name == "learnt w_3, gain 0":  # a warm start's w_3 with adaptation off: the bias path still runs
        w_3 = 1e-3 * np.random.default_rng(2).normal(size=21)
        fast.bias.w, plain.bias.w = w_3.copy(), w_3.copy()
    rig = SimulatedRig(RigConfig(period=1e-4, noise_std=1e-4))
    saturated = 0
    for k in range(1500):
        x = rig.measure()
        stamp = 2.0 + rig.measurement_time
        u_applied = rig.applied_effort if k else None
        # Both entries of the fast path: a state check_state returned (the node's), and a raw array.
        o = fast.step(fast.check_state(x) if k % 2 else x.copy(), stamp, u_applied=u_applied)
        expected = straightforward_step(plain, x.copy(), stamp, u_applied)
        got = [o.t, o.dt, *o.yd, *o.z, *o.e, o.s, o.ebar, o.f_hat, o.m_hat, o.u, o.u_raw, o.u_robust, o.saturated]
        np.testing.assert_array_equal(np.array(got, dtype=float), np.array(expected, dtype=float), err_msg=f"step {k}")
        saturated += bool(o.saturated)
        rig.advance(o.u)
    assert fast.last_t == plain.last_t and abs(o.u) > 0.0  # it ran and commanded something
    np.testing.assert_array_equal(fast.law.w_f, plain.law.w_f)
    np.testing.assert_array_equal(fast.law.w_m, plain.law.w_m)
    if name == "rig options, clipped":
        assert saturated > 0  # the freeze rule was exercised


def test_a_refused_state_is_refused_by_both():
    for bad in ([math.nan, 0.0, 0.0, 0.0], [1e9, 0.0, 1e9, 0.0], [0.0, 0.0, 0.0, math.inf]):
        controller = FlexibleJointController(ControllerConfig(basis_count=5))
        with pytest.raises(InvalidArgumentError):
            controller.step(np.array(bad), 0.0)
        assert not controller.started


def test_an_estimate_past_its_bound_restarts_the_controller():
    controller = FlexibleJointController(ControllerConfig(basis_count=5, gamma_f=1e30))
    controller.step(np.array([0.0, 0.0, 0.0, 0.0]), 0.0)
    with pytest.raises(EstimateBoundError):
        for k in range(1, 100):
            controller.step(np.array([0.5, 0.0, 0.5, 0.0]), k * 1e-4)
    assert not controller.started


def test_clip_on_floats_is_the_builtins_to_the_sign_of_zero():
    """law.clip writes max(low, min(high, v)) out with comparisons (the fast step): the same result for
    every triple of special values, NaN and signed zeros in any place."""
    import itertools

    from fjr_control.core.law import clip

    values = [-math.inf, -2.0, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 2.0, math.inf, math.nan]
    for v, low, high in itertools.product(values, repeat=3):
        expected, got = max(low, min(high, v)), clip(v, low, high)
        if math.isnan(expected):
            assert math.isnan(got), (v, low, high)
        else:
            assert got == expected and math.copysign(1.0, got) == math.copysign(1.0, expected), (v, low, high, got)
