"""control_mode excitation (core/excitation.py): the sweep, its limits, the envelope, the end of the run."""

import math
from dataclasses import replace

import numpy as np
import pytest

from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.excitation import ExcitationRun, ExcitationSettings, chirp
from fjr_control.core.plant import PlantParameters
from fjr_control.parameters import controller_config
from fjr_plant_sim.rig import RigConfig, SimulatedRig

NOMINAL = PlantParameters()
INERTIA = NOMINAL.link_inertia + NOMINAL.rotor_inertia
RIG_1KHZ = RigConfig(
    period=1e-3, effort_limit=2.0, encoder_counts=4096, velocity_source="difference", delay_periods=1, noise_std=5e-4
)


@pytest.mark.slow  # a whole default sweep, sample by sample
def test_the_sweep_has_the_log_chirp_frequency_and_stays_within_its_amplitude():
    s = ExcitationSettings(amplitude=0.7, band_low=1.0, band_high=64.0, duration=12.0)
    t = np.arange(0.0, 12.0, 1e-5)
    u = np.array([chirp(tk, s, INERTIA)[0] for tk in t])
    assert np.max(np.abs(u)) <= 0.7 + 1e-12
    # Zero crossings between 6 and 9 s count the phase advance: 2 * integral of f dt.
    window = (t >= 6.0) & (t < 9.0)
    crossings = np.count_nonzero(np.diff(np.sign(u[window])) != 0)
    r = 64.0
    expected = 2.0 * 1.0 * 12.0 / math.log(r) * (r ** (9.0 / 12.0) - r ** (6.0 / 12.0))
    assert abs(crossings - expected) <= 2
    # The frequency it reports is f0 r^(t/D), and the taper makes both ends start and stop at zero torque.
    assert chirp(6.0, s, INERTIA)[1] == pytest.approx(8.0)
    assert chirp(0.0, s, INERTIA)[0] == 0.0 and abs(chirp(12.0, s, INERTIA)[0]) < 1e-12
    assert chirp(12.1, s, INERTIA) == (0.0, pytest.approx(math.nan, nan_ok=True))


def test_the_slow_part_of_the_sweep_is_scaled_to_the_target_excursion():
    s = ExcitationSettings(amplitude=1.0, band_low=0.5, band_high=80.0, duration=20.0, angle=0.2)
    # Where (I + J) (2 pi f)^2 angle < amplitude the envelope of the sweep is that rigid-body torque.
    t = np.linspace(2.0, 3.0, 200_001)
    values = [chirp(tk, s, INERTIA) for tk in t]
    peak = max(abs(v[0]) for v in values)
    f_end = values[-1][1]
    assert peak <= INERTIA * (2 * math.pi * f_end) ** 2 * 0.2 * (1 + 1e-9)
    assert peak > 0.9 * INERTIA * (2 * math.pi * values[0][1]) ** 2 * 0.2


def test_leaving_the_envelope_ends_the_run_with_zero_effort_for_good():
    run = ExcitationRun(ExcitationSettings(deflection_limit=0.1), NOMINAL, effort_limit=2.0)
    x = np.zeros(4)
    assert run.step(x, 0.0).state == "running"
    out = run.step(np.array([0.05, 0.0, -0.06, 0.0]), 1.0)  # deflection 0.11 rad
    assert (out.u, out.state) == (0.0, "stopped") and "deflection" in run.reason
    for k in range(10):  # back inside the envelope: still nothing
        assert run.step(x, 1.0 + 0.1 * k).u == 0.0
    for bad, limit in (([2.0, 0, 2.0, 0], "link angle"), ([0, 0, 0, 150.0], "velocity")):
        run = ExcitationRun(ExcitationSettings(), NOMINAL, effort_limit=2.0)
        run.step(np.zeros(4), 0.0)
        assert run.step(np.array(bad), 0.5).u == 0.0 and limit in run.reason


def test_after_the_duration_zero_effort_and_within_the_limit_always():
    s = ExcitationSettings(amplitude=5.0, duration=2.0, band_low=5.0, band_high=10.0)
    run = ExcitationRun(s, NOMINAL, effort_limit=0.3)
    u = [run.step(np.zeros(4), k * 1e-3) for k in range(2500)]
    assert max(abs(o.u) for o in u) == pytest.approx(0.3)
    assert all(abs(o.u) <= 0.3 for o in u) and any(o.saturated for o in u)
    assert all(o.u == 0.0 and o.state == "done" for o in u[2001:])


