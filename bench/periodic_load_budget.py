"""Why rig_1khz_periodic_load.yaml missed 3e-3 rad with its hand-tuned gains: the error taken apart.

The file with its hand-tuned controller (test/fixtures/handtuned/, as it was
before fjr tune's gains moved into config/), one cause removed at a
time. Each row is the scenario with one thing changed (the controller's gains are
the file's unless the row says so), RMS and max error over the last 2 s of an
8 s run, and the split of that window's error e(t) by least squares into
(a) the harmonics of the reference's 5 rad/s (what a basis of period 1.2566 s
can represent, constant included), (b) the load's sidebands 5 k +- 1.3 rad/s
and 1.3 rad/s itself (what it cannot), (c) the rest (broadband: quantisation,
clip); the three RMS values add in squares to the total.

    .venv/bin/python bench/periodic_load_budget.py
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control.batch.loop import Member, MemberResult, group_key, run_batch
from fjr_control.scenario import load_scenario

HANDTUNED = Path(__file__).resolve().parents[1] / "test" / "fixtures" / "handtuned"
DURATION, WINDOW = 8.0, 2.0
W_REF, W_LOAD, HARMONICS = 5.0, 1.3, 40


def split(t: np.ndarray, e: np.ndarray) -> tuple[float, float, float]:
    """RMS of e in the reference harmonics, in the load's sidebands, and the rest (they add in squares)."""
    ref = [np.ones_like(t)]
    side = []
    for k in range(1, HARMONICS + 1):
        ref += [np.cos(k * W_REF * t), np.sin(k * W_REF * t)]
    for k in range(HARMONICS + 1):
        for w in {k * W_REF - W_LOAD, k * W_REF + W_LOAD} - {-W_LOAD}:
            side += [np.cos(w * t), np.sin(w * t)]
    a = np.column_stack(ref)
    b = np.column_stack(side)
    fit_a, *_ = np.linalg.lstsq(a, e, rcond=None)
    e_a = a @ fit_a
    fit_ab, *_ = np.linalg.lstsq(np.column_stack([a, b]), e, rcond=None)
    e_ab = np.column_stack([a, b]) @ fit_ab
    ms = lambda v: float(np.mean(v * v))  # noqa: E731
    # Sequential projections: ref first, then what the sidebands add, then the rest.
    return math.sqrt(ms(e_a)), math.sqrt(max(ms(e_ab) - ms(e_a), 0.0)), math.sqrt(ms(e - e_ab))


def main(extra: list[str]) -> None:
    sc = load_scenario(HANDTUNED / "rig_1khz_periodic_load.yaml")
    c, r = sc.controller, sc.rig
    nominal_plant = replace(
        r.plant, mass=c.nominal.mass, link_inertia=c.nominal.link_inertia, stiffness=c.nominal.stiffness
    )
    load_period = 2 * math.pi / W_LOAD
    # The controller's own state estimate (core/estimator.py) instead of the differenced velocities,
    # set for what this rig's sensors are: 4096 counts, no noise beyond quantisation, one period of delay.
    kalman = c.with_values(
        state_estimator="kalman",
        state_estimator_encoder_counts=4096,
        state_estimator_angle_noise=0.0,
        state_estimator_delay_periods=1,
        state_estimator_period=r.period,
    )
    exact_sensors = replace(r, encoder_counts=0, velocity_source="true")
    exact_model = replace(r, plant=nominal_plant)
    rows = [
        ("the file", c, r),
        ("no clip (limits 1000 N m)", c.with_values(effort_limit=1000.0), replace(r, effort_limit=1000.0)),
        ("constant load (no sin): model error only", c, replace(r, load_periodic_amplitude=0.0)),
        ("exact model, periodic load", c, replace(r, plant=nominal_plant)),
        ("exact model, constant load", c, replace(r, plant=nominal_plant, load_periodic_amplitude=0.0)),
        ("exact sensors (no quantisation, true velocity)", c, exact_sensors),
        (
            "no clip, exact sensors",
            c.with_values(effort_limit=1000.0),
            replace(r, effort_limit=1000.0, encoder_counts=0, velocity_source="true"),
        ),
        (
            f"basis period {load_period:.3f} s (load's), 117 functions",
            c.with_values(basis_period=load_period, basis_count=117),
            r,
        ),
        (
            "basis period 2 x 1.2566 s, 61 functions",
            c.with_values(basis_period=2 * 1.2566370614359172, basis_count=61),
            r,
        ),
        ("basis 1.2566 s, 61 functions", c.with_values(basis_count=61), r),
        ("basis 1.2566 s, 15 functions", c.with_values(basis_count=15), r),
        ("gamma_f 3000", c.with_values(gamma_f=3000.0), r),
        ("gamma_f 300", c.with_values(gamma_f=300.0), r),
        ("robust term 1e4, phi 100", c.with_values(robust_gain=1.0e4, boundary_layer=100.0), r),
        ("leakage 0", c.with_values(adaptation_leakage=0.0), r),
        ("accel_bias_gain 0", c.with_values(accel_bias_gain=0.0), r),
        ("accel_bias_gain 400, observer 160", c.with_values(accel_bias_gain=400.0, accel_bias_observer_gain=160.0), r),
        ("surface proportional", c.with_values(surface="proportional"), r),
        ("lambda 150", c.with_values(lambda_=150.0), r),
        ("eta 300", c.with_values(eta=300.0), r),
        ("Kalman estimator", kalman, r),
        ("Kalman estimator, lambda 150", kalman.with_values(lambda_=150.0), r),
        ("Kalman estimator, lambda 150, exact sensors", kalman.with_values(lambda_=150.0), exact_sensors),
        ("Kalman estimator, lambda 150, exact model", kalman.with_values(lambda_=150.0), exact_model),
        ("Kalman estimator, lambda 200", kalman.with_values(lambda_=200.0), r),
    ]
    if extra:
        rows = [row for row in rows if any(word in row[0] for word in extra)]
    print(f"rig_1khz_periodic_load.yaml, last {WINDOW:g} s of {DURATION:g} s")
    print("| variant | RMS [rad] | max [rad] | reference harmonics | load sidebands | rest | clipped |")
    print("|---|---|---|---|---|---|---|")
    started = time.perf_counter()
    members = [Member(controller, rig) for _, controller, rig in rows]
    groups: dict[tuple[object, ...], list[int]] = {}
    for i, m in enumerate(members):
        groups.setdefault(group_key(m), []).append(i)
    results: dict[int, MemberResult] = {}
    for indices in groups.values():
        batch = run_batch([members[i] for i in indices], duration=DURATION, window=WINDOW, record=True)
        results.update(zip(indices, batch, strict=True))
    for i, (label, _, _) in enumerate(rows):
        res = results[i]
        assert res.series is not None
        t, e = res.series["t"], res.series["e"]
        keep = (t >= DURATION - WINDOW) & (t <= DURATION) & np.isfinite(e)
        parts = split(t[keep], e[keep]) if keep.any() and res.rms_error < 1 else (math.nan,) * 3
        print(
            f"| {label} | {res.rms_error:.3g} | {res.max_abs_error:.3g} | {parts[0]:.3g} | {parts[1]:.3g} | "
            f"{parts[2]:.3g} | {res.clipped_share:.3f} |"
        )
    print(f"wall {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
