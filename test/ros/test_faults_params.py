"""Parameter faults: NaN, inf, out of range, wrong type, a read-only change and a delete are
refused with a reason; a refused change leaves every value as it was; an atomic batch with one bad
value changes nothing. Over the parameter services of the running nodes, as ros2 param would."""

from __future__ import annotations

import math

import numpy as np
from harness.faults import FED, set_atomically, state_msg

from fjr_control.parameters import CONTROLLER_SPECS, SIM_SPECS
from fjr_control.wire import JOINT_COMMANDS, JOINT_STATES

# name -> bad values and the kind each stands for
CONTROLLER_BAD = {
    "lambda": [(math.nan, "nan"), (math.inf, "inf"), (-math.inf, "inf"), (-1.0, "out of range"), (0.0, "out of range")],
    "eta": [(math.nan, "nan"), ("fast", "wrong type"), (2000, "wrong type"), (True, "wrong type")],
    "effort_limit": [(math.inf, "inf"), (0.0, "out of range"), (-2.0, "out of range"), ([1.0], "wrong type")],
    "gamma_m": [(-1e-9, "out of range"), (math.nan, "nan")],
    "basis_count": [(0, "out of range"), (-3, "out of range"), (1.5, "wrong type"), ("300", "wrong type")],
    "control_mode": [("lqr", "out of range"), (1, "wrong type")],
    "model_feedforward": [("yes", "wrong type"), (1, "wrong type")],
    "m_hat_floor": [(20.0, "out of range")],  # above m_hat_ceiling (10)
    "ros2_control_topic": [("other", "read-only")],
    "saturation_disarm": [(1.5, "out of range"), (-0.1, "out of range")],
    "saturation_window": [(0.0, "out of range")],
}


def all_values(probe, node, names):
    return dict(zip(names, probe.get_parameters(node, *names), strict=True))


def test_controller_refuses_bad_parameters_and_keeps_every_value(launcher, probe):
    from sensor_msgs.msg import JointState

    launcher.start("fjr_controller")
    commands = probe.record(JOINT_COMMANDS, JointState)
    rig = probe.node.create_publisher(JointState, JOINT_STATES, 10)
    probe.spin_until(lambda: rig.get_subscription_count() > 0, timeout=30.0, what="the controller")
    names = [spec.name for spec in CONTROLLER_SPECS]
    before = all_values(probe, "fjr_controller", names)
    x = np.array([0.02, 0.1, 0.02, 0.1])
    k = [0]

    def command():
        k[0] += 1
        n = len(commands)
        rig.publish(state_msg(k[0] * 100_000, x))
        probe.spin_until(lambda: len(commands) > n, timeout=10.0, what="a command")
        return commands[-1].effort[0]

    u0 = command()
    assert abs(u0) > 1e4  # far above the 2 N m limit tried below

    for name, bad in CONTROLLER_BAD.items():
        for value, kind in bad:
            (result,) = probe.set_parameters("fjr_controller", **{name: value})
            FED[f"parameter {kind}"] += 1
            assert not result.successful, (name, value)
            assert result.reason and (name in result.reason or "type" in result.reason), result.reason
    # A delete (a parameter without a value) is refused too: lambda stays declared.
    (result,) = probe.set_parameters("fjr_controller", **{"lambda": None})
    FED["parameter delete"] += 1
    assert not result.successful and result.reason, result.reason  # "Static parameter cannot be undeclared"
    assert all_values(probe, "fjr_controller", names) == before

    # An atomic batch with one bad value changes nothing, not even its good values ...
    result = set_atomically(probe, "fjr_controller", eta=1500.0, effort_limit=2.0, gamma_f=math.nan)
    FED["parameter batch with one bad value"] += 1
    assert not result.successful and "gamma_f" in result.reason, result.reason
    assert all_values(probe, "fjr_controller", names) == before
    assert abs(command()) > 2.0  # the law still runs with the old limit
    # ... and the same batch without the bad value applies, from the next step on.
    result = set_atomically(probe, "fjr_controller", eta=1500.0, effort_limit=2.0)
    assert result.successful, result.reason
    after = all_values(probe, "fjr_controller", names)
    assert {n for n in names if after[n] != before[n]} == {"eta", "effort_limit"}
    assert abs(command()) == 2.0


def test_sim_refuses_bad_parameters(launcher, probe):
    launcher.start("fjr_plant_sim", "--ros-args", "-p", "mode:=realtime", "-p", "period:=0.01")
    names = [spec.name for spec in SIM_SPECS]
    before = all_values(probe, "fjr_plant_sim", names)
    bad = [
        ("command_timeout", math.nan, "nan"),
        ("command_timeout", math.inf, "inf"),
        ("command_timeout", -0.1, "out of range"),
        ("command_timeout", "0.1", "wrong type"),
        ("period", 0.001, "read-only"),
        ("effort_limit", 5.0, "read-only"),
        ("command_timeout", None, "delete"),
    ]
    for name, value, kind in bad:
        (result,) = probe.set_parameters("fjr_plant_sim", **{name: value})
        FED[f"parameter {kind}"] += 1
        assert not result.successful and result.reason, (name, value)
    assert all_values(probe, "fjr_plant_sim", names) == before
    (result,) = probe.set_parameters("fjr_plant_sim", command_timeout=0.2)
    assert result.successful
    assert probe.get_parameters("fjr_plant_sim", "command_timeout") == [0.2]


def test_bad_start_up_values_exit_with_one_line(launcher):
    runs = [
        (launcher.start("fjr_controller", "--ros-args", "-p", "lambda:=fast"), "lambda", "wrong type"),
        (launcher.start("fjr_controller", "--ros-args", "-p", "effort_limit:=.inf"), "effort_limit", "inf"),
        (launcher.start("fjr_plant_sim", "--ros-args", "-p", "command_timeout:=.nan"), "command_timeout", "nan"),
        # A CPU list that reads as a number: the one line says how to quote it.
        (launcher.start("fjr_controller", "--ros-args", "-p", "cpu_affinity:=1"), "cpu_affinity", "unquoted string"),
    ]
    for process, name, kind in runs:
        FED[f"start-up parameter {kind}"] += 1
        assert process.wait(60.0) == 2, process.output
        errors = [line for line in process.output.splitlines() if "error" in line]
        assert len(errors) == 1 and name in errors[0], process.output
        assert "Traceback" not in process.output
        if kind == "unquoted string":
            assert "cpu_affinity:='1'" in errors[0]
