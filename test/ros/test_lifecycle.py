"""fjr_controller as a managed node, driven over DDS with the real lifecycle services
(lifecycle_msgs/srv/ChangeState and GetState, as ``ros2 lifecycle set`` calls them) and watched on
its TransitionEvent topic. The in-test probe is the rig; commands are compared bit for bit with the
core, started at the first state after activation.
"""

from __future__ import annotations

import numpy as np
import pytest
from harness.faults import Rig, stamp_ns, state_msg
from harness.lifecycle import change_state, get_state

from fjr_control.core import FlexibleJointController
from fjr_control.parameters import controller_config

PERIOD_NS = 100_000
X = np.array([0.02, 0.1, 0.02, 0.1])


def wait_for_commands(rig):
    rig.probe.spin_until(
        lambda: rig.pub.get_subscription_count() > 0 and rig.commands_sub.get_publisher_count() > 0,
        timeout=30.0,
        what="the configured controller's topics",
    )
    rig.probe.get_parameters("fjr_controller", "lambda")  # the round trip of Rig.wait_ready


def test_transitions_over_the_lifecycle_services(launcher, probe):
    from lifecycle_msgs.msg import TransitionEvent

    events = probe.record("/fjr_controller/transition_event", TransitionEvent)
    rig = Rig(probe)
    rig.commands_sub = probe.subscriptions[0]  # joint_commands
    controller = launcher.start("fjr_controller", "--ros-args", "-p", "autostart:=false")
    assert get_state(probe) == "unconfigured"
    assert rig.pub.get_subscription_count() == 0  # nothing built: no state is read

    assert change_state(probe, "configure")
    assert get_state(probe) == "inactive"
    wait_for_commands(rig)
    for k in range(3):  # inactive: zero effort to every state, no step taken
        assert rig.exchange(state_msg(k * PERIOD_NS, X)) == 0.0
    assert len(rig.records) == 0

    assert change_state(probe, "activate")
    assert get_state(probe) == "active"
    core = FlexibleJointController(controller_config({}))
    for k in range(3, 8):  # the reference starts at the first state after activation
        u = rig.exchange(state_msg(k * PERIOD_NS, X))
        # The probe reports zero applied effort (state_msg's default), as the core is told here.
        expected = core.step(X, k * PERIOD_NS * 1e-9, u_applied=0.0 if core.started else None)
        assert u == expected.u and u != 0.0

    # Deactivate: zero effort at once for the last stamp, then zero to every state.
    n = len(rig.commands)
    assert change_state(probe, "deactivate")
    probe.spin_until(lambda: len(rig.commands) > n, timeout=10.0, what="the zero command on deactivate")
    assert rig.commands[-1].effort[0] == 0.0 and stamp_ns(rig.commands[-1]) == 7 * PERIOD_NS
    assert rig.exchange(state_msg(8 * PERIOD_NS, X)) == 0.0

    # Activated again: a fresh start (t = 0, estimates re-initialised), however long the pause was.
    assert change_state(probe, "activate")
    fresh = FlexibleJointController(controller_config({}))
    stamp = 5_000_000_000  # 5 s later: no time-jump restart counted, the pause is not a jump
    assert rig.exchange(state_msg(stamp, X)) == fresh.step(X, stamp * 1e-9).u

    # A transition not allowed from here is refused and changes nothing.
    assert not change_state(probe, "cleanup")
    assert get_state(probe) == "active"
    assert change_state(probe, "deactivate") and change_state(probe, "cleanup")
    assert get_state(probe) == "unconfigured"
    probe.spin_until(lambda: rig.pub.get_subscription_count() == 0, timeout=10.0, what="joint_states dropped")

    probe.spin_until(lambda: len(events) >= 12, timeout=10.0, what="12 transition events")
    labels = [(e.start_state.label, e.goal_state.label) for e in events]
    for step in (
        ("unconfigured", "configuring"),
        ("configuring", "inactive"),
        ("inactive", "activating"),
        ("activating", "active"),
        ("active", "deactivating"),
        ("deactivating", "inactive"),
        ("inactive", "cleaningup"),
        ("cleaningup", "unconfigured"),
    ):
        assert step in labels, labels

    # Shutdown over the service ends the process cleanly.
    assert change_state(probe, "shutdown")
    assert controller.wait(10.0) == 0, controller.output


def test_configure_refuses_bad_parameters_and_succeeds_once_fixed(launcher, probe):
    controller = launcher.start("fjr_controller", "--ros-args", "-p", "autostart:=false", "-p", "lambda:=0.0")
    assert get_state(probe) == "unconfigured"
    assert not change_state(probe, "configure")
    assert get_state(probe) == "unconfigured"
    # Unconfigured, a parameter change is checked as always (a bad one is refused) and kept.
    assert not probe.set_parameters("fjr_controller", **{"lambda": -1.0})[0].successful
    results = probe.set_parameters("fjr_controller", **{"lambda": 700.0})
    assert results[0].successful, results[0].reason
    assert change_state(probe, "configure") and change_state(probe, "activate")
    assert get_state(probe) == "active"
    assert controller.running
    assert "configure refused" in controller.output


