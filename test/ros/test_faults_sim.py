"""The sim (what any rig driver must do): bad commands ignored and counted, over-limit commands
clipped, zero effort once no fresh command came within command_timeout (steady clock, also with a
paused sim clock), a controller killed mid-run (realtime: zero effort; lockstep: a waiting message,
then a clear stop), a sim killed mid-run and restarted (the controller re-arms and repeats the run).
Separate processes over real DDS, a private domain each."""

from __future__ import annotations

import itertools
import math
import signal
import time

import pytest
from harness.faults import FED, MEASURED, check_command, stamp_ns
from harness.launch import SHORT_LEASE, logged_summary

from fjr_control.wire import CLOCK, JOINT_COMMANDS, JOINT_STATES

PERIOD = 0.005  # s, realtime period of these tests
TIMEOUT = 0.05  # s, command_timeout
LIMIT = 3.0  # N m, the rig's effort_limit
SLACK = 0.05  # s of the sim's own scheduling noise allowed on a shared 2-core machine


def realtime_sim(launcher, *extra):
    return launcher.start(
        "fjr_plant_sim",
        "--ros-args",
        "-p",
        "mode:=realtime",
        "-p",
        f"period:={PERIOD}",
        "-p",
        "max_step:=0.001",
        "-p",
        f"command_timeout:={TIMEOUT}",
        "-p",
        f"effort_limit:={LIMIT}",
        *extra,
    )


class Driver:
    """The probe as the controller of a realtime sim: answers each state with ``self.u`` while on."""

    def __init__(self, probe):
        from sensor_msgs.msg import JointState

        self.probe = probe
        self.states = probe.record(JOINT_STATES, JointState)
        self.state_sources = probe.sources[JOINT_STATES]  # the sim's system time as it wrote each state
        self.pub = probe.node.create_publisher(JointState, JOINT_COMMANDS, 10)
        self.on = False
        self.u = 1.0
        self.last_sent_ns = 0  # system time of the last command sent (the clock of the sim's stamps)
        self.extra: list = []  # (kind, msg) bad commands to send with the next answer
        probe.node.create_subscription(JointState, JOINT_STATES, self._answer, 10)

    def command(self, u, names=("motor_joint",), effort=None):
        from sensor_msgs.msg import JointState

        msg = JointState(name=list(names), effort=[u] if effort is None else list(effort))
        if self.states:
            msg.header.stamp = self.states[-1].header.stamp
        return msg

    def _answer(self, msg):
        if not self.on:
            return
        while self.extra:
            self.pub.publish(self.extra.pop()[1])
        command = self.command(self.u)
        # Taken before publish: the sim may hold the command before publish() returns here, and a
        # time taken after it (this process descheduled) would make the timeout look short.
        self.last_sent_ns = time.time_ns()
        self.pub.publish(command)

    def wait_ready(self):
        self.probe.spin_until(
            lambda: self.pub.get_subscription_count() > 0 and self.states, timeout=30.0, what="the sim"
        )

    def applied(self):
        return self.states[-1].effort[1]

    def spin_until(self, condition, what, timeout=10.0):
        return self.probe.spin_until(condition, timeout=timeout, what=what)

    def time_to_zero(self, *, by_stamp=True):
        """Answer with 1 N m until it is applied, stop, return the time from the last command sent to
        the state that starts the final run of zero effort (s).

        Times are the sim's clock, not this process's arrival time: ``by_stamp``, the state's header
        stamp (the sim's system time when it applied the effort); else, for a sim on a paused clock,
        its DDS source timestamp (the sim's system time when it wrote that state). States are taken
        in the order the sim wrote them, once every state written within the bound has arrived: a
        zero this process read late (a late answer timed out under load) is not the timeout's.
        """
        self.u, self.on = 1.0, True
        start = len(self.states)
        self.spin_until(lambda: len(self.states) > start + 5 and self.applied() == 1.0, "1 N m applied")
        self.on = False
        last_ns = self.last_sent_ns

        def written(i):
            return stamp_ns(self.states[i]) if by_stamp else self.state_sources[i]

        # Every state written up to 4 bounds after the last command has arrived (they come in order).
        horizon = last_ns + round(4 * (TIMEOUT + PERIOD + SLACK) * 1e9)
        self.spin_until(lambda: written(-1) > horizon, "the states after the timeout", 30.0)
        efforts = [m.effort[1] for m in self.states]
        zero = max(i for i in range(start, len(efforts)) if efforts[i] == 1.0) + 1
        assert zero < len(efforts) and written(zero) <= horizon, "still 1 N m long after the last command"
        assert all(u == 0.0 for u in efforts[zero:]), "not zero effort after the timeout"
        return (written(zero) - last_ns) * 1e-9


