"""The bring-up end to end over DDS, as doc/identification.md gives it in four commands, on a rig the
test hides: record an excitation run, ``fjr identify`` it into a digital twin, ``fjr tune`` on the twin
(a small budget), then run the tuned controller against the hidden rig.

The hidden rig is the sim as an outside rig: I x1.22, K x0.83, J x1.1, M x1.4 of the controller's
defaults, viscous friction on both joints and Coulomb friction on the motor, 4096-count encoders with
half a count of angle noise, differenced velocities, one period of delay and 50 us of stamp jitter.
Nothing of it reaches the controller, the identification or the tuning but through the recorded bag.
Every node is its own process, started as ``ros2 run`` starts it, in lockstep (deterministic).
"""

from __future__ import annotations

import json
import re
import signal
import time

import numpy as np
import pytest
import yaml
from harness.bags import fjr
from harness.identification import MOTOR_COULOMB, RIG, STAMP_JITTER, TRUE_B1, TRUE_B3, truth
from harness.launch import PREFIX
from harness.messages import record_stamp_ns, unpack_record
from harness.probe import Probe, late_joiner_qos

from fjr_control.scenario import MODEL_STD_NAMES, load_scenario
from fjr_control.wire import CONTROLLER_STATE, GROUND_TRUTH, JOINT_COMMANDS, JOINT_STATES

pytestmark = pytest.mark.slow  # four node runs, a fit and a tune

MY_RIG = PREFIX / "share" / "fjr_control" / "config" / "rig_1khz.yaml"  # the user's own controller file
SWEEP = 3.0  # s of excitation (the fit's shortest run is 3 s): every parameter within 1 % offline
EXCITATION_RUN = SWEEP + 1.0  # s: the sweep and 1 s of its free response
TARGET = 3e-3  # rad RMS over the last 2 s of 8 s: what the tuned config/rig_1khz*.yaml reach (test_rig_dds.py)
HIDDEN = {
    "mode": "lockstep", "period": 1e-3, "duration": 8.0, "initial_state": [0.0, 0.0, 0.0, 0.0],
    "effort_limit": 2.0, "command_timeout": 0.0, "encoder_counts": 4096, "velocity_source": "difference",
    "delay_periods": 1, "angle_noise_counts": 0.5, "seed": 3, "stamp_jitter": STAMP_JITTER,
    "link_inertia": RIG.link_inertia, "stiffness": RIG.stiffness, "rotor_inertia": RIG.rotor_inertia,
    "mass": RIG.mass, "com_length": RIG.com_length, "gravity": RIG.gravity,
    "link_friction": TRUE_B1, "motor_friction": TRUE_B3, "motor_coulomb": MOTOR_COULOMB,
}  # fmt: skip


def last_command_stamp(commands):
    """The stamp (ns) of the last command received (one publisher on a reliable topic: in order)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    if not commands:
        return -1
    stamp = deserialize_message(commands[-1], JointState).header.stamp
    return stamp.sec * 10**9 + stamp.nanosec


def record_excitation_run(launcher, ros_context, hidden, bag):
    """Step 1: fjr_recorder, then the user's controller in excitation mode against the hidden rig."""
    from sensor_msgs.msg import JointState

    probe = Probe(ros_context)
    try:
        commands = probe.record(JOINT_COMMANDS, JointState, raw=True)
        recorder = launcher.start("fjr_recorder", "--ros-args", "-p", f"output:={bag}")
        # The recorder subscribes each topic once it has a publisher (and is sent the writers' history then).
        probe.drain_until(lambda: "recording" in recorder.output, timeout=60.0, what="fjr_recorder up")
        controller = launcher.start(
            "fjr_controller", "--ros-args", "--params-file", str(MY_RIG),
            "-p", "control_mode:=excitation", "-p", f"excitation_duration:={SWEEP!r}",
        )  # fmt: skip
        probe.drain_until(
            lambda: probe.node.count_subscribers(JOINT_STATES) >= 1, timeout=60.0, what="fjr_controller to subscribe"
        )
        sim = launcher.start(
            "fjr_plant_sim", "--ros-args", "--params-file", str(hidden),
            "-p", f"duration:={EXCITATION_RUN!r}", "-p", "start_subscribers:=2",
        )  # fmt: skip
        probe.drain_until(lambda: not sim.running(), timeout=300.0, what="the excitation run")
        assert sim.wait(5.0) == 0, sim.output
        # The probe reads the same reliable topic: once it has the last command, the recorder has it too.
        final_ns = round(EXCITATION_RUN * 1e9)
        probe.drain_until(lambda: last_command_stamp(commands) >= final_ns, timeout=120.0, what="the last command")
        assert recorder.stop(signal.SIGINT, timeout=30.0) == 0, recorder.output
        controller.stop(signal.SIGINT, timeout=30.0)
    finally:
        probe.close()
    return commands