def test_autostart_runs_as_before_and_a_signal_shuts_down_with_zero_effort(launcher, probe):
    rig = Rig(probe)
    controller = launcher.start("fjr_controller")
    rig.wait_ready()
    assert get_state(probe) == "active"
    for k in range(3):
        assert rig.exchange(state_msg(k * PERIOD_NS, X)) != 0.0
    assert controller.stop() == 0, controller.output
    probe.spin_until(lambda: rig.commands[-1].effort[0] == 0.0, timeout=10.0, what="the last zero command")
    assert stamp_ns(rig.commands[-1]) == 2 * PERIOD_NS


def test_warm_start_round_trip_corrupt_and_incompatible_files(launcher, probe, tmp_path):
    from dataclasses import replace

    from fjr_control.core import warmstart

    path = tmp_path / "learnt.json"
    rig = Rig(probe)
    controller = launcher.start("fjr_controller", "--ros-args", "-p", f"estimates_file:={path}")
    rig.wait_ready()
    config = controller_config({})
    core = FlexibleJointController(config)
    rng = np.random.default_rng(13)
    stamp, u_prev = 0, None

    def exchange(core):
        # The node's time is (stamp - first stamp since activation) * 1e-9: fed the same, the core
        # is bit for bit the node's.
        nonlocal stamp, u_prev
        stamp += PERIOD_NS
        if not core.started:
            exchange.epoch = stamp
        x = rng.normal(0.0, 0.01, size=4)
        u = rig.exchange(state_msg(stamp, x, effort=(0.0, u_prev or 0.0)))
        t = (stamp - exchange.epoch) * 1e-9
        assert u == core.step(x, t, u_applied=u_prev if core.started else None).u
        u_prev = u
        return u

    for _ in range(20):
        exchange(core)
    assert np.any(core.law.w_f != 0.0)
    # Deactivate writes the learnt state: exactly the core's.
    assert change_state(probe, "deactivate")
    probe.spin_until(path.exists, timeout=10.0, what="the learnt-state file")
    saved = warmstart.load(path)
    assert np.array_equal(saved.w_f, core.law.w_f) and np.array_equal(saved.w_m, core.law.w_m)
    assert saved.integral_e == core.law.integral_e

    # Activate loads it: the node answers as a core restored from the file.
    assert change_state(probe, "activate")
    warm = FlexibleJointController(config)
    warmstart.restore(warm, saved)
    u_prev = None
    for _ in range(3):
        exchange(warm)

    # A corrupt file: one line, and a cold start (answers as a fresh core).
    assert change_state(probe, "deactivate")
    path.write_text('{"format": "fjr_control learnt state", "version": 1, "w_f": [1.0,')
    assert change_state(probe, "activate")
    u_prev = None
    exchange(FlexibleJointController(config))
    assert "learnt state refused, cold start" in controller.output

    # An incompatible file (another basis): refused, cold start.
    assert change_state(probe, "deactivate")
    other = FlexibleJointController(replace(config, basis_count=config.basis_count + 2))
    warmstart.save(path, warmstart.capture(other))
    assert change_state(probe, "activate")
    u_prev = None
    cold = FlexibleJointController(config)
    exchange(cold)
    exchange(cold)
    assert controller.output.count("learnt state refused, cold start") == 2
    assert "basis_count" in controller.output
    assert controller.running


def health(rig):
    """The values of the latest health status on diagnostics, and its level."""
    for msg in reversed(rig.diagnostics):
        for status in msg.status:
            if status.name.endswith(": health"):
                return status.level, {kv.key: kv.value for kv in status.values}
    return None, {}


def test_health_on_diagnostics(launcher, probe):
    from diagnostic_msgs.msg import DiagnosticStatus

    rig = Rig(probe)
    launcher.start("fjr_controller", "--ros-args", "-p", "effort_limit:=1.0e6")
    rig.wait_ready()
    rng = np.random.default_rng(5)
    deflections = []
    for k in range(200):
        x = rng.normal(0.0, 1e-3, size=4)
        deflections.append(abs(x[0] - x[2]))
        rig.exchange(state_msg(k * PERIOD_NS, x))
    n = len(rig.diagnostics)

    def idle_after_steps():  # a status without steps after the last state: every step is reported
        later = rig.diagnostics[n:]
        return later and float(health(rig)[1].get("step_rate", "1")) == 0.0

    probe.spin_until(idle_after_steps, timeout=10.0, what="a health status after the steps")
    # Every step is in the status of the period it came in.
    seen = [
        {kv.key: kv.value for kv in s.values}
        for m in rig.diagnostics
        for s in m.status
        if s.name.endswith(": health") and float({kv.key: kv.value for kv in s.values}["step_rate"]) > 0.0
    ]
    for values in seen:
        assert 0.0 < float(values["step_time_p50_ms"]) <= float(values["step_time_p99_ms"])
        assert 0.0 <= float(values["saturated_share"]) <= 1.0
        assert float(values["max_deflection"]) <= max(deflections) * (1 + 1e-5)
        assert float(values["state_period_ms"]) == pytest.approx(0.1)  # the stamps' 0.1 ms
        assert float(values["state_period_p99_ms"]) == pytest.approx(0.1)
        assert values["lost_share"] in ("nan", "0")  # nan until the period is learnt from 100 intervals
        assert float(values["m_hat_rms"]) > 0.0 and values["lifecycle_state"] == "active"
    assert max(float(v["max_deflection"]) for v in seen) == pytest.approx(max(deflections), rel=1e-5)
    level, values = health(rig)
    assert level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
