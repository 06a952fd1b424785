"""fjr_controller and fjr_plant_sim over real DDS, each a separate process started as ros2 run would.

Every test runs in its own ROS_DOMAIN_ID; the launcher fixture stops every
process even when a test fails.
"""

from __future__ import annotations

import json
import math
import re
import signal

import numpy as np
import pytest
from harness.launch import PREFIX, logged_summary
from harness.messages import diagnostic_value, record_stamp_ns, stamp_ns, state_msg
from harness.messages import unpack_record as record

from fjr_control.wire import (
    CONTROLLER_STATE,
    DIAGNOSTICS,
    GROUND_TRUTH,
    JOINT_COMMANDS,
    JOINT_STATES,
    seconds_ns,
)

PAPER = str(PREFIX / "share" / "fjr_control" / "config" / "paper.yaml")


def truth_ns(msg) -> int:
    return record_stamp_ns(record(msg))


def test_lockstep_paper_experiment_converges_over_dds(launcher, probe):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    # Raw, and drained without the executor: the probe shares 2 cores with the two nodes and must not fall
    # behind them.
    states = probe.record(JOINT_STATES, JointState, raw=True)
    commands = probe.record(JOINT_COMMANDS, JointState, raw=True)
    internals = probe.record(CONTROLLER_STATE, Float64MultiArray, raw=True)
    controller = launcher.start("fjr_controller", "--ros-args", "--params-file", PAPER, "-p", "use_sim_time:=true")
    probe.drain_until(
        lambda: all(sub.get_publisher_count() for sub in probe.subscriptions[1:]),
        timeout=30.0,
        what="the controller's publishers",
    )
    # Two joint_states subscribers (controller and probe) before the first state, so the probe misses none.
    sim = launcher.start(
        "fjr_plant_sim", "--ros-args", "--params-file", PAPER, "-p", "duration:=1.0", "-p", "start_subscribers:=2"
    )
    periods = 10_000  # 1 s at 0.1 ms
    end_ns = periods * 100_000
    probe.drain_until(lambda: not sim.running(), timeout=150.0, what="the sim to finish its 1 s run")
    assert sim.wait(5.0) == 0, sim.output
    # The sim's own count: every state it published got its command (it counts only matching ones).
    summary = json.loads(re.search(r"lockstep: done at t = 1 s; (\{.*\})", sim.output).group(1))
    assert summary["states"] == summary["commands"] == periods + 1 and summary["ignored"] == 0

    def last_stamp(raw, msg_type):
        return raw and stamp_ns(deserialize_message(raw[-1], msg_type))

    def last_t(raw):
        return raw and record(deserialize_message(raw[-1], Float64MultiArray))["t"]

    # Each writer is ordered and reliable: once its last message is here, all of it is.
    probe.drain_until(
        lambda: len(states) >= periods + 1 and last_stamp(commands, JointState) == end_ns and last_t(internals) == 1.0,
        timeout=60.0,
        what=f"the last messages to reach the probe (got {len(states)} states, {len(commands)} commands, "
        f"{len(internals)} records)",
    )
    states = [deserialize_message(m, JointState) for m in states]
    commands = [deserialize_message(m, JointState) for m in commands]
    internals = [deserialize_message(m, Float64MultiArray) for m in internals]
    state_stamps = [stamp_ns(m) for m in states]
    command_stamps = [stamp_ns(m) for m in commands]
    # One state per period, 0 .. 1 s (resends only repeat one), one command answering each; the
    # controller answers a resent state again, so duplicates are at most the sim's resends.
    assert sorted(set(state_stamps)) == [k * 100_000 for k in range(periods + 1)]
    assert len(state_stamps) - (periods + 1) <= summary["resends"]
    assert set(command_stamps) <= set(state_stamps)
    assert len(command_stamps) - len(set(command_stamps)) <= summary["resends"] + summary["stale"]
    assert len(set(command_stamps)) >= periods  # the probe's command reader may match a moment late
    assert all(m.name == ["motor_joint"] and len(m.effort) == 1 for m in commands)

    rows = [record(m) for m in internals]
    t = np.array([r["t"] for r in rows])
    e = np.array([r["e"] for r in rows])
    assert abs(t[-1] - 1.0) < 1e-9 and np.all(np.diff(t) > 0)
    last_half = e[t >= 0.5]
    rms = float(np.sqrt(np.mean(last_half**2)))
    assert last_half.size == periods // 2 + 1 and rms < 1e-3, f"RMS error {rms} rad over the last half"
    # The controller keeps running until signalled; then its last command is zero effort.
    assert controller.running()
    n = len(probe.got[JOINT_COMMANDS])
    controller.stop(signal.SIGTERM)
    assert controller.process.returncode == 0, controller.output
    probe.drain_until(lambda: len(probe.got[JOINT_COMMANDS]) > n, timeout=30.0, what="the zero-effort last command")
    last = deserialize_message(probe.got[JOINT_COMMANDS][-1], JointState)
    assert last.effort[0] == 0.0 and stamp_ns(last) == end_ns


