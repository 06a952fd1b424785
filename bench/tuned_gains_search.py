"""A narrow gain search for the full rig: the full rig's worst RMS over seeds, the shipped files' own targets kept.

``fjr tune`` scores every file on one clock and wire and takes the worst RMS over all of them, so
the noisy file (about 3.4e-3 rad there whatever the gains) decides its ranking. This search asks the
question of the shipped files instead:

- objective (``--objective full``, the default): the worst RMS of the true link-angle error over
  [6, 8] s of 8 s on the full rig of bench/full_rig.py (``FULL_RIG`` on rig_1khz_model_error.yaml),
  over ``--seeds`` of its noise, clock and wire (target below 2.5e-3 rad); ``--objective margin``:
  the worst of each run's RMS over its target (the full rig's 2.5e-3, each file's 3e-3), so the
  trial that meets every target with the most room wins;
- constraints (Optuna's, feasible when <= 0): no clipped step in any run's window (the full rig's
  and the four files'), each of the four ``config/rig_1khz*.yaml`` on its own rig (lockstep, as
  their tests run them) below ``--file-limit`` (default 2.8e-3 rad: their tests' 3e-3 less a
  margin for the start of the DDS runs, doc/tuning.md), nothing diverged;
- the box: lambda, eta, gamma_f, accel_bias_gain, accel_bias_observer_gain and adaptation_leakage
  in ranges about ``--centre`` (default the lambda-152 trial of the full-rig study in doc/tuning.md),
  the basis fixed (``--basis-count`` over the reference's period, default 31).

The first trials are ``--centre`` and the shipped setting with the searched basis; each trial's
figures are printed and written to ``--csv``.

    nice -n 10 .venv/bin/python bench/tuned_gains_search.py [--budget 96] [--batch 32] [--seed 7]
        [--seeds 0 1 2] [--basis-count 31] [--csv trials.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from full_rig import CONFIG, FILES, FULL_RIG, SCENARIO

from fjr_control.batch.loop import Member, run_members
from fjr_control.commands.tune import overlay
from fjr_control.scenario import load_scenario
from fjr_control.tuning import gains_of

FULL_TARGET, FILE_TARGET = 2.5e-3, 3e-3  # rad: the full rig's target, the files' tests' bound
# The lambda-152 trial of doc/tuning.md's full-rig study (31 functions; clips 1 % of a window there).
CENTRE = {
    "lambda_": 151.5886037031302,
    "eta": 53.28470752028873,
    "gamma_f": 2780.425090632894,
    "accel_bias_gain": 540.461362629621,
    "accel_bias_observer_gain": 280.7581103495971,
    "adaptation_leakage": 0.5147622432383662,
}
# (field, low, high, log): narrower than fjr tune's SEARCH_SPACE, about the region the study pointed at.
BOX = (
    ("lambda_", 120.0, 170.0, False),
    ("eta", 10.0, 80.0, True),
    ("gamma_f", 1000.0, 6000.0, True),
    ("accel_bias_gain", 200.0, 1000.0, True),
    ("accel_bias_observer_gain", 60.0, 300.0, True),
    ("adaptation_leakage", 0.03, 1.0, True),
)


def members(values: dict[str, Any], seeds: list[int]) -> tuple[list[Member], list[str]]:
    """The full rig at each seed, then the four files on their own rigs; and the runs' names."""
    full = load_scenario(SCENARIO)
    out, names = [], []
    for seed in seeds:
        out.append(Member(full.controller.with_values(**values), replace(full.rig, **FULL_RIG, seed=seed)))
        names.append(f"full rig seed {seed}")
    for name in FILES:
        scenario = load_scenario(CONFIG / name)
        out.append(Member(scenario.controller.with_values(**values), scenario.rig))
        names.append(name)
    return out, names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=96)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--seed", type=int, default=7, help="sampler seed")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="the full rig's seeds")
    parser.add_argument("--basis-count", type=int, default=31)
    parser.add_argument("--file-limit", type=float, default=2.8e-3)
    parser.add_argument("--objective", choices=("full", "margin"), default="full")
    parser.add_argument("--centre", type=Path, help="a parameter file: the first trial (default the lambda-152 trial)")
    parser.add_argument("--csv", type=Path, default=Path("tuned_gains_search.csv"))
    args = parser.parse_args()
    import optuna  # noqa: PLC0415  (a second at import)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=args.seed, multivariate=True, constant_liar=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    shipped = gains_of(load_scenario(SCENARIO).controller)
    centre = CENTRE
    if args.centre is not None:
        centre = gains_of(overlay(load_scenario(SCENARIO), args.centre).controller)
    study.enqueue_trial({field: min(max(centre[field], low), high) for field, low, high, _ in BOX})
    study.enqueue_trial({field: min(max(shipped[field], low), high) for field, low, high, _ in BOX})
    fixed = {"basis_count": args.basis_count}
    key = "full_worst" if args.objective == "full" else "margin"
    rows: list[dict[str, Any]] = []
    names: list[str] = []
    while len(rows) < args.budget:
        started = time.perf_counter()
        trials = [study.ask() for _ in range(min(args.batch, args.budget - len(rows)))]
        values = [
            {field: t.suggest_float(field, low, high, log=log) for field, low, high, log in BOX} | fixed for t in trials
        ]
        batch: list[Member] = []
        for v in values:
            runs, names = members(v, args.seeds)
            batch += runs
        results = run_members(batch, duration=8.0, window=2.0)
        per = len(batch) // len(trials)
        for i, trial in enumerate(trials):
            own = results[i * per : (i + 1) * per]
            rms = [r.rms_error if not r.diverged else math.inf for r in own]
            full = max(rms[: len(args.seeds)])
            files = rms[len(args.seeds) :]
            clipped = max(r.clipped_share if math.isfinite(r.clipped_share) else 1.0 for r in own)
            constraints = [float(sum(r.diverged for r in own)), clipped, max(files) - args.file_limit]
            for name, value in zip(("diverged", "clipped", "files"), constraints, strict=True):
                trial.set_constraint(name, value)
            margin = max(full / FULL_TARGET, max(files) / FILE_TARGET)
            objective = full if args.objective == "full" else margin
            study.tell(trial, objective if math.isfinite(objective) else 1e300)
            row = {"trial": trial.number, **values[i], "full_worst": full, "margin": margin, "clipped": clipped}
            row |= {n: v for n, v in zip(names, rms, strict=True)}
            row["feasible"] = all(c <= 0.0 for c in constraints)
            rows.append(row)
        feasible = [r for r in rows if r["feasible"]]
        best = min(feasible, key=lambda r: r["full_worst"]) if feasible else None
        text = (
            f"best feasible: trial {best['trial']}, full rig {best['full_worst']:.4g} rad" if best else "none feasible"
        )
        print(
            f"{len(rows)}/{args.budget} trials ({time.perf_counter() - started:.0f} s this round); {text}", flush=True
        )
        with args.csv.open("w", newline="") as out:
            writer = csv.DictWriter(out, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    for row in sorted(rows, key=lambda r: (not r["feasible"], r[key]))[:8]:
        print({k: f"{v:.4g}" if isinstance(v, float) else v for k, v in row.items()})


if __name__ == "__main__":
    main()
