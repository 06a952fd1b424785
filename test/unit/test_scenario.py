"""Parameter files: the paper scenario, the specs, one-line errors."""

import math
from pathlib import Path

import pytest

from fjr_control.core import ScenarioError
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.parameters import CONTROLLER_SPECS, SIM_SPECS, controller_config
from fjr_control.scenario import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "config" / "paper.yaml"


def test_paper_yaml_holds_the_reports_values():
    scenario = load_scenario(PAPER)
    c = scenario.controller
    assert (c.lambda_, c.eta, c.basis_count, c.basis_type) == (700.0, 2000.0, 300, "fourier")
    assert c.reference_offset == pytest.approx(2 * math.pi) and c.reference_frequency == 5.0
    assert (c.pi_kp, c.pi_ki) == (2.0, 0.001)
    assert scenario.rig.initial_state == (0.0, 0.0, 0.0, 0.0) and scenario.duration == 4.0
    assert scenario.rig.plant.stiffness == 7.47 and c.nominal.rotor_inertia == 2.16e-3


def test_every_spec_has_a_description_and_a_valid_default():
    for spec in CONTROLLER_SPECS + SIM_SPECS:
        assert spec.description
        assert spec.check(spec.default) == spec.default


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"lambda": -1.0}, "lambda must be > 0"),
        ({"lambda": math.nan}, "lambda must be finite"),
        ({"eta": "fast"}, "eta must be of type float"),
        ({"basis_count": 0}, "basis_count must be >= 1"),
        ({"basis_count": 2.0}, "basis_count must be of type int"),
        ({"control_mode": "pid"}, "control_mode must be one of"),
        ({"m_hat_floor": 2.0, "m_hat_ceiling": 1.0}, "m_hat_ceiling must be >"),
        ({"lambdaa": 1.0}, "unknown parameters: lambdaa"),
    ],
)
def test_bad_controller_values_are_refused(values, message):
    with pytest.raises(InvalidArgumentError, match=message):
        controller_config(values)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: [1, 2", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("fjr_controller:\n  ros__parameters: {}\n", "no 'fjr_plant_sim: ros__parameters:' section"),
        ("fjr_controller:\n  ros__parameters: {eta: -1.0}\nfjr_plant_sim:\n  ros__parameters: {}\n", "eta must be > 0"),
    ],
)
def test_bad_scenario_files_give_one_line(tmp_path, text, message):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    assert "\n" not in str(info.value)


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario"):
        load_scenario(tmp_path / "absent.yaml")


@pytest.mark.parametrize("key", ["fjr_controller", "/fjr_controller", "/**"])
def test_a_params_file_on_top_is_read_by_the_scenario_reader_s_rules(tmp_path, key):
    # fjr tune --params-file reads its file as a scenario's controller section is read: the same keys.
    from fjr_control.commands.tune import overlay

    extra = tmp_path / "extra.yaml"
    extra.write_text(f"'{key}':\n  ros__parameters:\n    eta: 321.0\n")
    top = overlay(load_scenario(PAPER), extra)
    assert top.controller.eta == 321.0 and top.controller.lambda_ == 700.0


@pytest.mark.parametrize(
    ("text", "message"),
    [("a: [1, 2", "not valid YAML"), ("- 1\n", "expected a mapping"), ("other: {}\n", "no 'fjr_controller")],
)
def test_a_bad_params_file_on_top_gives_the_scenario_reader_s_one_line(tmp_path, text, message):
    from fjr_control.commands.tune import overlay

    extra = tmp_path / "extra.yaml"
    extra.write_text(text)
    with pytest.raises(ScenarioError, match=message) as info:
        overlay(load_scenario(PAPER), extra)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"m_hat_floor": 2.0, "m_hat_ceiling": 2.0}, "m_hat_ceiling must be > m_hat_floor"),
        ({"accel_bias_gain": 1.0, "basis_type": "legendre"}, "accel_bias_gain > 0 needs basis_type fourier"),
        ({"excitation_band_low": 5.0, "excitation_band_high": 5.0}, "band_high must be > excitation_band_low"),
    ],
)
def test_rules_across_parameters_are_checked_by_the_one_check(values, message):
    with pytest.raises(InvalidArgumentError, match=message) as info:
        controller_config(values)
    assert "\n" not in str(info.value)


def test_rules_across_parameters_pass_where_they_hold():
    c = controller_config({"m_hat_floor": 0.5, "m_hat_ceiling": 0.6, "accel_bias_gain": 0.0, "basis_type": "legendre"})
    assert (c.m_hat_floor, c.m_hat_ceiling, c.basis_type) == (0.5, 0.6, "legendre")


def test_the_specs_name_their_rules_across_parameters_by_ros_name():
    rules = {spec.name: [str(rule) for rule in spec.rules] for spec in CONTROLLER_SPECS + SIM_SPECS if spec.rules}
    assert rules == {
        "m_hat_ceiling": ["> m_hat_floor"],
        "accel_bias_gain": ["> 0 needs basis_type fourier"],
        "excitation_band_high": ["> excitation_band_low"],
        "angle_noise_counts": ["> 0 needs encoder_counts > 0"],
    }
