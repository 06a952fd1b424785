"""Accuracy of ``fjr identify`` on the simulated rig: the table of doc/identification.md.

For each true parameter set (away from the defaults the controller's nominal
model starts from) and each seed: an offline excitation run with the
controller's defaults at a 2 N m limit (core/excitation.py) against the
simulated rig with 4096-count encoders, differenced velocities, one period
of delay and Gaussian measurement noise; then the identification
(analysis/identify.py). Prints each parameter's error against the truth
and its reported std. The last set is a rig's clock and friction: 50 us of
stamp jitter, 0.5 count of angle noise before quantisation and 0.02 N m of
Coulomb friction on the motor.

Then the rig_1khz scenario (config/rig_1khz.yaml) against the true rig with
three nominal models: the exact one, the identified ones (one per seed) and
the defaults (the guess before identification): RMS of the true link-angle
error over the last 2 s of the 8 s run. That RMS is a chaotic function of
the model (quantised angles, a clipped command): nominal models 1e-6 off
the exact one already spread it by up to +-11 % about their mean (and the
exact model itself may lie outside that spread). So the exact model's figure
is the mean over ``EXACT_DRAWS`` models within 1e-6 of it (with min-max),
and the ratio compares the mean of the identified models' runs with that.

    .venv/bin/python bench/identify.py [--seeds N] [--sets NAME ...]
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.analysis.identify import PARAMETERS, identify, offline_excitation_run
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import ControllerConfig, PlantParameters
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import RigConfig

CONFIG = Path(__file__).resolve().parents[1] / "config"
DEFAULT = PlantParameters()
NOISE_STD = 5e-4  # rad: a third of an encoder count (2 pi / 4096 = 1.53e-3 rad)
# name -> (plant factors on the defaults, link friction, motor friction, other rig settings)
RIG_CLOCK = {"stamp_jitter": 50e-6, "angle_noise_counts": 0.5, "noise_std": 0.0, "motor_coulomb": 0.02}
TRUTHS: dict[str, tuple[dict[str, float], float, float, dict[str, float]]] = {
    "I+30 K-30 J+20 M*1.5": ({"link_inertia": 1.3, "stiffness": 0.7, "rotor_inertia": 1.2, "mass": 1.5}, 0, 0, {}),
    "I-30 K+30 J-20 M*1.5": ({"link_inertia": 0.7, "stiffness": 1.3, "rotor_inertia": 0.8, "mass": 1.5}, 0, 0, {}),
    "I+30 K+30 J-20 M*0.7": ({"link_inertia": 1.3, "stiffness": 1.3, "rotor_inertia": 0.8, "mass": 0.7}, 0, 0, {}),
    "I-30 K-30 J+20 M*1.5 +friction": (
        {"link_inertia": 0.7, "stiffness": 0.7, "rotor_inertia": 1.2, "mass": 1.5},
        2e-5,
        2e-3,
        {},
    ),
    "I*1.22 K*0.83 J*1.1 M*1.4 +jitter +Coulomb": (
        {"link_inertia": 1.22, "stiffness": 0.83, "rotor_inertia": 1.1, "mass": 1.4},
        0.0,
        0.0,
        RIG_CLOCK,
    ),
}
EXACT_DRAWS = 5
SHORT = {"link_inertia": "I", "stiffness": "K", "rotor_inertia": "J", "mgl": "MgL"}


def truth_values(plant: PlantParameters, b1: float, b3: float, extra: dict[str, float]) -> dict[str, float]:
    return {
        "link_coulomb": extra.get("link_coulomb", 0.0),
        "motor_coulomb": extra.get("motor_coulomb", 0.0),
        "link_inertia": plant.link_inertia,
        "stiffness": plant.stiffness,
        "rotor_inertia": plant.rotor_inertia,
        "mgl": plant.mass * plant.gravity * plant.com_length,
        "link_friction": b1,
        "motor_friction": b3,
    }


def rig_for(plant: PlantParameters, b1: float, b3: float, seed: int, extra: dict[str, float]) -> RigConfig:
    settings: dict[str, float] = {"noise_std": NOISE_STD} | extra
    return RigConfig(
        period=1e-3,
        plant=plant,
        effort_limit=2.0,
        encoder_counts=4096,
        velocity_source="difference",
        delay_periods=1,
        seed=seed,
        link_friction=b1,
        motor_friction=b3,
        **settings,  # type: ignore[arg-type]
    )


def nominal_from(values: dict[str, float]) -> PlantParameters:
    return PlantParameters(
        link_inertia=values["link_inertia"],
        stiffness=values["stiffness"],
        rotor_inertia=values["rotor_inertia"],
        mass=values["mgl"] / (DEFAULT.gravity * DEFAULT.com_length),
    )


def rig_rms(nominal: PlantParameters, rig: RigConfig) -> float:
    """RMS true link-angle error over [6, 8] s of rig_1khz with this nominal model against this rig."""
    scenario = load_scenario(CONFIG / "rig_1khz.yaml")
    sim = replace(
        scenario.rig,
        plant=rig.plant,
        link_friction=rig.link_friction,
        motor_friction=rig.motor_friction,
        link_coulomb=rig.link_coulomb,
        motor_coulomb=rig.motor_coulomb,
    )
    result = run_closed_loop(replace(scenario.controller, nominal=nominal), sim, duration=8.0)
    return math.inf if result.diverged else result.rms("e", 6.0, 8.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--sets", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    parser.add_argument("--no-rms", action="store_true", help="skip the rig_1khz runs")
    args = parser.parse_args()
    controller = ControllerConfig(control_mode="excitation", effort_limit=2.0)  # nominal = the defaults
    worst = 0.0
    coulomb: list[float] = []
    print(f"noise_std {NOISE_STD:g} rad, 4096 counts, differenced velocities, 1 period delay, 2 N m limit")
    header = "".join(f"{SHORT[n]:>17}" for n in PARAMETERS[:4])
    print(
        f"{'true set':<32}{'seed':>5}{header}{'b1 (std)':>20}{'b3 (std)':>20}{'c1 (std)':>20}{'c3 (std)':>20}"
        f"{'delay':>6}{'time':>7}"
    )
    rms_rows = []
    for name in args.sets:
        factors, b1, b3, extra = TRUTHS[name]
        plant = DEFAULT.scaled(**factors)
        truth = truth_values(plant, b1, b3, extra)
        for seed in range(args.seeds):
            rig = rig_for(plant, b1, b3, seed, extra)
            started = time.perf_counter()
            samples = offline_excitation_run(controller, rig)
            result = identify(samples)
            elapsed = time.perf_counter() - started
            c3_error = math.nan
            if truth["motor_coulomb"] > 0.0:
                c3_error = result.estimates["motor_coulomb"].value / truth["motor_coulomb"] - 1.0
                coulomb.append(abs(c3_error))
            cells = []
            for n in PARAMETERS[:4]:
                e = result.estimates[n]
                error = e.value / truth[n] - 1.0
                worst = max(worst, abs(error))
                cells.append(f"{100 * error:+7.3f}% ({100 * e.std / truth[n]:.3f})")
            fric = [
                f"{result.estimates[n].value:+.2e} ({result.estimates[n].std:.0e})"
                for n in ("link_friction", "motor_friction", "link_coulomb", "motor_coulomb")
            ]
            if math.isfinite(c3_error):  # the Coulomb goal is relative: its error too
                fric[-1] += f" {100 * c3_error:+.2f}%"
            print(
                f"{name:<32}{seed:>5}"
                + "".join(f"{c:>17}" for c in cells)
                + "".join(f"{c:>20}" for c in fric)
                + f"{result.delay_periods:>6}{elapsed:>6.1f}s",
                flush=True,
            )
            if not args.no_rms:
                identified = {n: result.estimates[n].value for n in PARAMETERS}
                rms_rows.append((name, rig, nominal_from(identified), nominal_from(truth)))
    print(f"worst |error| of I, K, J, MgL: {100 * worst:.3f} % (bound 3 %, goal 1 %)")
    if coulomb:
        print(f"worst |error| of the motor's Coulomb friction: {100 * max(coulomb):.2f} % (goal 10 %)")
    if rms_rows:
        print("\nrig_1khz.yaml against the true rig, RMS true error over [6, 8] s (mrad), mean [min, max]:")
        print(f"{'true set':<32}{'exact model':>24}{'identified':>24}{'defaults':>10}{'ident/exact':>13}")
        rng = np.random.default_rng(0)
        for name in dict.fromkeys(row[0] for row in rms_rows):
            rows = [row for row in rms_rows if row[0] == name]
            rig, exact = rows[0][1], rows[0][3]
            draws = [
                exact.scaled(**dict(zip(("link_inertia", "stiffness", "rotor_inertia", "mass"), f, strict=True)))
                for f in 1.0 + 1e-6 * rng.standard_normal((EXACT_DRAWS, 4))
            ]
            rms_exact = np.array([rig_rms(p, rig) for p in draws]) * 1e3
            rms_ident = np.array([rig_rms(row[2], rig) for row in rows]) * 1e3
            rms_guess = rig_rms(DEFAULT, rig) * 1e3

            def cell(v: np.ndarray) -> str:
                return f"{v.mean():.3f} [{v.min():.3f}, {v.max():.3f}]"

            print(
                f"{name:<32}{cell(rms_exact):>24}{cell(rms_ident):>24}{rms_guess:>10.3f}"
                f"{rms_ident.mean() / rms_exact.mean():>13.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
