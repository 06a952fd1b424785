"""The controller's fault handling: bad states, stamps that repeat or go back, arming, shutdown, the node-level
safety property. One fjr_controller process per test (as ros2 run starts it), a private domain each;
the in-test probe is the rig. Commands are compared bit for bit with the core fed only the good states.
"""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from harness.faults import FED, bad_states, check_command, stamp_ns, state_msg

from fjr_control.core import FlexibleJointController
from fjr_control.core.errors import ImplausibleStateError
from fjr_control.parameters import controller_config
from fjr_control.wire import Layout

PERIOD_NS = 100_000  # 0.1 ms; stamps stay below 1 s so t is exact in either stamp arithmetic


def record(msg):
    return Layout.unpack(msg.layout.dim[0].label, msg.data)


def reference(**params):
    return FlexibleJointController(controller_config(params))


def test_bad_states_get_no_command_and_leave_the_estimates_alone(launcher, rig):
    controller = launcher.start("fjr_controller")
    rig.wait_ready()
    core = reference()
    rng = np.random.default_rng(7)
    u_prev = None
    good = bad = 0
    kinds = bad_states(0)
    for k in range(4):  # 20 bad states: every kind once (each is a unit test of core/handler.py too)
        stamp = k * PERIOD_NS
        # Five bad states (cycling through every kind), stamped like the good one that follows:
        # below the queue depth, and the good one's command proves them all handled.
        for kind, msg in [kinds[(5 * k + i) % len(kinds)] for i in range(5)]:
            msg.header.stamp = state_msg(stamp).header.stamp
            rig.pub.publish(msg)
            FED[kind] += 1
            bad += 1
        x = rng.normal(0.0, 0.01, size=4)
        effort = (0.0, 0.0 if u_prev is None else u_prev)
        u = rig.exchange(state_msg(stamp, x, effort=effort))
        good += 1
        expected = core.step(x, stamp * 1e-9, u_applied=u_prev)
        assert u == expected.u  # bit for bit: the bad states changed nothing
        check_command(u, 1.0e6, "controller bad states")
        rig.sync_records(good)
        row = record(rig.records[-1])
        assert (row["f_hat"], row["m_hat"]) == (expected.f_hat, expected.m_hat)
        u_prev = u
    assert len(rig.commands) == good and len(rig.records) == good
    # Counted and reported on diagnostics (steady 1 s timer), with a WARN while they came.
    rig.probe.spin_until(lambda: rig.counter("bad_state") == bad, timeout=5.0, what=f"diagnostics bad_state {bad}")
    levels = {s.level for m in rig.diagnostics for s in m.status}
    assert b"\x01" in levels or 1 in levels, levels
    assert rig.counter("steps") == good
    # The warning is throttled: far fewer lines than bad states.
    warnings = [line for line in controller.output.splitlines() if "bad_state:" in line]
    assert 1 <= len(warnings) < bad // 5, len(warnings)
    assert controller.stop(signal.SIGTERM) == 0
    assert f"bad_state {bad}," in controller.output


def test_stamps_that_repeat_or_go_back(launcher, rig):
    # time_jump_restart 2 ms so the test's stamps stay below 1 s.
    launcher.start("fjr_controller", "--ros-args", "-p", "time_jump_restart:=0.002")
    rig.wait_ready()
    x = np.array([0.02, 0.1, 0.02, 0.1])
    core = reference(time_jump_restart=0.002)

    def good(stamp, core=None):
        u = rig.exchange(state_msg(stamp, x))
        if core is not None:
            assert u == core.step(x, stamp * 1e-9, u_applied=None if not core.started else 0.0).u
        return u

    for k in range(5):
        good(k * PERIOD_NS, core)
    # A repeat of the last stamp: the same command again, no second step (no new record).
    rig.sync_records(5)
    n_records = 5
    assert good(4 * PERIOD_NS) == rig.commands[-2].effort[0]
    FED["stamp repeated"] += 1
    # One stamp back (a stray old message): skipped, no command; the next good one goes on.
    rig.pub.publish(state_msg(2 * PERIOD_NS, x))
    FED["stamp back, single"] += 1
    good(5 * PERIOD_NS, core)
    rig.sync_records(n_records + 1)
    assert len(rig.records) == n_records + 1  # the repeat and the stray took no step
    # (The third stale stamp in a row and a jump back restart too: test/unit/test_handler.py.)
    # A gap forward of more than time_jump_restart (a stalled or restarted rig) restarts too:
    # no update law integrates across it.
    gap = reference()
    good(5 * PERIOD_NS + 3_000_000, gap)
    FED["stamp gap forward"] += 1
    good(6 * PERIOD_NS + 3_000_000, gap)
    # Never a step with dt <= 0 (dt = 0 only at a (re)start, t = 0), never a NaN.
    rig.sync_records(len(rig.commands) - 1)
    rows = [record(m) for m in rig.records]
    assert all(math.isfinite(v) for r in rows for v in r.values())
    assert all(r["dt"] > 0.0 or (r["dt"] == 0.0 and r["t"] == 0.0) for r in rows)
    assert sum(r["t"] == 0.0 for r in rows) == 2  # the start and the restart
    rig.probe.spin_until(lambda: rig.counter("restarts") == 1, timeout=5.0, what="restarts 1 on diagnostics")
    assert rig.counter("stale_stamp") == 1 and rig.counter("repeated_stamp") == 1


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_arming_and_shutdown_zero_effort(launcher, rig, sig):
    from std_srvs.srv import SetBool

    controller = launcher.start("fjr_controller")
    rig.wait_ready()
    x = np.array([0.02, 0.1, 0.02, 0.1])
    for k in range(3):
        assert rig.exchange(state_msg(k * PERIOD_NS, x)) != 0.0
    # Disarmed: zero effort at once (for the last stamp), then for every state; no step taken.
    n = len(rig.commands)
    assert rig.probe.call(SetBool, "/fjr_controller/enable", SetBool.Request(data=False)).success
    rig.probe.spin_until(lambda: len(rig.commands) > n, timeout=10.0, what="the zero command on disarm")
    assert rig.commands[-1].effort[0] == 0.0 and stamp_ns(rig.commands[-1]) == 2 * PERIOD_NS
    records = len(rig.records)
    for k in range(3, 8):
        assert rig.exchange(state_msg(k * PERIOD_NS, x)) == 0.0
    # Armed again: restarted (t = 0 at the next state, fresh estimates).
    assert rig.probe.call(SetBool, "/fjr_controller/enable", SetBool.Request(data=True)).success
    fresh = reference()
    assert rig.exchange(state_msg(8 * PERIOD_NS, x)) == fresh.step(x, 8 * PERIOD_NS * 1e-9).u
    rig.sync_records(records + 1)
    assert len(rig.records) == records + 1 and record(rig.records[-1])["t"] == 0.0
    # A signal: the last command is zero effort for the last stamp, clean exit.
    assert controller.stop(sig) == 0, controller.output
    rig.probe.spin_until(lambda: rig.commands[-1].effort[0] == 0.0, timeout=10.0, what="the last zero command")
    assert stamp_ns(rig.commands[-1]) == 8 * PERIOD_NS


