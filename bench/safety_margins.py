"""How close a working controller comes to the safety limits of core/safety.py.

For each scenario, an offline closed loop (as fjr_control/closed_loop.py) records,
over every step, the largest ratio of each learnt quantity to its bound
(EstimateBounds.ratios) and of each measured state to its envelope limit.
A ratio near 1 would mean the guard could restart a working controller; the
docstring of core/safety.py quotes these figures.

    .venv/bin/python bench/safety_margins.py [--duration S] [SCENARIO.yaml ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scenarios import CONFIG
from scenarios import SCENARIOS as RIG_SCENARIOS

from fjr_control.core import FlexibleJointController
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

# The report's experiment and the rig scenarios of bench/scenarios.py.
SCENARIOS = ("paper.yaml", *RIG_SCENARIOS)


def margins(path: Path, duration: float) -> dict[str, float]:
    scenario = load_scenario(path)
    rig = SimulatedRig(scenario.rig)
    controller = FlexibleJointController(scenario.controller)
    env, bounds = controller.envelope, controller.bounds
    worst: dict[str, float] = {}
    steps = round(duration / scenario.rig.period)
    for k in range(steps + 1):
        x = rig.measure()
        out = controller.step(x, rig.measurement_time, u_applied=rig.applied_effort if k else None)
        law, bias = controller.law, controller.bias
        ratios = bounds.ratios(
            w_f=law.w_f,
            w_m=law.w_m,
            integral_term=controller.config.lambda_**4 * law.integral_e,
            period=law.basis.period,
            w_3=None if bias is None else bias.w,
            xi=None if bias is None or bias.xi is None else bias.xi,
        )
        ratios["position"] = max(abs(x[0]), abs(x[2])) / env.position_limit
        ratios["velocity"] = max(abs(x[1]), abs(x[3])) / env.velocity_limit
        ratios["deflection"] = abs(x[0] - x[2]) / env.deflection_limit
        for name, value in ratios.items():
            worst[name] = max(worst.get(name, 0.0), value)
        if k < steps:
            rig.advance(out.u)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", type=Path)
    parser.add_argument("--duration", type=float, default=4.0, help="simulated seconds per scenario")
    args = parser.parse_args()
    paths = args.scenarios or [CONFIG / name for name in SCENARIOS]
    names = ("w_f", "w_m", "integral", "w_3", "xi", "position", "velocity", "deflection")
    print("largest ratio to its limit over the run (1 = the guard fires)")
    print(f"{'scenario':30s}" + "".join(f"{n:>12s}" for n in names))
    for path in paths:
        worst = margins(path, args.duration)
        print(f"{path.name:30s}" + "".join(f"{worst.get(n, np.nan):12.3g}" for n in names))


if __name__ == "__main__":
    main()