def run_tracking(launcher, ros_context, hidden, params_files):
    """Step 4: the controller on ``params_files`` (in order, as ros2 run takes them) against the hidden rig.

    Returns the probe's raw controller records and truths, and the controller's parameters ``READ_BACK``
    as the node has them. The probe reads only those two topics (a starved probe slows the lockstep run
    through the sim's flow control), drained every few ms without the executor (``drain_until``), transient
    local: a reader matched after the run's start is sent its history (the writers keep 10000 records), so
    the sim need not wait for it.
    """
    from std_msgs.msg import Float64MultiArray

    late_joiner = late_joiner_qos()
    probe = Probe(ros_context)
    try:
        internals = probe.record(CONTROLLER_STATE, Float64MultiArray, qos=late_joiner, raw=True)
        truths = probe.record(GROUND_TRUTH, Float64MultiArray, qos=late_joiner, raw=True)
        files = [item for path in params_files for item in ("--params-file", str(path))]
        controller = launcher.start("fjr_controller", "--ros-args", *files)
        probe.drain_until(probe.subscriptions[0].get_publisher_count, timeout=30.0, what="the controller's records")
        values = dict(zip(READ_BACK, probe.get_parameters("fjr_controller", *READ_BACK), strict=True))
        sim = launcher.start("fjr_plant_sim", "--ros-args", "--params-file", str(hidden), "-p", "start_subscribers:=1")
        probe.drain_until(lambda: not sim.running(), timeout=600.0, what="the tracking run")
        assert sim.wait(5.0) == 0, sim.output
        steps = round(HIDDEN["duration"] / HIDDEN["period"])
        try:
            probe.drain_until(
                lambda: len(internals) >= steps and len(truths) >= steps, timeout=60.0, what="the last records"
            )
        except TimeoutError as exc:
            raise AssertionError(f"{exc}: got {len(internals)} controller records, {len(truths)} truths") from exc
        assert controller.stop(signal.SIGINT, timeout=30.0) == 0, controller.output
    finally:
        probe.close()
    return internals, truths, values


READ_BACK = ("link_inertia", "stiffness", "mass", "motor_coulomb", "lambda", "eta", "effort_limit", "state_estimator")


