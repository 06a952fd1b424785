"""The rig's envelope over DDS: the envelope as parameters, the disarm after N implausible states in a
row (ERROR on diagnostics until re-activated), and a random fuzz of states and stamps that checks
safety (every command finite and within the limit) and recovery (good states answered as by a fresh
controller afterwards). One fjr_controller process per test; the probe is the rig."""

from __future__ import annotations

import math

import numpy as np
from harness.faults import FED, Rig, bad_states, check_command, stamp_ns, state_msg
from harness.lifecycle import change_state

from fjr_control.core import FlexibleJointController
from fjr_control.parameters import controller_config

PERIOD_NS = 100_000


def args(**params):
    out = ["--ros-args"]
    for name, value in params.items():
        out += ["-p", f"{name}:={value}"]
    return out


def diagnostics_level(rig):
    return rig.diagnostics[-1].status[0].level if rig.diagnostics else None


def test_n_implausible_states_in_a_row_disarm_until_activated_again(launcher, probe):
    from diagnostic_msgs.msg import DiagnosticStatus

    params = {"position_limit": 3.0, "implausible_disarm": 5}
    rig = Rig(probe)
    launcher.start("fjr_controller", *args(**params))
    rig.wait_ready()
    core = FlexibleJointController(controller_config(params))
    x = np.array([0.02, 0.1, 0.02, 0.1])
    far = np.array([3.5, 0.0, 3.5, 0.0])  # past position_limit, inside the derived envelope
    stamp = 0

    def good(expected_core):
        nonlocal stamp
        stamp += PERIOD_NS
        u = rig.exchange(state_msg(stamp, x))
        if expected_core is not None:
            assert u == expected_core.step(x, stamp * 1e-9, u_applied=0.0 if expected_core.started else None).u
        return u

    def implausible(n):
        nonlocal stamp
        for _ in range(n):
            stamp += PERIOD_NS
            rig.pub.publish(state_msg(stamp, far))
            FED["state past position_limit"] += 1

    good(core)
    implausible(4)  # one short of the rule: the next good state as if they never came
    assert good(core) != 0.0
    n = len(rig.commands)
    implausible(5)
    # Disarmed: zero effort at once (for the last good stamp), then zero to good states.
    probe.spin_until(lambda: len(rig.commands) > n, timeout=10.0, what="the zero command on disarm")
    assert rig.commands[-1].effort[0] == 0.0
    assert good(None) == 0.0 and good(None) == 0.0
    probe.spin_until(
        lambda: diagnostics_level(rig) == DiagnosticStatus.ERROR and rig.counter("envelope_disarmed") == "true",
        timeout=5.0,
        what="ERROR on diagnostics",
    )
    assert rig.counter("implausible_state") == 9
    # Re-activated: a fresh start at the next state, and diagnostics back to OK.
    assert change_state(probe, "deactivate") and change_state(probe, "activate")
    fresh = FlexibleJointController(controller_config(params))
    epoch = stamp + PERIOD_NS
    for _ in range(3):
        stamp += PERIOD_NS
        u = rig.exchange(state_msg(stamp, x))
        assert u == fresh.step(x, (stamp - epoch) * 1e-9, u_applied=0.0 if fresh.started else None).u
    probe.spin_until(
        lambda: diagnostics_level(rig) == DiagnosticStatus.OK and rig.counter("envelope_disarmed") == "false",
        timeout=5.0,
        what="OK on diagnostics",
    )


