"""The full rig offline: config/rig_1khz_model_error.yaml on a rig's clock, wire and friction.

The rig of the file (model error, load step) plus 0.5 count of angle noise, 50 us of stamp
jitter, 1 % of states lost and 0.03 N m of Coulomb friction on the motor; RMS of the true
link-angle error over [6, 8] s of 8 s and the share of clipped commands there, for the shipped
controller and for one whose nominal model is the true plant with its frictions (what an
identification that found the truth would give).

    .venv/bin/python bench/full_rig.py [SEED ...]
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.config import ControllerConfig
from fjr_control.core.friction import NominalFriction
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import RigConfig

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "rig_1khz_model_error.yaml"
MOTOR_COULOMB = 0.03  # N m


def report(name: str, controller: ControllerConfig, rig: RigConfig) -> None:
    result = run_closed_loop(controller, rig, duration=8.0)
    s = result.series
    window = (s["t"] >= 6.0) & (s["t"] <= 8.0)
    clipped = float(np.mean(s["u"][window] != s["u_raw"][window]))
    print(f"{name}: RMS e over [6, 8] s {result.rms('e', 6.0, 8.0):.4g} rad, clipped share {clipped:.4f}", flush=True)


def main() -> None:
    scenario = load_scenario(SCENARIO)
    rig = replace(
        scenario.rig, angle_noise_counts=0.5, stamp_jitter=50e-6, state_loss=0.01, motor_coulomb=MOTOR_COULOMB
    )
    friction = NominalFriction(
        link_friction=rig.link_friction, motor_friction=rig.motor_friction, motor_coulomb=MOTOR_COULOMB
    )
    true_nominal = replace(scenario.controller, nominal=rig.plant, friction=friction)
    for seed in [int(a) for a in sys.argv[1:]] or [0, 1]:
        report(f"seed {seed}, shipped file", scenario.controller, replace(rig, seed=seed))
        report(f"seed {seed}, true model and frictions as nominal", true_nominal, replace(rig, seed=seed))


if __name__ == "__main__":
    main()
