"""Warm start (core/warmstart.py): the learnt state to a file and back, refusals, and what it buys.

No ROS here; the node's use of it is in test_lifecycle.py.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import warmstart
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import EstimatesFileError
from fjr_control.scenario import load_scenario

SCENARIO = "config/rig_1khz_model_error.yaml"
# The same scenario with its hand-tuned controller (test/fixtures/handtuned): what a warm start buys
# was measured there. With fjr tune's gains the cold run is better and the gain smaller (doc/tuning.md).
HANDTUNED = "test/fixtures/handtuned/rig_1khz_model_error.yaml"


def taught(config: ControllerConfig, duration: float = 0.3) -> FlexibleJointController:
    """A controller that has learnt something: ``duration`` s of the scenario's closed loop."""
    controller = FlexibleJointController(config)
    run_closed_loop(config, load_scenario(SCENARIO).rig, duration=duration, controller=controller)
    return controller


@pytest.fixture(name="config")
def config_fixture() -> ControllerConfig:
    return load_scenario(SCENARIO).controller


def test_round_trip_is_exact_and_the_next_step_matches_the_controller_that_learnt(config, tmp_path):
    source = taught(config)
    assert np.any(source.law.w_f != 0.0) and np.any(source.bias.w != 0.0) and source.law.integral_e != 0.0
    path = tmp_path / "learnt.json"
    warmstart.save(path, warmstart.capture(source))
    state = warmstart.load(path)
    assert np.array_equal(state.w_f, source.law.w_f) and np.array_equal(state.w_m, source.law.w_m)
    assert np.array_equal(state.w_3, source.bias.w) and state.integral_e == source.law.integral_e
    assert state.xi == source.bias.xi and state.config["nominal"]["stiffness"] == config.nominal.stiffness
    # Restored, a controller holds the weights over the smooth start (t < reference_ramp_time).
    warm = FlexibleJointController(config)
    assert warmstart.restore(warm, state) == []
    assert np.array_equal(warm.law.w_f, source.law.w_f) and warm.law.integral_e == source.law.integral_e
    held, later = [], []

    def snapshot(k, steps):  # 1 kHz: step k is t = k ms
        (held if k < 1000 * config.reference_ramp_time else later).append((warm.law.w_f.copy(), warm.bias.w.copy()))

    run_closed_loop(config, load_scenario(SCENARIO).rig, duration=1.2, controller=warm, on_step=snapshot)
    assert len(held) == 1000
    assert all(np.array_equal(w_f, source.law.w_f) and np.array_equal(w_3, source.bias.w) for w_f, w_3 in held)
    assert not np.array_equal(later[-1][0], source.law.w_f)  # after the smooth start it learns again
    assert not np.array_equal(later[-1][1], source.bias.w)


def test_a_save_replaces_the_file_whole_and_leaves_no_temporary(config, tmp_path):
    path = tmp_path / "learnt.json"
    warmstart.save(path, warmstart.capture(taught(config, 0.1)))
    second = warmstart.capture(taught(config, 0.2))
    warmstart.save(path, second)
    assert np.array_equal(warmstart.load(path).w_f, second.w_f)
    assert sorted(os.listdir(tmp_path)) == ["learnt.json"]


def test_a_failed_save_keeps_the_old_file(config, tmp_path, monkeypatch):
    path = tmp_path / "learnt.json"
    first = warmstart.capture(taught(config, 0.1))
    warmstart.save(path, first)

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(warmstart.os, "fsync", full_disk)  # the write fails before the replace
    with pytest.raises(EstimatesFileError, match=r"cannot write .*No space left"):
        warmstart.save(path, warmstart.capture(taught(config, 0.2)))
    assert np.array_equal(warmstart.load(path).w_f, first.w_f)
    assert sorted(os.listdir(tmp_path)) == ["learnt.json"]  # the temporary file is gone


