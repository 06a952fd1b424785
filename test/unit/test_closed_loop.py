"""The report's experiment offline (section 4), and the controller wrapper."""

import math
from pathlib import Path

import numpy as np
import pytest

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import ControllerConfig, FlexibleJointController, InvalidArgumentError
from fjr_control.scenario import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "config" / "paper.yaml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


@pytest.mark.slow
def test_adaptive_law_tracks_the_reports_reference(paper):
    result = run_closed_loop(paper.controller, paper.rig, duration=4.0)
    assert not result.diverged
    assert result.rms("e", 1.0, 4.0) < 1e-3
    # Figure 3: converged within about 0.5 s.
    assert np.max(np.abs(result.window("e", 0.5, 4.0))) < 1e-2
    assert np.all(np.abs(result.series["u"]) <= paper.controller.effort_limit)


@pytest.mark.slow
def test_pi_baseline_swings_as_in_figure_6(paper):
    result = run_closed_loop(paper.controller.with_values(control_mode="pi"), paper.rig, duration=4.0)
    assert result.rms("e", 1.0, 4.0) > 1.0
    e = result.window("e", 0.0, 4.0)
    assert e.min() < -5.0 and e.max() > 1.0  # the report: about -7 .. 3 rad


def test_stamps_must_advance():
    controller = FlexibleJointController(ControllerConfig())
    controller.step(np.zeros(4), 10.0)
    out = controller.step(np.zeros(4), 10.001)
    assert out.t == pytest.approx(1e-3) and out.dt == pytest.approx(1e-3)
    for stamp in (10.001, 9.0, math.nan):
        with pytest.raises(InvalidArgumentError):
            controller.step(np.zeros(4), stamp)
    assert controller.step(np.zeros(4), 10.002).dt == pytest.approx(1e-3)


def test_reference_starts_at_the_first_state():
    controller = FlexibleJointController(ControllerConfig(reference_ramp_time=0.5))
    out = controller.step(np.array([0.3, 0.0, 0.3, 0.0]), 123.0)
    assert out.t == 0.0 and out.yd[0] == pytest.approx(0.3) and out.e[0] == 0.0
    np.testing.assert_array_equal(out.yd[1:], np.zeros(4))


def test_reconfigure_keeps_estimates_unless_the_basis_changes():
    controller = FlexibleJointController(ControllerConfig(gamma_f=10.0, basis_count=7))
    for k in range(5):
        controller.step(np.array([0.1, 0.0, 0.1, 0.0]), k * 1e-3)
    learnt = controller.law.w_f.copy()
    assert np.any(learnt != 0.0)
    controller.reconfigure(controller.config.with_values(eta=10.0, gamma_f=0.0))
    np.testing.assert_array_equal(controller.law.w_f, learnt)
    assert controller.law.gains.eta == 10.0
    controller.reconfigure(controller.config.with_values(basis_count=9))
    assert controller.law.w_f.shape == (9,) and not np.any(controller.law.w_f)
    with pytest.raises(InvalidArgumentError):
        controller.config.with_values(lambda_=-1.0)
    with pytest.raises(InvalidArgumentError):
        controller.config.with_values(no_such_gain=1.0)


def test_a_given_rig_is_run_as_given():
    """``rig=``: the run starts from that rig as it stands (here after the lockstep sim's preroll)."""
    from fjr_plant_sim.rig import SimulatedRig
    from fjr_plant_sim.sequencing import preroll

    scenario = load_scenario(PAPER.with_name("rig_1khz_model_error.yaml"))
    assert scenario.rig.delay_periods == 1
    fresh = run_closed_loop(scenario.controller, scenario.rig, duration=0.5)
    same = run_closed_loop(scenario.controller, scenario.rig, duration=0.5, rig=SimulatedRig(scenario.rig))
    for name in fresh.series:
        np.testing.assert_array_equal(same.series[name], fresh.series[name])
    rig = SimulatedRig(scenario.rig)
    assert preroll(rig) == 1
    started = run_closed_loop(scenario.controller, scenario.rig, duration=0.5, rig=rig)
    # The first state is the one measured at t = 0, the rig one period on, as fjr_plant_sim starts it.
    assert started.series["t"][0] == scenario.rig.period and fresh.series["t"][0] == 0.0
    assert not np.array_equal(started.series["u"], fresh.series["u"])
