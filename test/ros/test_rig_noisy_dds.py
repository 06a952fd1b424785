"""The 1 kHz rig with one count of angle noise, a wrong model and a load step, over DDS in lockstep.

config/rig_1khz_noisy.yaml at full length (8 s at 1 ms, 8,000 round trips):
the controller's Kalman filter (core/estimator.py) with fjr tune's gains meets the tuned gains' target,
RMS true link-angle error below 3e-3 rad over [6, 8] s (the hand-tuned ones had 5e-3), with every command
within the 2 N m limit, and the nodes give what the offline loop gives when it starts as the lockstep
sim starts: the sim first rests the rig ``delay_periods`` at zero effort (fjr_plant_sim/sequencing.preroll),
so that its first state is the one measured at t = 0. Without that preroll the offline rig runs a period
later against the reference, and its load step and noise samples fall a period apart from the sim's.
"""

from __future__ import annotations

import numpy as np
from harness.launch import PREFIX
from harness.rig_run import run_rig_lockstep

from fjr_control.closed_loop import run_closed_loop
from fjr_control.scenario import load_scenario
from fjr_control.wire import Layout
from fjr_plant_sim.rig import SimulatedRig
from fjr_plant_sim.sequencing import preroll

SCENARIO = PREFIX / "share" / "fjr_control" / "config" / "rig_1khz_noisy.yaml"


def records(messages, message_type):
    from rclpy.serialization import deserialize_message

    out = {}
    for raw in messages:
        msg = deserialize_message(raw, message_type)
        r = Layout.unpack(msg.layout.dim[0].label, msg.data)
        out[int(r["stamp_sec"]) * 1_000_000_000 + int(r["stamp_nanosec"])] = r
    return out


def test_rig_1khz_with_noisy_angles_meets_the_target_over_dds(launcher, ros_context):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    scenario = load_scenario(SCENARIO)
    duration, limit = scenario.duration, scenario.controller.effort_limit
    assert scenario.controller.state_estimator == "kalman"
    assert (scenario.rig.period, duration, scenario.rig.angle_noise_counts, scenario.rig.delay_periods) == (
        1e-3,
        8.0,
        1.0,
        1,
    )
    steps = round(duration / scenario.rig.period)
    run = run_rig_lockstep(launcher, ros_context, SCENARIO, steps=steps, timeout=300.0)
    commands, internals, truth = run.commands, run.internals, run.truth
    efforts = np.array([deserialize_message(m, JointState).effort[0] for m in commands])
    assert np.all(np.isfinite(efforts)) and np.max(np.abs(efforts)) <= limit
    ctrl = records(internals, Float64MultiArray)
    true_x1 = {stamp: r["x1"] for stamp, r in records(truth, Float64MultiArray).items()}
    # The controller's yd at a state's stamp (the measurement time) against the true angle at that time.
    pairs = sorted((r["t"], true_x1[stamp] - r["yd"]) for stamp, r in ctrl.items() if stamp in true_x1)
    t, e_true = np.array(pairs).T
    window = (t >= duration - 2.0) & (t <= duration)
    assert window.sum() >= 1900, window.sum()
    rms = float(np.sqrt(np.mean(e_true[window] ** 2)))
    # The offline loop on a rig started as the sim starts it. Its e is the true error at rig time, which
    # (the rig a period ahead of its stamps) is the true error at the instant of a later state's stamp.
    rig = SimulatedRig(scenario.rig)
    assert preroll(rig) == 1
    offline = run_closed_loop(scenario.controller, scenario.rig, duration=duration, rig=rig)
    offline_rms = offline.rms("e", duration - 2.0, duration)
    periods = np.round(offline.series["t"] / scenario.rig.period).astype(int).tolist()
    e_offline = dict(zip(periods, offline.series["e"].tolist(), strict=True))
    same = np.array([e_offline[round(tk / scenario.rig.period)] for tk in t[window]])
    diff = np.abs(e_true[window] - same).tolist()
    # The offline RMS over the periods the probe recorded: a loaded machine may leave a few out, and
    # the RMS over another set of samples differs by more than the loop's round-off.
    offline_rms_same = float(np.sqrt(np.mean(same**2)))
    print(
        f"rig_1khz_noisy over DDS: RMS true error {rms:.6g} rad over [6, 8] s (offline, started as the sim: "
        f"{offline_rms:.6g}, over the recorded periods {offline_rms_same:.6g}, {abs(rms / offline_rms_same - 1.0):.2e} "
        f"apart; max |e difference| {max(diff):.3g} rad), "
        f"peak |u| {np.max(np.abs(efforts)):.3g} N m"
    )
    # Measured 2.356e-3 rad (seed 0; seeds 0-7 offline 1.97-2.61e-3, doc/tuning.md).
    assert rms < 3e-3, f"RMS true error {rms:.3g} rad over the last 2 s"
    # The same closed loop, up to the stamps' round-off carried through the loop (the controller's t from
    # integer ns, the offline one from the rig's float time): measured 4.8e-9 apart, 1.3e-9 rad at most.
    assert abs(rms - offline_rms_same) < 1e-6 * offline_rms_same, (rms, offline_rms_same, offline_rms)
    assert max(diff) < 1e-7, max(diff)
