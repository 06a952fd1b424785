"""Tuned gains against the hand-tuned ones: every 1 kHz rig scenario, and the worst case of fjr tune.

For each config/rig_1khz*.yaml: RMS and max tracking error over the last 2 s
of an 8 s run, chatter and clipped share, with (a) the scenario files of
BEFORE (default: config/ itself) with their own gains and (b) config/'s files
with the values of PARAMS.yaml (an ``fjr tune --output`` file) on top; then
the worst case over the perturbed rigs of fjr_control/tuning.py (model error
+-30 %, 0.25 counts of angle noise, one period more of delay) for both. Every
member runs batched (the Kalman estimator included).

    .venv/bin/python bench/tuned_gains.py PARAMS.yaml [BEFORE]

The table of doc/tuning.md compares with the hand-tuned files (config/rig_1khz*.yaml now carry the
tuned values, so with BEFORE = config/ both columns are the same):

    .venv/bin/python bench/tuned_gains.py config/overlays/rig_1khz_tuned.yaml test/fixtures/handtuned
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from fjr_control.batch.loop import Member, run_members
from fjr_control.commands.tune import overlay
from fjr_control.scenario import load_scenario
from fjr_control.tuning import SEARCH_SPACE, score, trial_members

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIOS = ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml")
DURATION, WINDOW = 8.0, 2.0


def main(params_path: str, before: Path) -> None:
    old = [load_scenario(before / name) for name in SCENARIOS]
    # Every value of the file (gains, basis, estimator) on top, as a second --params-file would.
    new = [overlay(load_scenario(CONFIG / name), Path(params_path)) for name in SCENARIOS]
    members = [
        m for a, b in zip(old, new, strict=True) for m in (Member(a.controller, a.rig), Member(b.controller, b.rig))
    ]
    started = time.perf_counter()
    results = run_members(members, duration=DURATION, window=WINDOW)
    print(f"last {WINDOW:g} s of {DURATION:g} s; (a) {before}'s files, (b) {CONFIG} + {params_path}")
    print(
        "| scenario | RMS (a) [rad] | RMS (b) [rad] | max (a) | max (b) | chatter (a) | chatter (b) [N m/s] "
        "| clipped (a) | clipped (b) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for i, name in enumerate(SCENARIOS):
        a, b = results[2 * i], results[2 * i + 1]
        print(
            f"| {name} | {a.rms_error:.3g} | {b.rms_error:.3g} | {a.max_abs_error:.3g} | {b.max_abs_error:.3g} | "
            f"{a.u_total_variation_rate:.3g} | {b.u_total_variation_rate:.3g} | "
            f"{a.clipped_share:.3f} | {b.clipped_share:.3f} |"
        )
    for label, scenarios in (("(a)", old), ("(b)", new)):
        # Each scenario's controller as it is (its gains already in): no gains changed here.
        runs = [m for sc in scenarios for m in trial_members({}, [sc], perturbations=4, model_error=0.3)]
        s = score(run_members(runs, duration=DURATION, window=WINDOW), scenarios=len(scenarios))
        per = ", ".join(f"{n}: {v:.3g}" for n, v in zip(SCENARIOS, s.per_scenario_rms, strict=True))
        print(
            f"worst case {label} over the perturbed rigs: RMS {s.worst_rms:.3g} rad, "
            f"chatter {s.worst_chatter:.3g} N m/s, "
            f"clipped {s.worst_clipped:.3f}, diverged {s.diverged} ({per})"
        )
    print(f"searched: {', '.join(k.field for k in SEARCH_SPACE)}; wall {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]) if len(sys.argv) > 2 else CONFIG)
