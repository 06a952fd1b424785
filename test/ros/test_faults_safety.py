"""Safety over DDS: the six defects found by fuzzing, each reproduced against a real
fjr_controller (or fjr_plant_sim) process, as an outside tester found them.

1-2. One absurd but finite state (x1 = 1e6, 1e200, x4 = 1e200, x2 = +-1e308) gets no command, and
     every later good state is answered bit for bit as by a core controller that never saw it.
3-5. In-range parameters that cannot be built are refused with a reason; the node runs on.
6.   rclpy's own parameter service: an unknown type code no longer kills the node; '' is refused.
Plus: runaway estimates restart the controller with a zero command and an ERROR on diagnostics.
"""

from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np
import pytest
from harness.faults import FED, check_command, set_atomically, state_msg
from harness.launch import wait_for

from fjr_control.core import FlexibleJointController
from fjr_control.parameters import controller_config
from fjr_control.scenario import load_scenario

# The hand-tuned rig controller (test/fixtures/handtuned): the faults below were built for its
# basis_count 31 and its w_f. Passed by path to --params-file, as ros2 run takes it.
RIG_FILE = Path(__file__).resolve().parents[1] / "fixtures" / "handtuned" / "rig_1khz.yaml"
SHIPPED = Path(__file__).resolve().parents[2] / "config"  # the scenarios the package installs
AT_REST = {"reference_offset": 0.0, "reference_amplitude": 0.0}
PERIOD_NS = 1_000_000  # 1 ms, as the fuzz sent them


def start_rig_controller(launcher, **overrides):
    args = ["--ros-args", "--params-file", str(RIG_FILE)]
    for name, value in {**AT_REST, **overrides}.items():
        args += ["-p", f"{name}:={value!r}"]
    return launcher.start("fjr_controller", *args)


def rig_core(**overrides):
    params = dict(load_scenario(RIG_FILE).controller_params)
    params.update(AT_REST, **overrides)
    return FlexibleJointController(controller_config(params))


def test_one_absurd_state_gets_no_command_and_leaves_no_trace(launcher, rig):
    # End to end for one value; every value of the fuzz: test/unit/test_handler.py.
    index, value = 0, 1e200
    controller = start_rig_controller(launcher)
    rig.wait_ready()
    core = rig_core()
    rng = np.random.default_rng(index)
    u_prev = None
    answered = []
    for k in range(200):
        x = rng.normal(0.0, 1e-6, size=4)  # near rest: a healthy controller answers small torques
        effort = (0.0, 0.0 if u_prev is None else u_prev)
        if k == 100:
            bad = x.copy()
            bad[index] = value
            rig.pub.publish(state_msg(k * PERIOD_NS, bad, effort=effort))
            FED[f"absurd state x{index + 1}"] += 1
            continue  # the next good state's command proves it was handled
        u = rig.exchange(state_msg(k * PERIOD_NS, x, effort=effort))
        expected = core.step(x, k * PERIOD_NS * 1e-9, u_applied=u_prev)
        assert u == expected.u, (k, u, expected.u)  # bit for bit: the absurd state left nothing
        check_command(u, 2.0, "controller absurd state")
        answered.append(u)
        u_prev = u
    assert len(rig.commands) == 199  # none for the absurd state
    assert max(abs(u) for u in answered[100:]) < 1.0  # not pinned to +-2 N m
    rig.probe.spin_until(lambda: rig.counter("implausible_state") == 1, timeout=5.0, what="the fault count")
    assert controller.stop(signal.SIGTERM) == 0


def test_runaway_estimates_restart_with_zero_effort_and_an_error(launcher, rig):
    overrides = {"gamma_f": 1e12, "adaptation_on_saturation": "continue"}
    controller = start_rig_controller(launcher, **overrides)
    rig.wait_ready()
    assert rig.exchange(state_msg(0, np.zeros(4))) == 0.0
    # Plausible (0.5 rad) but with gamma_f = 1e12 one update would move w_f by ~1e16.
    u = rig.exchange(state_msg(PERIOD_NS, np.array([0.5, 0.0, 0.5, 0.0])))
    FED["state that drives the estimates past their bound"] += 1
    assert u == 0.0
    fresh = rig_core(**overrides)  # the next state is answered as by a controller just started
    for k in range(2, 12):
        x = np.array([1e-7 * k, 0.0, 1e-7 * k, 0.0])  # small enough for gamma_f = 1e12 to stay in bounds
        u = rig.exchange(state_msg(k * PERIOD_NS, x))
        assert u == fresh.step(x, k * PERIOD_NS * 1e-9, u_applied=None if k == 2 else 0.0).u
    rig.probe.spin_until(lambda: rig.counter("estimate_bound") == 1, timeout=5.0, what="the fault count")
    levels = {ord(s.level) if isinstance(s.level, bytes) else s.level for m in rig.diagnostics for s in m.status}
    assert 2 in levels, levels  # DiagnosticStatus.ERROR
    assert controller.stop(signal.SIGTERM) == 0


