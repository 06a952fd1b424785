"""The estimator's noise settings on the full rig and on the four 1 kHz rig files: what carries the noise.

The Kalman estimator's gain depends on its torque noise tau (Q) against its measurement variance
R = q^2 (1/12 + sigma_c^2) (core/estimator.py): together they set how much of the angle noise
reaches x_hat, and through z3, z4 of eq. (7) the command and the link. For each setting of
``--torque-noise`` (N m) and ``--angle-noise`` (counts; default the files' own), with everything
else as the files have it: the RMS of the true link-angle error over [6, 8] s of 8 s and the share
of clipped steps there,

- on the full rig of bench/full_rig.py (``FULL_RIG`` on rig_1khz_model_error.yaml) at each of
  ``--seeds`` (its noise, clock and wire), and with ``--noise-off`` also without angle noise;
- on each of the four ``config/rig_1khz*.yaml`` on its own rig (lockstep, as their tests run them;
  ``--no-files`` leaves them out).

Batched (fjr_control/batch/loop.py, equal to ``run_closed_loop`` to 1e-12): one batch per seed and
estimator setting, so each added seed or setting costs about one 8 s run (15-25 s of CPU here).

    nice -n 10 .venv/bin/python bench/full_rig_estimator.py [--torque-noise 0.03 0.015 ...]
        [--angle-noise C ...] [--seeds 0 1 2 ...] [--noise-off] [--no-files] [--params-file FILE.yaml]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from full_rig import CONFIG, FILES, FULL_RIG, SCENARIO, load

from fjr_control.batch.loop import Member, MemberResult, run_members


def estimator_settings(taus: list[float], angles: list[float] | None) -> list[dict[str, Any]]:
    """Every torque noise at every angle noise (the files' own angle noise when ``angles`` is None)."""
    out: list[dict[str, Any]] = []
    for angle in angles if angles else [None]:
        for tau in taus:
            values: dict[str, Any] = {"state_estimator_torque_noise": tau}
            if angle is not None:
                values["state_estimator_angle_noise"] = angle
            out.append(values)
    return out


def show(values: dict[str, Any], own: list[tuple[str, MemberResult]], rigs: list[str], seeds: list[int]) -> None:
    print(f"{values}:")
    for name in rigs:
        rows = [r for label, r in own if label.startswith(name + " seed")]
        rms = [1e3 * r.rms_error for r in rows]
        clipped, diverged = max(r.clipped_share for r in rows), sum(r.diverged for r in rows)
        per = " ".join(f"{v:.3f}" for v in rms)
        print(
            f"  {name}, seeds {seeds}: {per}; mean {sum(rms) / len(rms):.3f}, worst {max(rms):.3f}, "
            f"worst clipped share {clipped:.4f}, diverged {diverged}"
        )
    for label, r in own:
        if not label.startswith("full rig"):
            print(f"  {label}: {1e3 * r.rms_error:.3f}, clipped share {r.clipped_share:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--torque-noise", nargs="+", type=float, default=[0.03, 0.015])
    parser.add_argument("--angle-noise", nargs="+", type=float, help="counts (default the files' own)")
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--noise-off", action="store_true", help="the full rig without angle noise too")
    parser.add_argument("--no-files", action="store_true")
    parser.add_argument("--params-file", action="append", default=[], type=Path)
    args = parser.parse_args()
    full = load(SCENARIO, args.params_file)
    files = [] if args.no_files else [(name, load(CONFIG / name, args.params_file)) for name in FILES]
    settings = estimator_settings(args.torque_noise, args.angle_noise)
    rigs: list[tuple[str, dict[str, float]]] = [("full rig", FULL_RIG)]
    if args.noise_off:
        rigs.append(("full rig, no angle noise", FULL_RIG | {"angle_noise_counts": 0.0}))
    members: list[Member] = []
    labels: list[tuple[int, str]] = []
    for i, values in enumerate(settings):
        for name, conditions in rigs:
            for seed in args.seeds:
                rig = replace(full.rig, **conditions, seed=seed)  # type: ignore[arg-type]
                members.append(Member(full.controller.with_values(**values), rig))
                labels.append((i, f"{name} seed {seed}"))
        for name, scenario in files:
            members.append(Member(scenario.controller.with_values(**values), scenario.rig))
            labels.append((i, name))
    started = time.perf_counter()
    results = run_members(members, duration=8.0, window=2.0)
    print(f"{len(members)} runs of 8 s in {time.perf_counter() - started:.0f} s; RMS over [6, 8] s, 1e-3 rad")
    for i, values in enumerate(settings):
        own = [(label, r) for (j, label), r in zip(labels, results, strict=True) if j == i]
        show(values, own, [name for name, _ in rigs], args.seeds)


if __name__ == "__main__":
    main()
