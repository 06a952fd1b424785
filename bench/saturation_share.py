"""The clipped share a working run reaches, and what the saturation watchdog does with lost states.

Each shipped scenario (config/*.yaml) runs offline through the node's own rules
(core/handler.py's StateHandler: stamps in integer ns, the reported effort, the
watchdogs) against the simulated rig, as the lockstep nodes run. A lost state is
not handed to the controller; the rig holds the last command over that period
(seeded, ``--loss P``). Printed per run:

- peak: the largest share of clipped commands over any full ``saturation_window``
  (what ``saturation_disarm`` compares against), with the watchdog off;
- last 2 s: the share of the commands over the last 2 s that sit at the limit, with
  the scenario's own ``saturation_disarm`` (default unless the file sets it), and
  whether (and when) it disarmed.

    .venv/bin/python bench/saturation_share.py [--loss P ...] [--duration S] [SCENARIO.yaml ...]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
from pathlib import Path

import numpy as np

from fjr_control import wire
from fjr_control.core import FlexibleJointController
from fjr_control.core.handler import StateHandler
from fjr_control.parameters import controller_settings
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

CONFIG = Path(__file__).resolve().parents[1] / "config"
LAST = 2.0  # s, the window of the target


def run(path: str, loss: float, *, duration: float, watchdog: bool, seed: int = 1) -> dict[str, float]:
    scenario = load_scenario(path)
    params = dict(scenario.controller_params)
    if not watchdog:
        params["saturation_disarm"] = 0.0
    config, settings = controller_settings(params)
    handler = StateHandler(joints=(wire.LINK_JOINT, wire.MOTOR_JOINT))
    handler.configure(FlexibleJointController(config), settings, enabled=True)
    handler.activate()
    rig = SimulatedRig(scenario.rig)
    rng = np.random.default_rng(seed)
    steps = round(duration / scenario.rig.period)
    u, peak, tripped_at = 0.0, 0.0, math.nan
    last = [0, 0]  # commands and commands at the limit over the last LAST s
    for k in range(steps):
        x = rig.measure()
        if k == 0 or rng.random() >= loss:
            ns = round(rig.measurement_time * 1e9)
            sec, nanosec = divmod(ns, 1_000_000_000)
            msg = wire.JointStateData(
                sec,
                nanosec,
                "",
                (wire.LINK_JOINT, wire.MOTOR_JOINT),
                (x[0], x[2]),
                (x[1], x[3]),
                (0.0, rig.applied_effort),
            )
            answer = handler.on_state(msg)
            if answer.command is not None:
                u = answer.command
                share = handler.saturation.share
                peak = peak if math.isnan(share) else max(peak, share)
                if handler.saturation.tripped and math.isnan(tripped_at):
                    tripped_at = rig.time
                if rig.time >= duration - LAST:
                    last[0] += 1
                    last[1] += abs(u) >= config.effort_limit
        rig.advance(u)
    return {"peak": peak, "last": last[1] / max(last[0], 1), "tripped_at": tripped_at, "steps": handler.steps}


def _job(args: tuple[str, float, float, bool]) -> tuple[str, float, bool, dict[str, float]]:
    path, loss, duration, watchdog = args
    return path, loss, watchdog, run(path, loss, duration=duration, watchdog=watchdog)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=sorted(str(p) for p in CONFIG.glob("*.yaml")))
    parser.add_argument("--loss", type=float, nargs="+", default=[0.0])
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [(s, p, args.duration, w) for s in args.scenarios for p in args.loss for w in (False, True)]
    with multiprocessing.Pool(args.jobs) as pool:
        results = pool.map(_job, jobs)
    print(f"{'scenario':32s} {'loss':>5s} {'peak (off)':>10s} {'last 2 s':>9s} {'disarmed at':>11s}")
    by = {(p, loss, w): r for p, loss, w, r in results}
    for s in args.scenarios:
        for loss in args.loss:
            off, on = by[(s, loss, False)], by[(s, loss, True)]
            print(
                f"{Path(s).name:32s} {loss:5.2f} {off['peak']:10.4f} {on['last']:9.4f} "
                f"{on['tripped_at']:9.3f} s  (watchdog off: last 2 s {off['last']:.4f})"
            )


if __name__ == "__main__":
    main()