UNBUILDABLE = [
    # rclpy checks the descriptor's range first, with its own words.
    ({"link_inertia": 5e-324}, "link_inertia out of range Min: 1e-09"),
    ({"rotor_inertia": 5e-324}, "rotor_inertia out of range Min: 1e-09"),
    ({"basis_count": 2**62}, "basis_count out of range. Min: 1, Max: 10000"),
    ({"basis_count": 2**63 - 1}, "basis_count out of range. Min: 1, Max: 10000"),
    ({"stiffness": 1e308}, "stiffness of eq. (5)/(8) inf"),
]


def test_parameters_that_cannot_be_built_are_refused_and_the_node_lives(launcher, rig):
    controller = start_rig_controller(launcher)
    rig.wait_ready()
    for k, (values, words) in enumerate(UNBUILDABLE):  # one after the other, to one node
        (result,) = rig.probe.set_parameters("fjr_controller", **values)
        FED["parameter in range that cannot be built"] += 1
        assert not result.successful and words in result.reason, result.reason
        name = next(iter(values))
        before = load_scenario(RIG_FILE).controller_params[name]
        assert rig.probe.get_parameters("fjr_controller", name) == [before]
        assert rig.exchange(state_msg(k * PERIOD_NS, np.zeros(4))) == 0.0  # still alive and answering
    assert controller.process.poll() is None


def test_an_atomic_batch_that_cannot_be_built_is_refused(launcher, rig):
    controller = start_rig_controller(launcher)
    rig.wait_ready()
    result = set_atomically(rig.probe, "fjr_controller", stiffness=1e308, basis_count=32)
    FED["parameter batch that cannot be built"] += 1
    assert not result.successful and "stiffness" in result.reason, result.reason
    assert rig.probe.get_parameters("fjr_controller", "stiffness", "basis_count") == [7.47, 31]
    assert rig.exchange(state_msg(0, np.zeros(4))) == 0.0
    assert controller.process.poll() is None


def unknown_type_request(name):
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import SetParameters

    return SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(type=200))])


@pytest.mark.parametrize("node", ["fjr_controller", "fjr_plant_sim"])
def test_rclpys_own_parameter_faults_do_not_kill_the_node(launcher, probe, node):
    from rcl_interfaces.srv import SetParameters

    if node == "fjr_controller":
        process = start_rig_controller(launcher)
    else:
        process = launcher.start("fjr_plant_sim", "--ros-args", "-p", "mode:=realtime", "-p", "period:=0.01")
    client = probe.node.create_client(SetParameters, f"/{node}/set_parameters")
    probe.spin_until(client.service_is_ready, timeout=30.0, what="the parameter service")
    client.call_async(unknown_type_request("lambda" if node == "fjr_controller" else "command_timeout"))
    FED["parameter of an unknown type code"] += 1
    # rclpy raises inside its own service callback: logged with its traceback, and the node serves on.
    wait_for(lambda: "a callback raised" in process.output, timeout=20.0, what="the callback error line")
    line = next(line for line in process.output.splitlines() if "a callback raised" in line)
    assert "ValueError" in line and "[traceback:" in line and "parameter_service.py" in line, line
    # An empty name is refused (rclpy alone would declare it), and the node still answers.
    (result,) = probe.set_parameters(node, **{"": 1.0})
    FED["parameter with an empty name"] += 1
    assert not result.successful and "empty" in result.reason, result.reason
    assert probe.get_parameters(node, "") in ([], [None])  # not declared
    assert probe.get_parameters(node, "effort_limit")[0] > 0.0
    assert process.process.poll() is None
    assert process.stop(signal.SIGTERM) == 0


@pytest.mark.parametrize(
    ("param", "name"),
    [("mass:=1e308", "gravity_term"), ("period:=5e-324", "period"), ("link_inertia:=5e-324", "link_inertia")],
)
def test_the_sim_refuses_a_plant_it_cannot_build(launcher, param, name):
    process = launcher.start("fjr_plant_sim", "--ros-args", "-p", param)
    FED["start-up sim parameter that cannot be built"] += 1
    assert process.wait(60.0) == 2, process.output
    errors = [line for line in process.output.splitlines() if "error" in line]
    assert len(errors) == 1 and name in errors[0], process.output
    assert "Traceback" not in process.output


def test_the_envelope_is_finite_and_generous_for_every_shipped_scenario():
    """Each shipped scenario starts inside its own envelope, with ten turns of margin past yd."""
    for path in sorted(SHIPPED.glob("*.yaml")):
        scenario = load_scenario(path)
        env = FlexibleJointController(scenario.controller).envelope
        assert all(math.isfinite(v) for v in vars(env).values())
        env.check(np.array(scenario.rig.initial_state))
        reach = abs(scenario.controller.reference_offset) + abs(scenario.controller.reference_amplitude)
        assert env.position_limit >= reach + 20.0 * math.pi, path.name
