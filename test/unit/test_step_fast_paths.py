"""The step's fast paths give exactly what the full checks give.

- check_state's array is read-only and step() reuses its z and f: the step is bit for bit the
  step on an unchecked copy of the same state, and a config applied in between is not bypassed.
- EstimateBounds.check, its past and the batch's array test decide each bound as one (safety.within).
"""

import math

import numpy as np
import pytest

from fjr_control.core import ControllerConfig, FlexibleJointController
from fjr_control.core.errors import EstimateBoundError, ImplausibleStateError
from fjr_control.core.safety import EstimateBounds, squared_ratio, within


def outputs(controller, states, *, checked):
    out = []
    for k, x in enumerate(states):
        state = controller.check_state(x) if checked else np.array(x)
        o = controller.step(state, 1.0 + k * 1e-3, u_applied=0.1 * k)
        out.append((o.u, o.u_raw, o.s, o.f_hat, o.m_hat, *o.z, *o.e))
    return np.array(out)


@pytest.mark.parametrize("feedforward", [False, True])
@pytest.mark.parametrize("estimator", ["none", "kalman"])
def test_checked_and_unchecked_steps_are_identical(feedforward, estimator):
    rng = np.random.default_rng(3)
    states = [np.array([0.1, 0.2, 0.1, -0.3]) + 0.05 * rng.normal(size=4) for _ in range(40)]
    config = ControllerConfig(basis_count=31, model_feedforward=feedforward, state_estimator=estimator)
    a = outputs(FlexibleJointController(config), states, checked=True)
    b = outputs(FlexibleJointController(config), states, checked=False)
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)


def test_checked_state_is_read_only_and_a_new_config_is_checked_again():
    controller = FlexibleJointController(ControllerConfig(basis_count=31))
    x = controller.check_state(np.array([0.5, 0.0, 0.5, 0.0]))
    with pytest.raises(ValueError):
        x[0] = 99.0  # the checked array cannot change under step()
    # A tighter envelope applied between check and step: step checks again and refuses.
    controller.reconfigure(ControllerConfig(basis_count=31, position_limit=0.25))
    with pytest.raises(ImplausibleStateError):
        controller.step(x, 0.0)
    assert not controller.started


@pytest.fixture
def bounds():
    return EstimateBounds(f_rms=3.0, m_rms=2.0, integral_term=0.5, bias_rms=7.0, observer_velocity=11.0)


def bound_state(bounds, which, ratio):
    """A learnt state with ``which`` at ``ratio`` of its bound and the rest at 0.3 of theirs."""
    period = 1.7
    rng = np.random.default_rng(1)
    unit = rng.normal(size=31)
    unit /= np.linalg.norm(unit)
    root = math.sqrt(period)
    state = {
        "w_f": 0.3 * bounds.f_rms * root * unit,
        "w_m": 0.3 * bounds.m_rms * root * unit,
        "integral_term": 0.3 * bounds.integral_term,
        "period": period,
        "w_3": 0.3 * bounds.bias_rms * root * unit,
        "xi": -0.3 * bounds.observer_velocity,
    }
    scale = {"w_f": bounds.f_rms * root, "w_m": bounds.m_rms * root, "w_3": bounds.bias_rms * root}
    if which in scale:
        state[which] = ratio * scale[which] * unit
    elif which == "integral":
        state["integral_term"] = -ratio * bounds.integral_term
    else:
        state["xi"] = ratio * bounds.observer_velocity
    return state