def test_saturation_disarms_to_zero_effort_with_an_error_until_armed_again(launcher, probe):
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_srvs.srv import SetBool

    # The law asks for far more than 1 mN m: every command clipped, 50 states fill the 5 ms window.
    params = {"effort_limit": 0.001, "reference_amplitude": 0.5, "gamma_f": 0.0, "gamma_m": 0.0}
    params.update(saturation_disarm=0.5, saturation_window=0.005)
    rig = Rig(probe)
    launcher.start("fjr_controller", *args(**params))
    rig.wait_ready()
    x = np.array([0.02, 0.1, 0.02, 0.1])
    core = FlexibleJointController(controller_config({k: v for k, v in params.items() if "saturation" not in k}))
    efforts = []
    for k in range(80):
        efforts.append(rig.exchange(state_msg(k * PERIOD_NS, x)))
        FED["state answered at the limit"] += 1
    clipped = [u for u in efforts if u != 0.0]
    assert all(abs(u) == 0.001 for u in clipped) and 45 <= len(clipped) <= 52, len(clipped)
    for k in range(5):  # the law's own commands until then
        assert efforts[k] == core.step(x, k * PERIOD_NS * 1e-9, u_applied=0.0 if core.started else None).u
    assert all(u == 0.0 for u in efforts[len(clipped) :])  # disarmed: zero effort from the trip on
    probe.spin_until(
        lambda: diagnostics_level(rig) == DiagnosticStatus.ERROR and rig.counter("saturation_disarmed") == "true",
        timeout=5.0,
        what="ERROR on diagnostics",
    )
    # Armed again: a fresh start, the watchdog counts from nothing.
    assert probe.call(SetBool, "/fjr_controller/enable", SetBool.Request(data=True)).success
    assert abs(rig.exchange(state_msg(80 * PERIOD_NS, x))) == 0.001
    probe.spin_until(lambda: rig.counter("saturation_disarmed") == "false", timeout=5.0, what="re-armed")


def test_random_states_and_stamps_give_only_safe_commands_and_the_controller_recovers(launcher, probe):
    rng = np.random.default_rng(2613)
    limit = 2.0
    params = {"effort_limit": limit, "position_limit": 20.0, "velocity_limit": 200.0, "implausible_disarm": 4}
    rig = Rig(probe)
    controller = launcher.start("fjr_controller", *args(**params))
    rig.wait_ready()
    kinds = bad_states(0)
    stamp = top = 10**9
    for _ in range(20):  # the longer fuzz without DDS: test/unit/test_handler.py
        # A burst of random inputs (below the queue depth), then a good state stamped after every
        # stamp so far, whose command proves the burst handled.
        for _ in range(int(rng.integers(1, 5))):
            roll = rng.random()
            step = int(rng.choice([0, 1, -1, 10, -10_000, 30_000])) * PERIOD_NS  # repeats, back, 3 s jumps
            stamp = max(stamp + step, 0)
            top = max(top, stamp)
            if roll < 0.25:
                kind, msg = kinds[int(rng.integers(len(kinds)))]
                msg.header.stamp = state_msg(stamp).header.stamp
                FED[kind] += 1
            elif roll < 0.5:
                big = rng.normal(0.0, 1.0, size=4) * 10 ** rng.uniform(2, 12)  # past the envelope
                msg = state_msg(stamp, big)
                FED["fuzz state past the envelope"] += 1
            else:
                x = rng.normal(0.0, 10 ** rng.uniform(-3, 0.5), size=4)
                msg = state_msg(stamp, x, effort=(0.0, float(rng.normal(0.0, 3.0))))
                FED["fuzz state, random stamp"] += 1
            rig.pub.publish(msg)
        stamp = top = top + int(rng.integers(1, 20)) * PERIOD_NS
        rig.pub.publish(state_msg(stamp, rng.normal(0.0, 1e-3, size=4)))
        probe.spin_until(
            lambda sentinel=stamp: any(stamp_ns(c) == sentinel for c in rig.commands[-8:]),
            timeout=10.0,
            what="the burst's answer",
        )
    assert len(rig.commands) >= 20
    for command in rig.commands:
        assert check_command(command.effort[0], limit, "controller fuzz"), command.effort[0]
    # Recovery: re-activated (the fuzz may have disarmed it), good states are answered bit for bit
    # as by a controller that never saw the fuzz.
    assert change_state(probe, "deactivate") and change_state(probe, "activate")
    fresh = FlexibleJointController(controller_config(params))
    epoch = stamp + PERIOD_NS
    u_prev = None
    for _ in range(30):
        stamp += PERIOD_NS
        x = rng.normal(0.0, 0.02, size=4)
        u = rig.exchange(state_msg(stamp, x, effort=(0.0, u_prev or 0.0)))
        expected = fresh.step(x, (stamp - epoch) * 1e-9, u_applied=u_prev)
        assert u == expected.u and math.isfinite(u) and abs(u) <= limit
        u_prev = u
    assert controller.running