def test_the_hold_balances_gravity_at_the_start_and_adds_stiffness_where_gravity_removes_it():
    s = ExcitationSettings(hold_bandwidth=3.0)
    mgl = NOMINAL.mass * NOMINAL.gravity * NOMINAL.com_length
    for start, gravity_stiffness in ((0.0, mgl), (math.pi / 2, 0.0), (math.pi, -mgl)):
        run = ExcitationRun(s, NOMINAL, effort_limit=2.0)
        x0 = np.array([start, 0.0, start, 0.0])
        run.step(x0, 0.0)
        # At rest at the start angle the torque (chirp zero at t = 0) holds the link against gravity.
        assert run.step(x0, 0.0).u == pytest.approx(mgl * math.sin(start), abs=1e-12)
        # Static stiffness about the start: hold (motor angle moved by d) plus gravity stays >= (I + J) w_h^2.
        d = 1e-4
        run2 = ExcitationRun(s, NOMINAL, effort_limit=2.0)
        run2.step(x0, 0.0)
        hold = -(run2.step(x0 + np.array([d, 0.0, d, 0.0]), 0.0).u - mgl * math.sin(start)) / d
        assert hold + gravity_stiffness >= INERTIA * 9.0 * (1 - 1e-6)


def test_the_controller_runs_the_excitation_and_the_parameters_reach_it():
    config = controller_config(
        {"control_mode": "excitation", "effort_limit": 2.0, "excitation_amplitude": 0.4, "excitation_duration": 5.0}
    )
    assert config.excitation == ExcitationSettings(amplitude=0.4, duration=5.0)
    controller = FlexibleJointController(config)
    reference = ExcitationRun(config.excitation, config.nominal, effort_limit=2.0)
    rng = np.random.default_rng(1)
    for k in range(300):
        x = rng.normal(0.0, 0.01, 4)
        out = controller.step(x, 10.0 + k * 1e-3)
        assert out.t == pytest.approx(k * 1e-3) and out.u == reference.step(x, out.t).u
        assert math.isnan(out.f_hat) and out.yd[0] == controller.excitation_run.start_angle
    # A parameter change applies at once but never revives a run the envelope stopped.
    controller.step(np.array([0.0, 0.0, 0.5, 0.0]), 10.5)  # deflection 0.5 rad: out
    assert controller.excitation_run.state == "stopped"
    controller.reconfigure(replace(config, excitation=replace(config.excitation, deflection_limit=1.0, amplitude=0.3)))
    assert controller.excitation_run.settings.amplitude == 0.3
    assert controller.step(np.zeros(4), 10.6).u == 0.0 and controller.excitation_run.state == "stopped"
    controller.restart()  # a restart (arming, a time jump) starts a new run
    assert controller.excitation_run.start_angle is None


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"excitation_band_low": 10.0, "excitation_band_high": 5.0}, "band_high must be > excitation_band_low"),
        ({"excitation_amplitude": 0.0}, "excitation_amplitude must be > 0"),
        ({"excitation_deflection_limit": math.nan}, "excitation_deflection_limit must be finite"),
    ],
)
def test_bad_excitation_settings_are_refused(values, message):
    with pytest.raises(InvalidArgumentError, match=message):
        controller_config({"control_mode": "excitation", **values})


@pytest.mark.slow
def test_the_defaults_give_a_complete_run_at_2_nm_within_30_s():
    config = ControllerConfig(control_mode="excitation", effort_limit=2.0)
    assert config.excitation.duration + 1.0 <= 30.0
    for factors in ({}, {"link_inertia": 0.7, "stiffness": 0.7, "rotor_inertia": 1.2}):
        rig = SimulatedRig(RigConfig(**{**RIG_1KHZ.__dict__, "plant": NOMINAL.scaled(**factors)}))
        controller = FlexibleJointController(config)
        steps = round((config.excitation.duration + 1.0) / 1e-3)
        u, x = np.empty(steps), np.empty((steps, 4))
        for k in range(steps):
            out = controller.step(rig.measure(), rig.measurement_time)
            u[k], x[k] = out.u, rig.x
            assert not out.saturated
            rig.advance(out.u)
        run = controller.excitation_run
        assert run.state == "done", run.reason  # the envelope was never left
        assert np.max(np.abs(u)) <= 2.0
        t = np.arange(steps) * 1e-3
        assert np.all(u[t > config.excitation.duration + 2e-3] == 0.0)  # zero effort after the run
        # The true motion stayed inside the envelope with margin, and the spring mode was excited.
        s = config.excitation
        assert np.max(np.abs(x[:, 0] - x[0, 0])) < 0.5 * s.angle_limit
        assert np.max(np.abs(x[:, [1, 3]])) < 0.6 * s.velocity_limit
        assert 0.05 < np.max(np.abs(x[:, 0] - x[:, 2])) < 0.8 * s.deflection_limit