@pytest.mark.parametrize("which", ["w_f", "w_m", "integral", "w_3", "xi"])
@pytest.mark.parametrize("ratio", [0.0, 0.5, 0.9985, 0.9995, 0.999999, 1.0, 1.000001, 1.5, math.inf, math.nan])
def test_the_bound_check_and_the_batch_decide_as_past_does(bounds, which, ratio):
    """check refuses exactly what past names; the batch's array test names the same; off the
    boundary that is the intended side. At exactly 1 rounding may go either way: only the
    agreement is asserted there (and the reported ratio is 1 to rounding)."""
    state = bound_state(bounds, which, ratio)
    past = bounds.past(**state)
    try:
        bounds.check(**state)
        passed = True
    except EstimateBoundError:
        passed = False
    assert passed == (not past)
    assert set(past) <= {which}
    # The batch's test (batch/loop.py): the same measures through within(), on a batch axis of 2.
    period = state["period"]
    w_f = np.stack([state["w_f"]] * 2)
    w_3 = np.stack([state["w_3"]] * 2)
    batch_within = (
        within(squared_ratio(np.einsum("ij,ij->i", w_f, w_f), bound=np.full(2, bounds.f_rms), period=period))
        & within(squared_ratio(np.full(2, state["w_m"] @ state["w_m"]), bound=bounds.m_rms, period=period))
        & within(np.abs(np.full(2, state["integral_term"])) / bounds.integral_term)
        & within(squared_ratio(np.einsum("ij,ij->i", w_3, w_3), bound=bounds.bias_rms, period=period))
        & within(np.abs(np.full(2, state["xi"])) / bounds.observer_velocity)
    )
    assert batch_within.tolist() == [passed, passed]
    if math.isfinite(ratio) and abs(ratio - 1.0) < 1e-9:
        assert bounds.ratios(**state)[which] == pytest.approx(1.0, rel=1e-12)
    else:
        assert passed == (ratio <= 1.0)


@pytest.mark.parametrize("count", [1, 2, 3, 15, 30, 301])
def test_the_step_s_basis_derivatives_are_the_bias_estimator_s_bit_for_bit(count):
    from fjr_control.core.basis import FourierBasis
    from fjr_control.core.bias import fourier_derivatives
    from fjr_control.core.controller import FourierDerivatives

    basis = FourierBasis(count=count, period=2.0 * math.pi / 5.0)
    fast = FourierDerivatives(basis)
    ts = np.random.default_rng(7).uniform(-3.0, 40.0, 200).tolist() + [0.0, basis.period, 1e-3 * 12345]
    seen = 0.0
    for t in ts:
        _, d1, d2 = fourier_derivatives(basis, t)
        got = fast.at(t, basis.evaluate(t))
        np.testing.assert_array_equal(got[0], d1)
        np.testing.assert_array_equal(got[1], d2)
        seen = max(seen, float(np.max(np.abs(d1))))
    assert (seen > 1.0) == (count > 1)  # derivatives were compared, not only zeros


def test_a_vector_dot_is_matmul_bit_for_bit():
    """The core's dots of two vectors use ndarray.dot, which numpy computes by the dtype's one dot
    function, as it does ``@``: the same bits, over sizes, magnitudes and strided views."""
    from fjr_control.core.law import row_dot
    from fjr_control.core.safety import squared_norm

    rng = np.random.default_rng(11)
    for n in [1, 2, 3, 4, 7, 15, 16, 31, 33, 300, 301]:
        for _ in range(40):
            w = rng.normal(size=2 * n) * 10.0 ** rng.uniform(-8.0, 8.0, size=2 * n)
            b = rng.normal(size=2 * n)
            for u, v in ((w[:n], b[:n]), (w[::2], b[1::2])):
                assert np.float64(row_dot(u, v)).tobytes() == np.float64(u @ v).tobytes()
                assert np.float64(squared_norm(u)).tobytes() == np.float64(u @ u).tobytes()


@pytest.mark.parametrize("lam", [0.5, 7.3, 40.0, 123.456])
def test_the_surfaces_on_their_coefficients_are_the_written_out_formulas_bit_for_bit(lam):
    """surface_terms on coefficients computed once is, to the bit, (9) and the integral surface as
    written out in lambda (Python evaluates 6.0 * lam**2 * e1 as (6.0 * lam**2) * e1)."""
    from fjr_control.core.surface import integral_terms, proportional_terms

    rng = np.random.default_rng(int(lam * 1000))
    for _ in range(300):
        e0, e1, e2, e3 = (rng.normal() * 10.0 ** rng.uniform(-6.0, 2.0) for _ in range(4))
        ie = rng.normal() * 1e-3
        s = e3 + 3.0 * lam * e2 + 3.0 * lam**2 * e1 + lam**3 * e0
        ebar = 3.0 * lam * e3 + 3.0 * lam**2 * e2 + lam**3 * e1
        assert proportional_terms([e0, e1, e2, e3], lam) == (s, ebar)
        s = e3 + 4.0 * lam * e2 + 6.0 * lam**2 * e1 + 4.0 * lam**3 * e0 + lam**4 * ie
        ebar = 4.0 * lam * e3 + 6.0 * lam**2 * e2 + 4.0 * lam**3 * e1 + lam**4 * e0
        assert integral_terms([e0, e1, e2, e3], ie, lam) == (s, ebar)
