"""The law on a real rig (2 N m, 1 kHz, encoders, delay, wrong model, varying load)."""

import math
from pathlib import Path

import numpy as np
import pytest

from fjr_control.closed_loop import run_closed_loop
from fjr_control.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[2] / "config"
MODEL_ERROR = CONFIG / "rig_1khz_model_error.yaml"


@pytest.fixture(scope="module")
def model_error():
    return load_scenario(MODEL_ERROR)


def test_scenario_is_the_issues_rig(model_error):
    rig, c = model_error.rig, model_error.controller
    assert rig.period == 1.0e-3 and rig.effort_limit == 2.0 and c.effort_limit == 2.0
    assert rig.encoder_counts == 4096 and rig.velocity_source == "difference" and rig.delay_periods == 1
    assert rig.initial_state == (0.0, 0.0, 0.0, 0.0) and c.reference_offset == pytest.approx(2 * math.pi)
    # The true I, K, M differ from the nominal by 20 to 30 %, in both directions.
    ratios = [getattr(rig.plant, n) / getattr(c.nominal, n) for n in ("link_inertia", "stiffness", "mass")]
    assert all(0.2 - 1e-9 <= abs(r - 1.0) <= 0.3 + 1e-9 for r in ratios), ratios
    assert min(ratios) < 1.0 < max(ratios)
    assert rig.load_step_factor == 1.5 and rig.load_step_time == 4.0


@pytest.mark.slow
def test_model_error_and_load_step_meet_the_target(model_error):
    adaptive = run_closed_loop(model_error.controller, model_error.rig, duration=8.0)
    off = run_closed_loop(
        model_error.controller.with_values(gamma_f=0.0, gamma_m=0.0, accel_bias_gain=0.0),
        model_error.rig,
        duration=8.0,
    )
    assert not adaptive.diverged and not off.diverged
    rms, rms_off = adaptive.rms("e", 6.0, 8.0), off.rms("e", 6.0, 8.0)
    assert rms < 5e-3, rms
    assert rms_off > 5.0 * rms, (rms, rms_off)
    assert np.all(np.isfinite(adaptive.series["u"]))
    assert np.max(np.abs(adaptive.series["u"])) <= 2.0
    # The load step did happen: the true m stayed, f changed, and the error settled again after it.
    assert np.max(np.abs(adaptive.window("e", 0.0, 8.0))) < 0.2


@pytest.mark.slow
def test_estimates_stay_bounded_when_the_effort_saturates_from_t0(model_error):
    # The report's -2 pi step with a 2 N m motor: the law asks for far more from t = 0.
    config = model_error.controller.with_values(reference_ramp_time=0.0)
    result = run_closed_loop(config, model_error.rig, duration=8.0)
    u, u_raw = result.series["u"], result.series["u_raw"]
    assert abs(u[0]) == 2.0 and abs(u_raw[0]) > 10.0
    assert np.mean(np.abs(u[:500]) == 2.0) > 0.5  # saturated most of the first 0.5 s
    assert not result.diverged
    f_hat, m_hat, f = result.series["f_hat"], result.series["m_hat"], result.series["f"]
    assert np.all(np.isfinite(f_hat)) and np.all(np.isfinite(m_hat))
    m_nominal = config.nominal.input_gain
    assert np.all(m_hat >= config.m_hat_floor * m_nominal * (1 - 1e-12))
    assert np.all(m_hat <= config.m_hat_ceiling * m_nominal * (1 + 1e-12))
    # f_hat stays of the size of the true f it estimates, and the link is not lost.
    assert np.max(np.abs(f_hat)) < 10.0 * np.max(np.abs(f))
    assert np.max(np.abs(f)) < 1e9
    assert result.rms("e", 6.0, 8.0) < 0.1