@pytest.mark.timing
def test_realtime_sim_ignores_bad_commands_clips_and_times_out(launcher, probe):
    sim = realtime_sim(launcher)
    driver = Driver(probe)
    driver.wait_ready()
    # While bad commands are fed the subject is what is ignored, not the timeout: a 1 s timeout keeps
    # a good answer that comes late under load (seen: 0.16 s) from reading as zero effort here.
    (result,) = probe.set_parameters("fjr_plant_sim", command_timeout=1.0)
    assert result.successful, result.reason
    driver.on = True
    driver.spin_until(lambda: driver.applied() == 1.0, "1 N m applied")
    # Bad commands, each sent beside a good one: ignored (counted), the good one stays applied.
    kinds = [
        ("command nan", lambda: driver.command(math.nan)),
        ("command +inf", lambda: driver.command(math.inf)),
        ("command -inf", lambda: driver.command(-math.inf)),
        ("command wrong joint name", lambda: driver.command(2.0, names=("elbow",))),
        ("command without names", lambda: driver.command(2.0, names=(), effort=(2.0,))),
        ("command without effort", lambda: driver.command(2.0, effort=())),
        ("command effort shorter than names", lambda: driver.command(2.0, names=("link_joint", "motor_joint"))),
    ]
    fed = 0
    first = len(driver.states)
    for _ in range(6):
        for kind, make in kinds:
            n = len(driver.states)
            driver.extra.append((kind, make()))
            driver.spin_until(lambda n=n: len(driver.states) > n + 1, "the next states")
            FED[kind] += 1
            fed += 1
    assert {m.effort[1] for m in driver.states[first:]} == {1.0}
    # Over the motor's limit: clipped to +-effort_limit.
    for u in (1.0e9, -1.0e9, math.ulp(0.0) + LIMIT):
        driver.u = u
        FED["command over the limit"] += 1
        driver.spin_until(lambda u=u: driver.applied() == math.copysign(LIMIT, u), f"{u} clipped")
    assert all(check_command(m.effort[1], LIMIT, "sim applied") for m in driver.states)
    # command_timeout: zero effort once no fresh command came; the time from the last command.
    (result,) = probe.set_parameters("fjr_plant_sim", command_timeout=TIMEOUT)
    assert result.successful, result.reason
    times = [driver.time_to_zero() for _ in range(5)]
    MEASURED.setdefault("realtime sim: last command -> zero-effort state (s), timeout 0.05, period 0.005", []).extend(
        times
    )
    assert all(TIMEOUT <= t <= TIMEOUT + PERIOD + SLACK for t in times), times
    assert sim.stop(signal.SIGINT) == 0
    assert logged_summary(sim.output)["ignored"] == fed, sim.output[-2000:]


