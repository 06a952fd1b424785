"""The full rig offline: config/rig_1khz_model_error.yaml on a rig's clock, wire and friction.

The rig of the file (model error, load step) plus 0.5 count of angle noise, 50 us of stamp
jitter, 1 % of states lost and 0.03 N m of Coulomb friction on the motor; RMS of the true
link-angle error over [6, 8] s of 8 s and the share of clipped commands there, for three
controllers (the file's controller section, each with another nominal model):

- the shipped file: its nominal model, no friction in it;
- the identified model: ``fjr identify``'s functions on an excitation run of the same rig (the
  controller's ``control_mode: excitation`` defaults, the same clock, noise, delay and friction,
  the true plant before its load step, no state lost unless ``--excitation-loss``; the seed's own
  draws), its I, K, J, M g L and the four frictions as the nominal;
- the true model and frictions as nominal (what an identification that found the truth would give).

    .venv/bin/python bench/full_rig.py [SEED ...] [--cases NAME ...] [--excitation-loss P]
        [--params-file FILE.yaml ...] [--write-scenario FILE.yaml]

``--params-file``: fjr_controller values on top of the file's (as ``fjr tune --params-file``);
``--write-scenario``: write the full rig as a scenario file (for ``fjr tune``) and stop.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fjr_control.analysis.identify import IdentificationError, identify, offline_excitation_run
from fjr_control.closed_loop import run_closed_loop
from fjr_control.commands.identify import friction_parameters, nominal_parameters
from fjr_control.commands.tune import overlay
from fjr_control.core import ControllerConfig, PlantParameters
from fjr_control.core.friction import NominalFriction
from fjr_control.scenario import Scenario, load_scenario, read_document
from fjr_plant_sim.rig import RigConfig

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIO = CONFIG / "rig_1khz_model_error.yaml"
# The four shipped 1 kHz rig files, each on its own rig: what any change of their gains must keep.
FILES = ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml")
# The rig's clock, wire and friction on top of the file's sim section.
FULL_RIG = {"angle_noise_counts": 0.5, "stamp_jitter": 50e-6, "state_loss": 0.01, "motor_coulomb": 0.03}
TARGETS = {"shipped file": 2.5e-3, "identified model": 1.5e-3}  # rad, RMS over [6, 8] s


def write_scenario(path: Path) -> None:
    """The full rig as a scenario file: rig_1khz_model_error.yaml with ``FULL_RIG`` in its sim section."""
    document = read_document(SCENARIO)
    document["fjr_plant_sim"]["ros__parameters"].update(FULL_RIG)
    header = (
        f"# The full rig of bench/full_rig.py: {SCENARIO.name} with 0.5 count of angle noise, 50 us of\n"
        "# stamp jitter, 1 % of states lost and 0.03 N m of motor Coulomb friction.\n"
    )
    path.write_text(header + yaml.safe_dump(document, sort_keys=False))


def report(name: str, controller: ControllerConfig, rig: RigConfig) -> tuple[float, float]:
    result = run_closed_loop(controller, rig, duration=8.0)
    s = result.series
    window = (s["t"] >= 6.0) & (s["t"] <= 8.0)
    clipped = float(np.mean(s["u"][window] != s["u_raw"][window]))
    rms = float("inf") if result.diverged else result.rms("e", 6.0, 8.0)
    print(f"seed {rig.seed}, {name}: RMS e over [6, 8] s {rms:.4g} rad, clipped share {clipped:.4f}", flush=True)
    return rms, clipped


def identified_nominal(rig: RigConfig, *, state_loss: float) -> tuple[PlantParameters, NominalFriction] | None:
    """``fjr identify`` on an excitation run of ``rig`` without its loads: the nominal model and frictions.

    The excitation run loses ``state_loss`` of its states (the issue's identification rig has none).
    None (and the reason printed) if the run does not identify.
    """
    excitation = ControllerConfig(control_mode="excitation", effort_limit=rig.effort_limit)
    quiet = replace(rig, load_step_time=0.0, load_step_factor=1.0, state_loss=state_loss)
    started = time.perf_counter()
    try:
        result = identify(offline_excitation_run(excitation, quiet))
    except IdentificationError as exc:
        print(f"seed {rig.seed}, not identified ({time.perf_counter() - started:.0f} s): {exc}", flush=True)
        return None
    values = nominal_parameters(result)
    frictions = friction_parameters(result)
    truth = rig.plant
    errors = {
        "I": values["link_inertia"] / truth.link_inertia - 1.0,
        "K": values["stiffness"] / truth.stiffness - 1.0,
        "J": values["rotor_inertia"] / truth.rotor_inertia - 1.0,
        "MgL": result.mgl / (truth.mass * truth.gravity * truth.com_length) - 1.0,
        "c3": frictions["motor_coulomb"] / rig.motor_coulomb - 1.0,
    }
    print(
        f"seed {rig.seed}, identified ({time.perf_counter() - started:.0f} s): "
        + ", ".join(f"{k} {100 * v:+.2f} %" for k, v in errors.items())
        + f", b1 {frictions['link_friction']:.2e}, b3 {frictions['motor_friction']:.2e}, "
        f"c1 {frictions['link_coulomb']:.2e} N m, c3 {frictions['motor_coulomb']:.4f} N m",
        flush=True,
    )
    return PlantParameters(**values), NominalFriction(**frictions)


def load(path: Path, params_files: list[Path]) -> Scenario:
    """The scenario file ``path`` with each ``--params-file`` laid over it in turn (as ``fjr tune`` does)."""
    scenario = load_scenario(path)
    for params in params_files:
        scenario = overlay(scenario, params)
    return scenario


def full_rig(scenario: Scenario) -> RigConfig:
    return replace(scenario.rig, **FULL_RIG)  # type: ignore[arg-type]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seeds", nargs="*", type=int, default=[0, 1])
    parser.add_argument("--params-file", action="append", default=[], type=Path)
    parser.add_argument("--write-scenario", type=Path)
    parser.add_argument("--cases", nargs="+", default=["shipped file", "identified model", "true model"])
    parser.add_argument(
        "--excitation-loss", type=float, default=0.0, help="share of the excitation run's states lost (default 0)"
    )
    args = parser.parse_args()
    if args.write_scenario:
        write_scenario(args.write_scenario)
        return
    scenario = load(SCENARIO, args.params_file)
    rig = full_rig(scenario)
    true_friction = NominalFriction(
        link_friction=rig.link_friction, motor_friction=rig.motor_friction, motor_coulomb=rig.motor_coulomb
    )
    figures: dict[str, list[tuple[float, float]]] = {}
    for seed in args.seeds:
        seeded = replace(rig, seed=seed)
        cases: dict[str, Any] = {}
        if "shipped file" in args.cases:
            cases["shipped file"] = scenario.controller
        if "identified model" in args.cases:
            identified = identified_nominal(seeded, state_loss=args.excitation_loss)
            if identified is not None:
                nominal, friction = identified
                cases["identified model"] = replace(scenario.controller, nominal=nominal, friction=friction)
        if "true model" in args.cases:
            cases["true model and frictions"] = replace(scenario.controller, nominal=rig.plant, friction=true_friction)
        for name, controller in cases.items():
            figures.setdefault(name, []).append(report(name, controller, seeded))
    print(f"over seeds {args.seeds}:")
    for name, rows in figures.items():
        rms = np.array([r for r, _ in rows])
        target = f" (target < {TARGETS[name]:.2g})" if name in TARGETS else ""
        print(
            f"  {name}: RMS mean {rms.mean():.4g} [{rms.min():.4g}, {rms.max():.4g}] rad{target}, "
            f"worst clipped share {max(c for _, c in rows):.4f}"
        )


if __name__ == "__main__":
    main()
