"""What the full rig's tracking error is made of: each condition off in turn, and where in [6, 8] s it sits.

The full rig of bench/full_rig.py (rig_1khz_model_error.yaml's model error and load step, 0.5 count of
angle noise, 50 us of stamp jitter, 1 % of states lost, 0.03 N m of motor Coulomb friction) with the
file's controller (or ``--params-file`` values on top), run with one condition removed at a time. Per
run, over [6, 8] s of 8 s:

- the RMS of the true link-angle error and the share of clipped steps (and the clipped steps of the
  whole run, by where they fall: the start [0, 1.5) s, the load step [4, 4.5) s, the rest);
- where the error sits: the share of its mean square within 20 ms of a sign change of the true motor
  velocity x4 (where the motor's Coulomb torque switches), against the share of the window's time there;
- what it is made of: its least-squares split into the harmonics of the reference's 5 rad/s up to 35
  rad/s (what 15 basis functions over 1.2566 s represent), 40-75 rad/s (what 31 add), 80-300 rad/s,
  and the rest; the four add in squares.

    .venv/bin/python bench/full_rig_budget.py [--seeds 0 1 2] [--variants NAME ...] [--params-file FILE.yaml ...]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from full_rig import SCENARIO, full_rig, load
from numpy.typing import NDArray

from fjr_control.closed_loop import run_closed_loop
from fjr_plant_sim.rig import RigConfig

W0 = 5.0  # rad/s, the reference's frequency
BANDS = (("<=35", 0, 7), ("40-75", 8, 15), ("80-300", 16, 60))  # harmonics k of W0
NEAR = 0.02  # s either side of a sign change of x4


def variants(rig: RigConfig, nominal: Any) -> dict[str, RigConfig]:
    """The full rig, then each condition off in turn, then the clock and friction all off."""
    return {
        "full rig": rig,
        "no angle noise": replace(rig, angle_noise_counts=0.0),
        "no stamp jitter": replace(rig, stamp_jitter=0.0),
        "no state loss": replace(rig, state_loss=0.0),
        "no motor Coulomb": replace(rig, motor_coulomb=0.0),
        "no model error": replace(rig, plant=nominal),
        "no load step": replace(rig, load_step_factor=1.0),
        "Coulomb only (no noise, jitter, loss)": replace(rig, angle_noise_counts=0.0, stamp_jitter=0.0, state_loss=0.0),
        "the file alone (none of the four)": replace(
            rig, angle_noise_counts=0.0, stamp_jitter=0.0, state_loss=0.0, motor_coulomb=0.0
        ),
    }


def harmonic_split(t: NDArray[np.float64], e: NDArray[np.float64]) -> list[float]:
    """RMS of e's least-squares parts in ``BANDS`` and the rest (rad); they add in squares."""
    columns = [np.ones_like(t)]
    for k in range(1, BANDS[-1][2] + 1):
        columns += [np.cos(k * W0 * t), np.sin(k * W0 * t)]
    a = np.stack(columns, axis=1)
    coef, *_ = np.linalg.lstsq(a, e, rcond=None)
    out = []
    for _, low, high in BANDS:
        cols = [0] if low == 0 else []
        cols += [c for k in range(max(low, 1), high + 1) for c in (2 * k - 1, 2 * k)]
        part = a[:, cols] @ coef[cols]
        out.append(float(np.sqrt(np.mean(part**2))))
    rest = e - a @ coef
    out.append(float(np.sqrt(np.mean(rest**2))))
    return out


def near_reversals(t: NDArray[np.float64], x4: NDArray[np.float64]) -> NDArray[np.bool_]:
    """True where t is within ``NEAR`` of a sign change of x4."""
    changes = t[1:][np.signbit(x4[1:]) != np.signbit(x4[:-1])]
    if changes.size == 0:
        return np.zeros(t.shape, dtype=bool)
    gap = np.min(np.abs(t[:, None] - changes[None, :]), axis=1)
    return gap <= NEAR


def measure(name: str, controller: Any, rig: RigConfig) -> None:
    result = run_closed_loop(controller, rig, duration=8.0)
    s = result.series
    t = s["t"]
    clip = s["u"] != s["u_raw"]
    w = (t >= 6.0) & (t <= 8.0)
    e = s["e"][w]
    rms = float(np.sqrt(np.mean(e**2)))
    near = near_reversals(t[w], s["x4"][w])
    share_ms = float(np.sum(e[near] ** 2) / np.sum(e**2))
    where = (
        f"start {int(np.sum(clip & (t < 1.5)))}, load step {int(np.sum(clip & (t >= 4.0) & (t < 4.5)))}, "
        f"rest {int(np.sum(clip & ~(t < 1.5) & ~((t >= 4.0) & (t < 4.5))))}"
    )
    bands = harmonic_split(t[w], e)
    parts = ", ".join(f"{label} {v:.3g}" for (label, _, _), v in zip(BANDS, bands, strict=False))
    print(
        f"seed {rig.seed}, {name}: RMS {rms:.4g} rad{' (diverged)' if result.diverged else ''}, clipped "
        f"{float(np.mean(clip[w])):.4f} of [6, 8] s (steps: {where}); near x4 reversals "
        f"{share_ms:.2f} of e^2 in {float(np.mean(near)):.2f} of the time; bands rad/s {parts}, rest {bands[-1]:.3g}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--variants", nargs="+")
    parser.add_argument("--params-file", action="append", default=[], type=Path)
    args = parser.parse_args()
    scenario = load(SCENARIO, args.params_file)
    rig = full_rig(scenario)
    nominal = scenario.controller.nominal  # "no model error": the true plant is the nominal one
    for seed in args.seeds:
        for name, variant in variants(replace(rig, seed=seed), nominal).items():
            if args.variants and not any(v in name for v in args.variants):
                continue
            measure(name, scenario.controller, variant)


if __name__ == "__main__":
    main()