@pytest.mark.timing
def test_a_paused_sim_clock_does_not_defeat_the_command_timeout(launcher, probe):
    from rosgraph_msgs.msg import Clock

    sim = realtime_sim(launcher, "-p", "use_sim_time:=true")
    driver = Driver(probe)
    clock = probe.node.create_publisher(Clock, CLOCK, 10)
    driver.wait_ready()
    paused = Clock()
    paused.clock.sec = 100

    def frozen():
        clock.publish(paused)
        return stamp_ns(driver.states[-1]) == 100 * 10**9

    driver.spin_until(frozen, "states stamped with the paused clock")
    times = [driver.time_to_zero(by_stamp=False) for _ in range(3)]
    assert {stamp_ns(m) for m in driver.states[-20:]} == {100 * 10**9}  # the clock really stood still
    MEASURED.setdefault("realtime sim, paused sim clock: last command -> zero (s)", []).extend(times)
    assert all(TIMEOUT <= t <= TIMEOUT + PERIOD + SLACK for t in times), times
    assert sim.stop(signal.SIGINT) == 0


@pytest.mark.timing
def test_realtime_sim_goes_on_at_zero_effort_when_the_controller_dies(launcher, probe):
    from sensor_msgs.msg import JointState

    commands = probe.record(JOINT_COMMANDS, JointState)
    sim = realtime_sim(launcher)
    driver = Driver(probe)  # listens only
    # The default gains at 200 Hz and 3 N m clip most commands: the test is about the sim when the
    # controller dies, so the saturation watchdog (which would zero the effort first) is off.
    controller = launcher.start(
        "fjr_controller",
        "--ros-args",
        "-p",
        "saturation_disarm:=0.0",
        "-p",
        f"effort_limit:={LIMIT}",
        "-p",
        "reference_offset:=0.5",
        "-p",
        "reference_amplitude:=0.0",
        **SHORT_LEASE,  # the sim's stop waits for its acknowledgements until it is dropped: 2 s, not 20 s
    )
    driver.spin_until(lambda: len(commands) > 40 and driver.states and driver.applied() != 0.0, "driving", 30.0)
    controller.send_signal(signal.SIGKILL)
    controller.wait(10.0)
    FED["controller killed (realtime)"] += 1
    killed = len(driver.states)

    def first_zero():
        return next((i for i in range(killed, len(driver.states)) if driver.states[i].effort[1] == 0.0), None)

    # States sent before the kill may still be arriving (this process lags under load): wait for the
    # first zero-effort state, then for 30 more.
    driver.spin_until(lambda: first_zero() is not None, "a zero-effort state after the kill", 30.0)
    zero = first_zero()
    driver.spin_until(lambda: len(driver.states) > zero + 30, "30 more states")
    assert all(m.effort[1] == 0.0 for m in driver.states[zero:])  # and it stays zero
    assert sim.running()
    # From the stamp of the state the last command answered (the command came after it: an upper
    # bound) to the stamp of the first zero-effort state, both the sim's system time.
    last_ns = max(stamp_ns(m) for m in commands)
    delay = (stamp_ns(driver.states[zero]) - last_ns) * 1e-9
    name = "controller SIGKILLed: stamp answered by the last command -> zero-effort state (s)"
    MEASURED.setdefault(name, []).append(delay)
    assert delay >= TIMEOUT, delay  # the last command was held until its timeout
    # The sim may publish nothing for about 1 s right after the kill (seen once in an idle full run; the
    # suspected cause: Fast DDS's shared-memory transport checking the dead reader's port, whose health
    # check waits 1 s by default). A state it does not publish it does not apply either (the hold gives
    # the torque of the period that ended, zero once stale), so the bound is on the states it publishes:
    # every one stamped past TIMEOUT + PERIOD + 2 SLACK (+ the controller's latency) is at zero effort,
    # and without such a gap the first zero-effort state is within that bound.
    bound = TIMEOUT + PERIOD + 2 * SLACK
    assert all(m.effort[1] == 0.0 for m in driver.states if stamp_ns(m) > last_ns + round(bound * 1e9))
    # The longest interval between the states the sim published from the last command to that first zero.
    until_zero = [last_ns, *(stamp_ns(m) for m in driver.states[: zero + 1] if stamp_ns(m) > last_ns)]
    gap = max(b - a for a, b in itertools.pairwise(until_zero)) * 1e-9
    MEASURED.setdefault("controller SIGKILLed: longest gap between the sim's states until zero (s)", []).append(gap)
    if gap <= PERIOD + 2 * SLACK:
        assert delay <= bound, (delay, gap)


