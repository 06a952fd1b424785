"""Tuned gains against the hand-tuned ones: every 1 kHz rig scenario, and the worst case of fjr tune.

For each config/rig_1khz*.yaml: RMS and max tracking error over the last 2 s
of an 8 s run, chatter and clipped share, with (a) the file's own gains and
(b) the gains of PARAMS.yaml (an ``fjr tune --output`` file) on top of it;
then the worst case over the perturbed rigs of fjr_control/tuning.py (model
error +-30 %, angle noise, one period more of delay) for both. The noisy
scenario runs its Kalman estimator (one member at a time, as run_closed_loop).

    .venv/bin/python bench/tuned_gains.py PARAMS.yaml
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from fjr_control.batch.loop import Member, run_members
from fjr_control.scenario import load_scenario
from fjr_control.tuning import SEARCH_SPACE, score, trial_members

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIOS = ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml")
DURATION, WINDOW = 8.0, 2.0


def main(params_path: str) -> None:
    values = yaml.safe_load(Path(params_path).read_text())["fjr_controller"]["ros__parameters"]
    # Every value of the file (the gains, and the basis if it was searched), by ROS name.
    tuned = dict(values)
    scenarios = [load_scenario(CONFIG / name) for name in SCENARIOS]
    members = []
    for sc in scenarios:
        members.append(Member(sc.controller, sc.rig))
        members.append(Member(sc.controller.with_values(**tuned), sc.rig))
    started = time.perf_counter()
    results = run_members(members, duration=DURATION, window=WINDOW)
    print(f"last {WINDOW:g} s of {DURATION:g} s; (a) the file's gains, (b) {params_path}")
    print("| scenario | RMS (a) [rad] | RMS (b) [rad] | max (a) | max (b) | chatter (a) | chatter (b) [N m/s] |")
    print("|---|---|---|---|---|---|---|")
    for i, name in enumerate(SCENARIOS):
        a, b = results[2 * i], results[2 * i + 1]
        print(
            f"| {name} | {a.rms_error:.3g} | {b.rms_error:.3g} | {a.max_abs_error:.3g} | {b.max_abs_error:.3g} | "
            f"{a.u_total_variation_rate:.3g} | {b.u_total_variation_rate:.3g} |"
        )
    batchable = scenarios[:3]
    for label, gains in (
        ("(a) hand-tuned", {k.field: getattr(scenarios[0].controller, k.field) for k in SEARCH_SPACE}),
        ("(b) tuned", tuned),
    ):
        runs = trial_members(gains, batchable, perturbations=4, model_error=0.3, angle_noise=0.25)
        s = score(run_members(runs, duration=DURATION, window=WINDOW), scenarios=len(batchable))
        per = ", ".join(f"{n}: {v:.3g}" for n, v in zip(SCENARIOS, s.per_scenario_rms, strict=False))
        print(
            f"worst case {label}: RMS {s.worst_rms:.3g} rad, chatter {s.worst_chatter:.3g} N m/s, "
            f"clipped {s.worst_clipped:.3f}, diverged {s.diverged} ({per})"
        )
    print(f"wall {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1])