def test_lockstep_runs_are_deterministic(launcher, probe):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    runs = []
    for run in range(2):
        states = probe.record(f"run{run}/{JOINT_STATES}", JointState)
        truth = probe.record(f"run{run}/{GROUND_TRUTH}", Float64MultiArray)
        remap = tuple(
            arg
            for topic in (JOINT_STATES, JOINT_COMMANDS, GROUND_TRUTH)
            for arg in ("-r", f"{topic}:=run{run}/{topic}")
        )
        # The sim first (it waits for the controller), so the probe can match its writers before the run.
        sim = launcher.start(
            "fjr_plant_sim",
            "--ros-args",
            "--params-file",
            PAPER,
            "-p",
            "duration:=0.05",
            "-p",
            "noise_std:=1.0e-4",
            "-p",
            "start_subscribers:=2",
            *remap,
        )
        probe.drain_until(
            lambda readers=probe.subscriptions[-2:]: all(sub.get_publisher_count() for sub in readers),
            timeout=30.0,
            what="the sim's writers",
        )
        launcher.start("fjr_controller", "--ros-args", "--params-file", PAPER, *remap)
        probe.drain_until(lambda sim=sim: not sim.running(), timeout=60.0, what="a short lockstep run")
        assert sim.wait(5.0) == 0
        # The truth of the last state comes last on its (ordered, reliable) writer.
        try:
            probe.drain_until(
                lambda states=states, truth=truth: len(states) >= 501 and truth and truth_ns(truth[-1]) == 50_000_000,
                timeout=30.0,
                what="all states and the last ground truth",
            )
        except TimeoutError as exc:
            last = truth_ns(truth[-1]) if truth else None
            raise TimeoutError(f"{exc}: got {len(states)} states, {len(truth)} truths, the last at {last} ns") from exc
        # A resent state (its command was slow or lost at start-up) is the same message again.
        unique = {stamp_ns(m): (stamp_ns(m), *m.position, *m.velocity, *m.effort) for m in reversed(states)}
        assert len(states) - len(unique) <= json.loads(re.findall(r"\{.*\}", sim.output)[-1])["resends"]
        assert all((stamp_ns(m), *m.position, *m.velocity, *m.effort) == unique[stamp_ns(m)] for m in states)
        runs.append(sorted(unique.values()))
        # Ground truth goes with each state: same stamp, the true x before the measurement noise. The
        # truth reader may match the sim's writer a little after the run started: compare by stamp.
        by_stamp = {stamp_ns(m): m for m in states}
        rows = [record(m) for m in truth]
        assert len(rows) >= 250 and all(truth_ns(m) in by_stamp for m in truth)
        measured = np.array([by_stamp[truth_ns(m)].position for m in truth])
        noise = np.array([[r["x1"], r["x3"]] for r in rows]) - measured
        assert 0.5e-4 < noise.std() < 2e-4 and rows[-1]["m"] == pytest.approx(7.47 / (1.35e-4 * 2.16e-3))
        assert all(r["u_applied"] == by_stamp[truth_ns(m)].effort[1] for r, m in zip(rows, truth, strict=True))
    assert len(runs[0]) == 501
    assert runs[0] == runs[1]  # bit for bit, noise included (seeded)
    # And the same closed loop as the offline runner (the core without ROS), up to float round-off.
    from dataclasses import replace

    from fjr_control.closed_loop import run_closed_loop
    from fjr_control.scenario import load_scenario

    scenario = load_scenario(PAPER)
    offline = run_closed_loop(scenario.controller, replace(scenario.rig, noise_std=1.0e-4), duration=0.05)
    true_x = np.array([[r["x1"], r["x2"], r["x3"], r["x4"]] for r in rows])
    index = [truth_ns(m) // 100_000 for m in truth]
    expected = np.column_stack([offline.series[name][index] for name in ("x1", "x2", "x3", "x4")])
    assert np.allclose(true_x, expected, rtol=1e-9, atol=1e-12), np.max(np.abs(true_x - expected))


def test_controller_parameters_arming_and_bad_input(launcher, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool

    commands = probe.record(JOINT_COMMANDS, JointState)
    ros2_control = probe.record("effort_controller/commands", Float64MultiArray)
    diagnostics = probe.record(DIAGNOSTICS, DiagnosticArray)
    controller = launcher.start(
        "fjr_controller",
        "--ros-args",
        "--params-file",
        PAPER,
        "-p",
        "ros2_control_topic:=effort_controller/commands",
    )
    rig = probe.node.create_publisher(JointState, JOINT_STATES, 10)
    probe.spin_until(lambda: rig.get_subscription_count() > 0, timeout=30.0, what="the controller")
    k = [0]

    def exchange(**kwargs):
        """Publish the next state; return its command (the rig side of one period)."""
        stamp = k[0] * 1e-4
        k[0] += 1
        n = len(commands)
        rig.publish(state_msg(seconds_ns(stamp), **kwargs))
        probe.spin_until(lambda: len(commands) > n, timeout=10.0, what=f"the command for t = {stamp}")
        assert stamp_ns(commands[-1]) == round(stamp * 1e9)
        return commands[-1].effort[0]

    u0 = exchange()
    assert abs(u0) > 1e4  # the report's gains: ~1.7e5 N m at t = 0 (effort_limit 1e6)
    probe.spin_until(lambda: ros2_control and ros2_control[-1].data[0] == u0, timeout=10.0, what="ros2_control [u]")

    # A gain changed over the parameter service takes effect at the next step. LIMIT is below the
    # report's commands but not so far below that its estimates (f_hat ~ 1e13) pass their bound for it
    # (core/safety.py): at 2 N m they would, and the controller would restart with zero effort.
    LIMIT = 1.0e5
    (result,) = probe.set_parameters("fjr_controller", effort_limit=LIMIT)
    assert result.successful, result.reason
    assert abs(exchange()) == pytest.approx(LIMIT)
    (result,) = probe.set_parameters("fjr_controller", eta=1500.0)
    assert result.successful
    assert probe.get_parameters("fjr_controller", "eta") == [1500.0]

    # Invalid values are refused with a reason naming the parameter; the old value stays.
    for bad in (-1.0, 0.0, math.nan):
        (result,) = probe.set_parameters("fjr_controller", **{"lambda": bad})
        assert not result.successful and "lambda" in result.reason, result.reason
    assert probe.get_parameters("fjr_controller", "lambda") == [700.0]
    (result,) = probe.set_parameters("fjr_controller", control_mode="lqr")
    assert not result.successful and "control_mode" in result.reason
    (result,) = probe.set_parameters("fjr_controller", ros2_control_topic="other")
    assert not result.successful and "read-only" in result.reason
    (result,) = probe.set_parameters("fjr_controller", m_hat_floor=20.0)  # above the ceiling of 10
    assert not result.successful and "m_hat_ceiling" in result.reason
    assert abs(exchange()) == pytest.approx(LIMIT)  # still running with the old values
    # A basis change is accepted while running: the basis is rebuilt, the estimates re-initialised.
    (result,) = probe.set_parameters("fjr_controller", basis_count=50)
    assert result.successful
    assert abs(exchange()) == pytest.approx(LIMIT)
    assert "basis changed" in controller.output

    # Bad states get no command: NaN, a missing joint, a stamp that does not advance.
    n = len(commands)
    rig.publish(state_msg(seconds_ns(k[0] * 1e-4), (math.nan, 0.0, 0.0, 0.0)))
    rig.publish(state_msg(seconds_ns(k[0] * 1e-4), names=("link_joint", "elbow")))
    rig.publish(state_msg(seconds_ns((k[0] - 2) * 1e-4)))
    assert exchange() != 0.0  # the next good state is answered ...
    assert len(commands) == n + 1  # ... and nothing else was
    probe.spin_until(
        lambda: (diagnostic_value(diagnostics, "bad_state"), diagnostic_value(diagnostics, "stale_stamp")) == (2, 1),
        timeout=10.0,
        what="bad_state 2 and stale_stamp 1 in the controller's diagnostics",
    )

    # Disarmed: zero effort, still one command per state.
    reply = probe.call(SetBool, "/fjr_controller/enable", SetBool.Request(data=False))
    assert reply.success
    assert exchange() == 0.0
    probe.call(SetBool, "/fjr_controller/enable", SetBool.Request(data=True))
    assert exchange() != 0.0

    # SIGTERM: a clean exit whose last command is zero effort for the last stamp.
    last_stamp = stamp_ns(commands[-1])
    assert controller.stop(signal.SIGTERM) == 0, controller.output
    probe.spin_until(lambda: commands[-1].effort[0] == 0.0, timeout=10.0, what="the zero-effort last command")
    assert stamp_ns(commands[-1]) == last_stamp


def test_controller_refuses_a_bad_parameter_file_value(launcher):
    controller = launcher.start("fjr_controller", "--ros-args", "-p", "lambda:=-5.0")
    assert controller.wait(60.0) == 2
    assert "lambda" in controller.output and "Traceback" not in controller.output


def test_realtime_sim_ignores_bad_commands_and_times_out(launcher, probe):
    from sensor_msgs.msg import JointState

    states = probe.record(JOINT_STATES, JointState)
    sim = launcher.start(
        "fjr_plant_sim",
        "--ros-args",
        "-p",
        "mode:=realtime",
        "-p",
        "period:=0.005",
        "-p",
        "max_step:=0.001",
        "-p",
        "command_timeout:=0.3",
    )
    driver = probe.node.create_publisher(JointState, JOINT_COMMANDS, 10)
    probe.spin_until(lambda: driver.get_subscription_count() > 0 and states, timeout=30.0, what="the sim")

    def command(u, name="motor_joint"):
        msg = JointState(name=[name], effort=[u])
        msg.header.stamp = states[-1].header.stamp
        driver.publish(msg)

    def applied():
        return states[-1].effort[1]

    # A valid command is held (zero-order hold) ...
    def held():
        command(2.0)
        return applied() == 2.0

    probe.spin_until(held, timeout=10.0, what="the applied effort to become 2 N m")
    first = len(states)
    # ... NaN and wrong-name commands are ignored ...
    for _ in range(5):
        command(math.nan)
        command(7.0, name="elbow")
        probe.executor.spin_once(timeout_sec=0.01)
    # ... and once no valid command has come for command_timeout, zero effort.
    probe.spin_until(lambda: applied() == 0.0, timeout=10.0, what="zero effort after the command timeout")
    seen = {m.effort[1] for m in states[first:]}
    assert seen <= {2.0, 0.0}, seen
    assert sim.stop(signal.SIGINT) == 0
    counts = logged_summary(sim.output)
    assert counts["ignored"] == 10 and counts["timed_out"] > 0, counts


def test_lockstep_sim_stops_with_an_error_without_a_controller(launcher):
    sim = launcher.start("fjr_plant_sim", "--ros-args", "-p", "lockstep_timeout:=1.0")
    assert sim.wait(60.0) == 1
    assert "lockstep_timeout" in sim.output


def test_lockstep_sim_waits_for_the_command_with_the_pending_stamp(launcher, probe):
    """The probe plays the controller: only a valid command stamped t_k advances the sim to t_k+1."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    states = probe.record(JOINT_STATES, JointState)
    driver = probe.node.create_publisher(JointState, JOINT_COMMANDS, 10)
    sim = launcher.start(
        "fjr_plant_sim", "--ros-args", "-p", "period:=0.001", "-p", "duration:=0.002", "-p", "resend_interval:=5.0"
    )
    probe.spin_until(lambda: states, timeout=30.0, what="the first state")
    assert stamp_ns(states[0]) == 0 and states[0].name == ["link_joint", "motor_joint"]

    def send(u, *, stamp_ns_=0, name="motor_joint"):
        msg = JointState(name=[name], effort=[u])
        msg.header.stamp = Time(sec=0, nanosec=stamp_ns_)
        driver.publish(msg)

    send(1.0, stamp_ns_=5)  # stale stamp
    send(1.0, name="elbow")  # no motor_joint
    send(math.nan)  # not finite
    send(0.5)  # the one that counts
    probe.spin_until(lambda: len(states) >= 2, timeout=10.0, what="the state at t = 1 ms")
    assert stamp_ns(states[1]) == 1_000_000 and states[1].effort[1] == 0.5  # applied over [0, 1 ms]
    assert len(states) == 2  # the bad commands advanced nothing
    send(20.0, stamp_ns_=1_000_000)
    probe.spin_until(lambda: len(states) >= 3, timeout=10.0, what="the state at t = 2 ms")
    assert states[2].effort[1] == 20.0
    send(0.0, stamp_ns_=2_000_000)  # answers the state at duration: the run ends
    assert sim.wait(30.0) == 0
    counts = logged_summary(sim.output)
    assert (counts["stale"], counts["ignored"], counts["commands"]) == (1, 2, 3), counts


def test_lockstep_with_a_rigs_clock_wire_and_friction_is_the_offline_loop(launcher, probe):
    """Jittered intervals, lost states and Coulomb friction (seeded): the lockstep nodes and the offline
    loop run the same closed loop. A lost state is not published (the truth is) and not answered."""
    from dataclasses import replace

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fjr_control.closed_loop import run_closed_loop
    from fjr_control.scenario import load_scenario

    faults = {"stamp_jitter": 5.0e-6, "state_loss": 0.05, "motor_coulomb": 0.01, "noise_std": 1.0e-4, "seed": 3}
    states = probe.record(JOINT_STATES, JointState)
    truth = probe.record(GROUND_TRUTH, Float64MultiArray)
    sim = launcher.start(
        "fjr_plant_sim",
        "--ros-args",
        "--params-file",
        PAPER,
        "-p",
        "duration:=0.05",
        "-p",
        "start_subscribers:=2",
        *(arg for name, value in faults.items() for arg in ("-p", f"{name}:={value}")),
    )
    probe.drain_until(
        lambda: all(sub.get_publisher_count() for sub in probe.subscriptions[-2:]), timeout=30.0, what="sim writers"
    )
    launcher.start("fjr_controller", "--ros-args", "--params-file", PAPER)
    probe.drain_until(lambda: not sim.running(), timeout=60.0, what="a short lockstep run")
    assert sim.wait(5.0) == 0, sim.output
    counts = logged_summary(sim.output)
    scenario = load_scenario(PAPER)
    rig = replace(scenario.rig, **faults)
    offline = run_closed_loop(scenario.controller, rig, duration=0.05)
    t_ns = np.round(offline.series["t"] * 1e9).astype(np.int64)
    probe.drain_until(
        lambda: truth and truth_ns(truth[-1]) == int(t_ns[-1]), timeout=30.0, what="the last ground truth"
    )
    stamps = {stamp_ns(m) for m in states}
    published = np.array([int(t) in stamps for t in t_ns])
    assert counts["lost"] == len(t_ns) - published.sum() > 5  # lost states, not waited for
    intervals = np.diff(t_ns)
    assert intervals.std() > 2e3 and np.all(np.abs(intervals - 100_000) <= 50_000)  # jittered, clipped
    row = {int(t): k for k, t in enumerate(t_ns)}
    rows = [record(m) for m in truth]
    assert len(rows) >= 250 and all(truth_ns(m) in row for m in truth)
    index = [row[truth_ns(m)] for m in truth]
    true_x = np.array([[r["x1"], r["x2"], r["x3"], r["x4"]] for r in rows])
    expected = np.column_stack([offline.series[name][index] for name in ("x1", "x2", "x3", "x4")])
    assert np.allclose(true_x, expected, rtol=1e-9, atol=1e-12), np.max(np.abs(true_x - expected))