def true_error(internals, truths):
    """(t, true link angle - yd, u) at every state both records have: the controller's yd at a state's
    stamp against the true angle at that time, and the command it sent."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    x1 = {}
    for raw in truths:
        r = unpack_record(deserialize_message(raw, Float64MultiArray))
        x1[record_stamp_ns(r)] = r["x1"]
    rows = []
    for raw in internals:
        r = unpack_record(deserialize_message(raw, Float64MultiArray))
        stamp = record_stamp_ns(r)
        if stamp in x1:
            rows.append((r["t"], x1[stamp] - r["yd"], r["u"]))
    rows.sort()
    return tuple(np.array(column) for column in zip(*rows, strict=True))


def test_bring_up_a_hidden_rig_from_one_excitation_run_to_tracking(launcher, ros_context, tmp_path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    hidden = tmp_path / "hidden_rig.yaml"
    hidden.write_text(yaml.safe_dump({"fjr_plant_sim": {"ros__parameters": HIDDEN}}))
    bag, identified, twin, tuned = (tmp_path / n for n in ("excitation", "identified.yaml", "twin.yaml", "tuned.yaml"))
    phases = {}

    # 1. Record an excitation run.
    start = time.monotonic()
    commands = record_excitation_run(launcher, ros_context, hidden, bag)
    phases["excitation run"] = time.monotonic() - start
    efforts = [deserialize_message(c, JointState).effort[0] for c in commands]
    assert max(abs(u) for u in efforts) <= 2.0

    # 2. Identify: the nominal model, the twin (with the stds) and nothing else read from the truth.
    start = time.monotonic()
    out = fjr("identify", bag, "--json", "--output", identified, "--scenario", twin)
    phases["fjr identify"] = time.monotonic() - start
    result = json.loads(out.stdout)
    errors = {name: result[name]["value"] / value - 1.0 for name, value in truth(RIG).items()}
    rel_std = {k: result[k]["std"] / result[k]["value"] for k in errors}
    print(
        "bring-up, identified against the truth (std): "
        + ", ".join(f"{k} {100 * v:+.3f} % ({100 * rel_std[k]:.3f} %)" for k, v in errors.items())
    )
    assert all(abs(v) < 0.01 for v in errors.values()), errors
    assert result["motor_coulomb"]["value"] == pytest.approx(MOTOR_COULOMB, rel=0.1)
    assert result["motor_friction"]["value"] == pytest.approx(TRUE_B3, rel=0.1)
    assert result["fit"]["delay_periods"] == 1
    scenario = load_scenario(twin)
    assert scenario.rig.stamp_jitter == pytest.approx(STAMP_JITTER, rel=0.2) and scenario.rig.delay_periods == 1
    assert scenario.rig.encoder_counts == 4096 and scenario.rig.plant == scenario.controller.nominal
    assert scenario.controller.friction.motor_coulomb == result["motor_coulomb"]["value"]
    # The stds the tune widens its plants by: the fit's own (mass's is M g L's over g L).
    assert set(scenario.model_std) == set(MODEL_STD_NAMES)
    assert scenario.model_std["stiffness"] == result["stiffness"]["std"] > 0.0
    n = scenario.controller.nominal
    assert scenario.model_std["mass"] * n.gravity * n.com_length == pytest.approx(result["mgl"]["std"], rel=1e-12)

    # 3. Tune on the twin: the user's controller with the identified model on top, as it will run.
    start = time.monotonic()
    # Two trials (the user's gains first), the twin and one corner widened by the stds, 3 s each: a smoke-size tune.
    tune_args = ["--budget", "2", "--batch", "2", "--perturbations", "1", "--duration", "3", "--window", "1"]
    out = fjr("tune", twin, "--params-file", MY_RIG, "--params-file", identified, *tune_args, "--output", tuned)
    phases["fjr tune"] = time.monotonic() - start
    print(out.stdout.strip().splitlines()[-2])
    # The twin's plants were widened by its stds: w_p = 0.3 + 3 std_p / p on I, K and M (as printed, 3 digits).
    widened = re.search(r"perturbed by link_inertia \+-(\S+) %, stiffness \+-(\S+) %, mass \+-(\S+) %", out.stdout)
    assert widened is not None, out.stdout
    for name, printed in zip(("link_inertia", "stiffness", "mass"), widened.groups(), strict=True):
        width = 0.3 + 3.0 * scenario.model_std[name] / getattr(n, name)
        assert float(printed) == pytest.approx(100.0 * width, rel=5e-3) and width > 0.3, name
    gains = yaml.safe_load(tuned.read_text())["fjr_controller"]["ros__parameters"]

    # 4. Run: the user's file, the identified model (the twin's controller section is the same), the gains.
    start = time.monotonic()
    internals, truths, values = run_tracking(launcher, ros_context, hidden, (MY_RIG, twin, tuned))
    phases["tracking run"] = time.monotonic() - start
    print("bring-up phases (s): " + ", ".join(f"{k} {v:.1f}" for k, v in phases.items()))
    # The three files as the node took them: the identified model, the tuned gains, the rest the user's.
    own = load_scenario(MY_RIG).controller_params
    assert values["stiffness"] == result["stiffness"]["value"] != own["stiffness"]
    assert values["mass"] * 9.81 * 0.02 == pytest.approx(result["mgl"]["value"], rel=1e-12)
    assert values["motor_coulomb"] == result["motor_coulomb"]["value"]
    assert (values["lambda"], values["eta"]) == (gains["lambda"], gains["eta"])
    assert (values["effort_limit"], values["state_estimator"]) == (own["effort_limit"], own["state_estimator"])
    t, e, efforts = true_error(internals, truths)
    assert np.all(np.isfinite(efforts)) and np.max(np.abs(efforts)) <= 2.0
    window = t >= HIDDEN["duration"] - 2.0
    assert window.sum() >= 1900, window.sum()
    rms = float(np.sqrt(np.mean(e[window] ** 2)))
    print(f"bring-up over DDS: RMS true error {rms:.3g} rad over the last 2 s, peak |u| {np.max(np.abs(efforts)):.3g}")
    assert rms < TARGET, f"RMS true error {rms:.3g} rad over the last 2 s"
    assert np.max(np.abs(e)) < 1.0  # never diverging