def test_random_good_and_bad_states_over_dds_give_only_safe_commands(launcher, rig):
    """Node-level property: random states, gains and limits; every command finite and within the
    limit, exactly one command per good state and none for a bad one."""
    controller = launcher.start("fjr_controller")
    rig.wait_ready()
    rng = np.random.default_rng(2026)
    stamp = 0
    good = 0
    kinds = bad_states(0)
    for _ in range(2):  # the longer fuzz without DDS: test/unit/test_handler.py
        limit = float(10 ** rng.uniform(-3, 6))
        params = {
            "effort_limit": limit,
            "lambda": float(10 ** rng.uniform(0, 3.5)),
            "eta": float(10 ** rng.uniform(0, 4)),
            "gamma_f": float(rng.choice([0.0, 10 ** rng.uniform(-3, 9)])),
            "gamma_m": float(rng.choice([0.0, 10 ** rng.uniform(-9, 1)])),
            "m_hat_floor": float(10 ** rng.uniform(-6, -0.5)),
            "robust_gain": float(rng.choice([0.0, 10 ** rng.uniform(0, 9)])),
        }
        results = rig.probe.set_parameters("fjr_controller", **params)  # one at a time, each valid
        assert all(r.successful for r in results), [r.reason for r in results]
        run = 0
        for _ in range(40):
            stamp += int(rng.integers(1, 2000)) * 1000
            if rng.random() < 0.3 and run < 5:  # runs of bad states below the queue depth
                run += 1
                kind, msg = kinds[int(rng.integers(len(kinds)))]
                FED[kind] += 1
                msg.header.stamp = state_msg(stamp).header.stamp
                rig.pub.publish(msg)
                continue
            x = rng.normal(0.0, 10 ** rng.uniform(-3, 3), size=4)
            effort = (0.0, float(rng.normal(0.0, limit)))
            if not envelope_holds(params, x):  # outside the rig's envelope: a bad state, no command
                if run < 5:
                    run += 1
                    FED["state outside the envelope"] += 1
                    rig.pub.publish(state_msg(stamp, x, effort=effort))
                continue
            run = 0
            u = rig.exchange(state_msg(stamp, x, effort=effort))
            good += 1
            assert check_command(u, limit, "controller random"), (u, limit, params)
        # A good state last: the bad ones before it are handled before the parameters change
        # (topic and parameter service are separate channels, with no order between them).
        stamp += 1000
        u = rig.exchange(state_msg(stamp, rng.normal(0.0, 1e-3, size=4)))
        good += 1
        assert check_command(u, limit, "controller random"), (u, limit, params)
    assert len(rig.commands) == good
    assert controller.stop(signal.SIGTERM) == 0


def envelope_holds(params, x):
    try:
        reference(**params).envelope.check(x)
    except ImplausibleStateError:
        return False
    return True


def test_command_within_the_limit_with_m_hat_at_its_floor():
    """Core: m_hat pinned at its floor (tiny floor, adaptation driving it down): u finite, clipped."""
    rng = np.random.default_rng(3)
    hits = 0
    for floor in (1e-6, 1e-3, 0.05):
        limit = 2.0
        core = reference(m_hat_floor=floor, gamma_m=1.0e3, gamma_f=0.0, effort_limit=limit, basis_count=5)
        m_floor = floor * core.config.nominal.input_gain
        t = 0.0
        for _ in range(300):
            x = rng.normal(0.0, 0.3, size=4)  # inside the 2 N m envelope (deflection 2.7 rad)
            out = core.step(x, t, u_applied=float(rng.choice([-limit, limit])))
            t += 1e-3
            assert math.isfinite(out.u) and abs(out.u) <= limit
            assert out.m_hat >= m_floor
            hits += out.m_hat == m_floor
            check_command(out.u, limit, "core m_hat floor")
    assert hits > 50, hits  # the floor was really reached, many times