def test_lockstep_sim_reports_waiting_then_stops_when_the_controller_dies(launcher, probe):
    from sensor_msgs.msg import JointState

    states = probe.record(JOINT_STATES, JointState, raw=True)
    # A short lease: after its error the sim waits for its readers' acknowledgements, the killed
    # controller's until DDS drops it (20 s by default).
    controller = launcher.start("fjr_controller", **SHORT_LEASE)
    # The sim's lockstep_timeout also bounds its wait for a controller before t = 0: start it once the
    # controller is up (its joint_states subscription beside this probe's), with 2 s for its discovery.
    probe.spin_until(
        lambda: probe.node.count_subscribers(JOINT_STATES) >= 2 and probe.node.count_publishers(JOINT_COMMANDS) >= 1,
        timeout=60.0,
        what="fjr_controller up",
    )
    sim = launcher.start("fjr_plant_sim", "--ros-args", "-p", "lockstep_timeout:=2.0")
    probe.spin_until(lambda: len(states) > 200, timeout=30.0, what="a running lockstep pair")
    controller.send_signal(signal.SIGKILL)
    controller.wait(10.0)
    FED["controller killed (lockstep)"] += 1
    assert sim.wait(30.0) == 1
    assert "lockstep: waiting for the command stamped t = " in sim.output
    errors = [line for line in sim.output.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1 and "within lockstep_timeout = 2 s" in errors[0], sim.output[-2000:]


def test_a_sim_killed_and_restarted_is_controlled_from_its_new_start(launcher, probe):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    commands = probe.record(JOINT_COMMANDS, JointState, raw=True)
    launcher.start("fjr_controller")
    probe.spin_until(probe.subscriptions[0].get_publisher_count, timeout=30.0, what="the controller")
    first = launcher.start("fjr_plant_sim")
    probe.spin_until(lambda: len(commands) > 300, timeout=60.0, what="300 lockstep periods")
    first.send_signal(signal.SIGKILL)
    first.wait(10.0)
    FED["sim killed and restarted (lockstep)"] += 1
    # The last commands of the killed run may still be on their way: wait until none come.
    n = [-1]

    def settled():
        probe.executor.spin_once(timeout_sec=0.3)
        done = len(commands) == n[0]
        n[0] = len(commands)
        return done

    probe.spin_until(settled, timeout=10.0, what="the first run's last commands")
    run1 = [deserialize_message(m, JointState) for m in commands]
    # Stamps from 0 again: behind the controller's last stamp.
    second = launcher.start("fjr_plant_sim", "--ros-args", "-p", "duration:=0.02")
    probe.spin_until(lambda: not second.running(), timeout=60.0, what="the restarted sim to finish")
    assert second.wait(5.0) == 0, second.output[-2000:]
    probe.spin_until(lambda: len(commands) >= len(run1) + 201, timeout=10.0, what="the second run's commands")
    run2 = [deserialize_message(m, JointState) for m in commands[len(run1) :]]
    # The controller re-armed from the new start: the same run again, bit for bit. (Under load the
    # sim may resend a state whose command is late; a repeat is answered with the same command.)
    by_stamp = {stamp_ns(m): m.effort[0] for m in run1}
    answers = {(stamp_ns(m), m.effort[0]) for m in run2}
    assert sorted(answers) == [(k * 100_000, by_stamp[k * 100_000]) for k in range(201)]
    assert all(check_command(m.effort[0], 1.0e6, "controller over sim restart") for m in run1 + run2)
