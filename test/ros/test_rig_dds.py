"""The 1 kHz rig scenario with model error and a load step, over DDS in lockstep.

The same target as the offline test (test_real_rig.py), kept at full length:
8 s at 1 ms (8,000 round trips), RMS of the true link-angle error below
3e-3 rad over the last 2 s (the target of the tuned gains; the hand-tuned ones had 5e-3), every
command within the 2 N m limit.
"""

from __future__ import annotations

import numpy as np
from harness.launch import PREFIX
from harness.messages import record_stamp_ns, unpack_record
from harness.rig_run import run_rig_lockstep

from fjr_control.scenario import load_scenario

SCENARIO = PREFIX / "share" / "fjr_control" / "config" / "rig_1khz_model_error.yaml"


def test_rig_1khz_with_model_error_and_load_step_meets_the_target_over_dds(launcher, ros_context):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    scenario = load_scenario(SCENARIO)
    duration, limit = scenario.duration, scenario.controller.effort_limit
    assert (scenario.rig.period, duration, limit, scenario.rig.delay_periods) == (1e-3, 8.0, 2.0, 1)
    steps = round(duration / scenario.rig.period)
    run = run_rig_lockstep(launcher, ros_context, SCENARIO, steps=steps, timeout=240.0)
    commands, internals, truth = run.commands, run.internals, run.truth
    efforts = np.array([deserialize_message(m, JointState).effort[0] for m in commands])
    assert np.all(np.isfinite(efforts)) and np.max(np.abs(efforts)) <= limit
    rows = [deserialize_message(m, Float64MultiArray) for m in internals]
    ctrl = {}
    for msg in rows:
        r = unpack_record(msg)
        ctrl[record_stamp_ns(r)] = r
    true_x1 = {}
    for msg in (deserialize_message(m, Float64MultiArray) for m in truth):
        r = unpack_record(msg)
        true_x1[record_stamp_ns(r)] = r["x1"]
    # The controller's yd at a state's stamp (the measurement time) against the true angle at that time.
    t, e_true = [], []
    for stamp, r in ctrl.items():
        if stamp in true_x1:
            t.append(r["t"])
            e_true.append(true_x1[stamp] - r["yd"])
    t, e_true = np.array(t), np.array(e_true)
    window = t >= duration - 2.0
    assert window.sum() >= 1900, window.sum()
    rms = float(np.sqrt(np.mean(e_true[window] ** 2)))
    print(
        f"rig_1khz_model_error over DDS: RMS true error {rms:.3g} rad over the last 2 s, "
        f"peak |u| {np.max(np.abs(efforts)):.3g} N m"
    )
    assert rms < 3e-3, f"RMS true error {rms:.3g} rad over the last 2 s"  # measured 0.635e-3
    assert np.max(np.abs(e_true)) < 1.0  # never diverging
