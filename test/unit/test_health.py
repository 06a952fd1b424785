"""The health summary of fjr_control/core/health.py: the figures of one period and the WARN thresholds."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_control.core.health import (
    DEFLECTION_WARN,
    ESTIMATE_WARN,
    OK,
    SATURATED_WARN,
    STEP_TIME_WARN,
    WARN,
    HealthWindow,
    percentile,
)


def window(n=100, *, step_time=1e-4, period=1e-3, saturated=0, deflection=0.0):
    w = HealthWindow()
    for k in range(n):
        w.callback(step_time)
        w.stepped(stamp=k * period, saturated=k < saturated, deflection=deflection, s=-0.5 * k)
    return w


def summary(w, **kw):
    args = {"period": 1.0, "deflection_limit": 1.0, "estimates": {}, "ratios": {}, **kw}
    return w.summary(**args)


def test_the_figures_of_a_period():
    w = HealthWindow()
    for k in range(1, 101):  # 1 .. 100 ms
        w.callback(k * 1e-3)
        w.stepped(stamp=2e-3 * k, saturated=k % 4 == 0, deflection=(-1) ** k * k * 1e-3, s=float(-k))
    level, reasons, values = summary(w, period=0.5, estimates={"f_hat_rms": 3.0}, ratios={"w_f": 0.01})
    assert float(values["step_rate"]) == pytest.approx(200.0)  # 100 steps in 0.5 s
    # Linear-interpolation percentiles of 1 .. 100: p50 = 50.5, p99 = 99.01.
    assert float(values["step_time_p50_ms"]) == pytest.approx(50.5)
    assert float(values["step_time_p99_ms"]) == pytest.approx(99.01)
    assert float(values["state_period_ms"]) == pytest.approx(2.0)
    assert float(values["saturated_share"]) == pytest.approx(0.25)
    assert float(values["max_deflection"]) == pytest.approx(0.1)
    assert float(values["max_abs_s"]) == pytest.approx(100.0)
    assert values["f_hat_rms"] == "3" and values["w_f_of_bound"] == "0.01"
    assert level == WARN  # p99 99 ms > half the 2 ms period, a quarter saturated
    # The window starts again.
    level, reasons, values = summary(w)
    assert values["step_rate"] == "0" and level == OK and reasons == []


@pytest.mark.parametrize(
    ("build", "kw", "warn", "word"),
    [
        (dict(step_time=STEP_TIME_WARN * 1e-3 * 0.99), {}, False, "step time"),
        (dict(step_time=STEP_TIME_WARN * 1e-3 * 1.01), {}, True, "step time"),
        (dict(saturated=int(SATURATED_WARN * 100)), {}, False, "saturated"),
        (dict(saturated=int(SATURATED_WARN * 100) + 1), {}, True, "saturated"),
        (dict(deflection=DEFLECTION_WARN * 0.99), {}, False, "deflection"),
        (dict(deflection=DEFLECTION_WARN * 1.01), {}, True, "deflection"),
        ({}, {"ratios": {"w_f": ESTIMATE_WARN}}, False, "w_f"),
        ({}, {"ratios": {"w_f": ESTIMATE_WARN * 1.01}}, True, "w_f"),
        ({}, {"ratios": {"w_m": float("nan")}}, True, "w_m"),
    ],
)
def test_each_threshold(build, kw, warn, word):
    level, reasons, _ = summary(window(**build), **kw)
    assert (level == WARN) is warn
    assert any(word in r for r in reasons) is warn


@pytest.mark.parametrize("n", [1, 2, 3, 10, 999, 1000])
def test_percentile_is_numpys_linear_percentile(n):
    rng = np.random.default_rng(n)
    for data in (rng.exponential(1e-4, n), np.round(rng.normal(0.0, 1.0, n), 1)):  # ties in the second
        ordered = sorted(data.tolist())
        for q in (0.0, 0.01, 0.5, 0.99, 1.0):
            assert percentile(ordered, q) == pytest.approx(np.percentile(data, 100 * q), rel=1e-12, abs=1e-300)
