"""The bring-up over DDS: fjr_controller in excitation mode, fjr_plant_sim (lockstep, a rig 30 % off the
nominal model, 4096-count encoders, differenced velocities, one period of delay, noise, 50 us of stamp
jitter and Coulomb friction on the motor) and fjr_recorder as separate processes; then ``fjr identify`` on
the recorded bag meets the 3 % bound, and its digital twin loads as a scenario."""

import json
import signal

import pytest
from harness.bags import fjr
from harness.identification import MOTOR_COULOMB, STAMP_JITTER, TRUE, TRUE_B1, TRUE_B3, truth
from harness.launch import PREFIX
from harness.probe import Probe

from fjr_control.scenario import load_scenario
from fjr_control.wire import JOINT_COMMANDS, JOINT_STATES

SCENARIO = PREFIX / "share" / "fjr_control" / "config" / "rig_1khz.yaml"
DURATION = 21.0  # s: the default 20 s sweep and 1 s of its free response


def ros_value(value):
    """A -p value: floats always with a mantissa dot (YAML reads 2e-05 as a string)."""
    return f"{value:.12e}" if isinstance(value, float) else str(value)


def test_an_excitation_run_recorded_over_dds_identifies_the_rig(launcher, ros_context, tmp_path):
    from sensor_msgs.msg import JointState

    bag = tmp_path / "excitation"
    sim_params = {
        "mode": "lockstep", "period": 1e-3, "duration": DURATION, "effort_limit": 2.0, "command_timeout": 0.0,
        "encoder_counts": 4096, "velocity_source": "difference", "delay_periods": 1, "noise_std": 5e-4, "seed": 3,
        "link_inertia": TRUE.link_inertia, "stiffness": TRUE.stiffness, "rotor_inertia": TRUE.rotor_inertia,
        "mass": TRUE.mass, "link_friction": TRUE_B1, "motor_friction": TRUE_B3, "start_subscribers": 2,
        "stamp_jitter": STAMP_JITTER, "motor_coulomb": MOTOR_COULOMB,
    }  # fmt: skip
    probe = Probe(ros_context)
    try:
        commands = probe.record(JOINT_COMMANDS, JointState)
        recorder = launcher.start("fjr_recorder", "--ros-args", "-p", f"output:={bag}")
        # The recorder subscribes each topic once it has a publisher (and is sent the writers'
        # history then): up is all it needs to be before the run.
        probe.spin_until(lambda: "recording" in recorder.output, timeout=60.0, what="fjr_recorder up")
        # The controller's defaults: the nominal model is the (wrong) default one, 2 N m as on the real rig.
        controller = launcher.start(
            "fjr_controller", "--ros-args", "-p", "control_mode:=excitation", "-p", "effort_limit:=2.0"
        )
        # The recorder reads joint_states only once the sim publishes it: the controller's reader alone here.
        probe.spin_until(
            lambda: probe.node.count_subscribers(JOINT_STATES) >= 1, timeout=60.0, what="fjr_controller to subscribe"
        )
        args = [item for name, value in sim_params.items() for item in ("-p", f"{name}:={ros_value(value)}")]
        sim = launcher.start("fjr_plant_sim", "--ros-args", *args)
        probe.spin_until(lambda: not sim.running(), timeout=400.0, what="the 21 s excitation run")
        assert sim.wait(5.0) == 0, sim.output
        final_ns = round(DURATION * 1e9)

        def last_stamp():
            return max((c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for c in commands), default=-1)

        # The probe reads the same reliable topic: once it has the last command, the recorder has it too.
        # A wait, not a bound: under load the probe (message objects, ~0.3 ms a message) lags the run.
        probe.spin_until(lambda: last_stamp() >= final_ns, timeout=120.0, what="the last command")
        assert recorder.stop(signal.SIGINT, timeout=30.0) == 0, recorder.output
        controller.stop(signal.SIGINT, timeout=30.0)
    finally:
        probe.close()
    assert max(abs(c.effort[0]) for c in commands) <= 2.0
    out = fjr("identify", bag, "--json", "--output", tmp_path / "nominal.yaml", "--scenario", tmp_path / "twin.yaml")
    result = json.loads(out.stdout)
    errors = {name: result[name]["value"] / value - 1.0 for name, value in truth().items()}
    print(
        "fjr identify over DDS, error against the truth: "
        + ", ".join(f"{k} {100 * v:+.3f} %" for k, v in errors.items())
    )
    assert all(abs(v) < 0.03 for v in errors.values()), errors
    assert result["motor_coulomb"]["value"] == pytest.approx(MOTOR_COULOMB, rel=0.1)
    assert result["fit"]["delay_periods"] == 1
    twin = load_scenario(tmp_path / "twin.yaml")
    assert twin.rig.stamp_jitter == pytest.approx(STAMP_JITTER, rel=0.2) and twin.rig.delay_periods == 1
    assert twin.controller.friction.motor_coulomb == result["motor_coulomb"]["value"]
    # The bring-up's last step: the scenario's gains with the identified model, as --params-file takes it.
    names = ("link_inertia", "stiffness", "rotor_inertia", "mass", "lambda", "effort_limit")
    launcher.start(
        "fjr_controller", "--ros-args", "--params-file", str(SCENARIO), "--params-file", str(tmp_path / "nominal.yaml")
    )
    probe = Probe(ros_context, "probe2")
    try:
        values = dict(zip(names, probe.get_parameters("fjr_controller", *names), strict=True))
    finally:
        probe.close()
    assert values["stiffness"] == result["stiffness"]["value"]
    assert values["mass"] * 9.81 * 0.02 == pytest.approx(result["mgl"]["value"], rel=1e-12)
    # The rest from the scenario: its gains (not the default lambda of 700) and its 2 N m.
    own = load_scenario(SCENARIO).controller_params
    assert own["lambda"] != 700.0 and own["effort_limit"] == 2.0
    assert (values["lambda"], values["effort_limit"]) == (own["lambda"], own["effort_limit"])