def corruptions(text: str) -> list[tuple[str, str]]:
    document = json.loads(text)

    def changed(**fields):
        return json.dumps({**document, **fields})

    return [
        ("empty", ""),
        ("truncated", text[: len(text) // 2]),
        ("not JSON", "\x00\x01garbage"),
        ("a list", "[1, 2, 3]"),
        ("another format", changed(format="something else")),
        ("another version", changed(version=99)),
        ("no w_f", json.dumps({k: v for k, v in document.items() if k != "w_f"})),
        ("NaN weight", changed(w_f=[float("nan")] * len(document["w_f"]))),
        ("string weight", changed(w_m=["a"] * len(document["w_m"]))),
        ("short w_m", changed(w_m=document["w_m"][:-1])),
        ("boolean integral", changed(integral_e=True)),
        ("no nominal", changed(config={k: v for k, v in document["config"].items() if k != "nominal"})),
    ]


@pytest.mark.parametrize("index", range(12))
def test_a_corrupt_file_is_refused_with_one_line(config, tmp_path, index):
    path = tmp_path / "learnt.json"
    warmstart.save(path, warmstart.capture(taught(config, 0.1)))
    what, text = corruptions(path.read_text())[index]
    path.write_text(text)
    with pytest.raises(EstimatesFileError) as info:
        warmstart.load(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value), what


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"basis_count": 29}, "basis_count"),
        ({"basis_period": 1.0}, "basis_period"),
        ({"basis_type": "legendre", "accel_bias_gain": 0.0}, "basis_type"),
        ({"model_feedforward": False}, "model_feedforward"),
        ({"surface": "proportional"}, "surface"),
    ],
)
def test_an_incompatible_file_is_refused_and_the_controller_is_unchanged(config, change, reason):
    state = warmstart.capture(taught(config, 0.1))
    other = FlexibleJointController(replace(config, **change))
    before = (other.law.w_f.copy(), other.law.w_m.copy())
    with pytest.raises(EstimatesFileError, match=reason):
        warmstart.restore(other, state)
    assert np.array_equal(other.law.w_f, before[0]) and np.array_equal(other.law.w_m, before[1])
    assert other.hold_estimates_until == 0.0


def test_another_nominal_model_is_refused_other_gains_are_named(config):
    state = warmstart.capture(taught(config, 0.1))
    heavier = replace(config, nominal=replace(config.nominal, mass=0.3))
    with pytest.raises(EstimatesFileError, match=r"nominal model .*mass"):
        warmstart.restore(FlexibleJointController(heavier), state)
    assert warmstart.restore(FlexibleJointController(replace(config, eta=50.0, gamma_f=10.0)), state) == [
        "eta",
        "gamma_f",
    ]


def test_estimates_past_the_safety_bounds_are_refused(config):
    state = warmstart.capture(taught(config, 0.1))
    huge = replace(state, w_f=state.w_f + 1e30)
    with pytest.raises(EstimatesFileError, match="w_f"):
        warmstart.restore(FlexibleJointController(config), huge)


@pytest.mark.slow
def test_warm_start_cuts_the_early_error_on_the_model_error_rig():
    """Offline closed loop on the scenario of the DDS figure, hand-tuned gains: learnt over 4 s (before its
    load step), a warm-started run's RMS error over [1, 2] s is at most 1/4 of a cold run's (measured 0.19)."""
    scenario = load_scenario(HANDTUNED)
    teacher = FlexibleJointController(scenario.controller)
    run_closed_loop(scenario.controller, scenario.rig, duration=4.0, controller=teacher)
    cold = run_closed_loop(scenario.controller, scenario.rig, duration=2.0)
    warm_controller = FlexibleJointController(scenario.controller)
    warmstart.restore(warm_controller, warmstart.capture(teacher))
    warm = run_closed_loop(scenario.controller, scenario.rig, duration=2.0, controller=warm_controller)
    assert not (cold.diverged or warm.diverged)
    assert warm.rms("e", 1.0, 2.0) <= 0.25 * cold.rms("e", 1.0, 2.0)
