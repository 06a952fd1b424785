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
