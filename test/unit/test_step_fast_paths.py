"""The step's fast paths give exactly what the full checks give (issue 12).

- check_state's array is read-only and step() reuses its z and f: the step is bit for bit the
  step on an unchecked copy of the same state, and a config applied in between is not bypassed.
- EstimateBounds.check's quick pass agrees with the exact ratios test on both sides of every bound.
"""

import math

import numpy as np
import pytest

from fjr_control.core import ControllerConfig, FlexibleJointController
from fjr_control.core.errors import EstimateBoundError, ImplausibleStateError
from fjr_control.core.safety import EstimateBounds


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


@pytest.mark.parametrize("which", ["w_f", "w_m", "integral", "w_3", "xi"])
@pytest.mark.parametrize("ratio", [0.0, 0.5, 0.9985, 0.9995, 0.999999, 1.0, 1.000001, 1.5, math.inf, math.nan])
def test_quick_bound_check_agrees_with_the_ratios(bounds, which, ratio):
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
    exact_ok = all(v <= 1.0 for v in bounds.ratios(**state).values())
    try:
        bounds.check(**state)
        passed = True
    except EstimateBoundError:
        passed = False
    assert passed == exact_ok
    assert passed == (ratio <= 1.0 or (which in scale and bounds.ratios(**state)[which] <= 1.0))
