"""``fjr_plant_sim``: the simulated rig node (the core's SimulatedRig over ROS).

``mode: lockstep``: publish ``clock`` and the state at t_k, wait for the
``joint_commands`` message stamped t_k, integrate one period, repeat. Pacing
comes from the command callback only; a timer just resends a pending state
whose command has not come (discovery at start-up) and enforces
``lockstep_timeout``. Two runs with the same parameters give the same messages.

``mode: realtime``: a steady-clock timer at ``period``, zero-order hold on the
latest valid command, zero effort once it is older than ``command_timeout``
(steady clock). States are stamped with the node's clock.

In both modes ``stamp_jitter`` and ``state_loss`` (the rig's clock and wire,
seeded by ``seed``; fjr_plant_sim/rig.py) apply: the physics runs over each
drawn interval (lockstep stamps are the rig's true sampling times; in
realtime the timer's period follows the drawn intervals), and a lost state is
not published (clock and ground truth are): the rig holds the last command,
and in lockstep goes on without waiting for an answer. ``lost`` counts them.

In both modes ``joint_states`` carries [link_joint_name, motor_joint_name] positions
[x1, x3], velocities [x2, x4] and effort [0, applied torque over the step that
ended at the stamp]; ``fjr_plant_sim/ground_truth`` the true f, m and x.
The hot topics go as raw CDR (wire.py's codec): commands are taken as bytes
(``raw=True``), states, clock and ground truth published as bytes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fjr_control import wire
from fjr_control.core.errors import FjrError, InvalidArgumentError
from fjr_control.parameters import SIM_SPECS, SimNodeSettings, joint_map, process_settings, sim_settings
from fjr_control.ros.params import accepted, declare_specs, foreign_parameter_error, merged, refused
from fjr_control.ros.runtime import logger, run
from fjr_control.ros.wire import RecordGate, qos_profile
from fjr_plant_sim.rig import SimulatedRig
from fjr_plant_sim.sequencing import (
    Command,
    LockstepPacer,
    RealtimeHold,
    Watchdog,
    lost_state,
    measurement_stamp_ns,
    preroll,
)

NODE_NAME = "fjr_plant_sim"
FINAL_ACK_TIMEOUT = 30.0  # s to wait for the readers to acknowledge the last states (a starved recorder lagged 5 s)
# Lockstep flow control: while a reader besides the controller is matched (a recorder), every this
# many periods the sim waits until every reader has acknowledged its states and ground truth. Half
# the writers' history (wire.PUBLISH_QOS): a reader that cannot keep up with the loop slows it down
# instead of losing what the history no longer holds. Acknowledgements come with Fast DDS's
# heartbeats (up to ~3 s), so a wait is rare, not per period.
LOCKSTEP_ACK_EVERY = wire.PUBLISH_QOS.depth // 2
LOCKSTEP_ACK_WAIT = 30.0  # s at most per wait (going on after 5 s once lost 2882 states of a demo bag)


def percentiles(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    data = np.asarray(values)
    return {"p50": float(np.percentile(data, 50)), "p99": float(np.percentile(data, 99)), "max": float(data.max())}


class PlantSimNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code: int | None = None
        self._values = declare_specs(self, SIM_SPECS)  # read-only but SIM_RECONFIGURABLE
        self.process = process_settings(self._values)  # applied by the runtime (ros/process.py)
        rig, self.settings = sim_settings(self._values)
        self.rig = SimulatedRig(rig)
        self._check_buildable()
        self.mode: str = self.settings.mode
        self.period: float = rig.period
        self._period_ns = wire.seconds_ns(self.period)
        if self._period_ns < 1:
            raise InvalidArgumentError("period must be at least 1 ns")
        self._last_step = round(self.settings.duration / self.period) if self.settings.duration > 0.0 else -1
        # A state is stamped with its measurement time (doc/interfaces.md, "Stamps"), delay_periods before the
        # rig's time; clock and ground truth carry the rig's time. In lockstep the rig first rests
        # delay_periods at zero effort, so the first state is the one measured at t = 0 (no stamp < 0)
        # and the run ends with the state measured at t = duration.
        if self.mode == "lockstep":
            delay = preroll(self.rig)
            if self._last_step >= 0:
                self._last_step += delay
        self._rig_ns = 0  # the rig's time of the last state published
        self.counts: dict[str, float] = dict.fromkeys(
            ("states", "lost", "commands", "stale", "ignored", "resends", "timed_out", "callback_errors"), 0
        )

        self._joints = joint_map(self._values)  # link_joint_name, motor_joint_name
        self._state_writer = self._joints.state_writer()
        self._state = self._state_writer.pack(0, 0, (0.0,) * 6)  # the last state published, for a resend
        self._commands_read = wire.JointStateReader()
        self._truth = wire.RecordWriter(wire.GROUND_TRUTH_LAYOUT)
        publish = qos_profile(wire.PUBLISH_QOS)
        self._state_pub = self.create_publisher(JointState, wire.JOINT_STATES, publish)
        self._truth_pub = self.create_publisher(Float64MultiArray, wire.GROUND_TRUTH, publish)
        self._truth_gate = RecordGate(self._truth_pub)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":
            self._clock_pub = self.create_publisher(ClockMsg, wire.CLOCK, qos_profile(wire.CLOCK_QOS))
            self._commands = self.create_subscription(
                JointState, wire.JOINT_COMMANDS, self._on_lockstep_command, qos_profile(wire.COMMAND_QOS), raw=True
            )
            self.pacer = LockstepPacer(
                start_subscribers=self.settings.start_subscribers,
                resend_interval=self.settings.resend_interval,
                lockstep_timeout=self.settings.lockstep_timeout,
                now=time.monotonic(),
            )
            self.create_timer(self.settings.resend_interval, self._lockstep_watchdog, clock=steady)
        else:
            self._commands = self.create_subscription(
                JointState, wire.JOINT_COMMANDS, self._on_realtime_command, qos_profile(wire.COMMAND_QOS), raw=True
            )
            self.hold = RealtimeHold(command_timeout=self.settings.command_timeout)
            self._tick_timer = self.create_timer(self.period, self._realtime_tick, clock=steady)
            if self.settings.command_timeout == 0.0:
                logger(self).warn("command_timeout 0: the last command is held forever if the controller stops")
        self._specs = {spec.name: spec for spec in SIM_SPECS}
        self._pending: tuple[dict[str, Any], SimNodeSettings] | None = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        logger(self).info(
            f"{self.mode} rig, period {self.period:g} s"
            + (f", stopping at t = {self._last_step * self.period:g} s" if self._last_step >= 0 else "")
        )

    def _check_buildable(self) -> None:
        """Refuse at start-up a plant that leaves the finite numbers in its first period at full torque."""
        rig = self.rig
        for u in (0.0, rig.config.effort_limit, -rig.config.effort_limit):
            try:
                rig.integrator.advance(rig.x, u)
            except FloatingPointError as exc:
                raise InvalidArgumentError(
                    f"these plant parameters leave the finite numbers in one period at {u:g} N m "
                    "(mass, inertias, stiffness or effort_limit out of any physical range)"
                ) from exc

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # Only command_timeout changes at run time (the rest is read-only), and it builds nothing.
        reason = foreign_parameter_error(self, params, self._specs)
        if reason:
            return refused(reason)
        try:
            values = merged(self._specs, self._values, params)
            self._pending = (values, sim_settings(values)[1])  # the one check of every value
        except FjrError as exc:
            return refused(str(exc))
        return accepted()

    def callback_failed(self, exc: BaseException) -> None:
        """Counted; the runtime has logged it. The rig's own zero-order hold and timeout stay in force."""
        self.counts["callback_errors"] += 1

    def _apply_parameters(self, params: list[Parameter]) -> None:
        if self._pending is not None:
            self._values, self.settings = self._pending
            self._pending = None
            if self.mode == "realtime":
                self.hold.command_timeout = self.settings.command_timeout

    # --- shared -----------------------------------------------------------------
    def _read_command(self, raw: bytes) -> wire.JointStateData | None:
        """A command's fields, or None (counted as ignored) if the bytes are not a JointState."""
        try:
            return self._commands_read.read(raw)
        except wire.CdrError:
            self.counts["ignored"] += 1
            return None

    def _command_effort(self, msg: wire.JointStateData) -> float | None:
        """The motor_joint effort of a command, or None (counted) if it is unusable."""
        u = self._joints.command_effort(msg.name, msg.effort)
        if u is None:
            self.counts["ignored"] += 1
        return u

    def _publish_state(self, rig_ns: int) -> None:
        """Measure and publish the current state (once per period); ``rig_ns`` is the rig's time."""
        rig = self.rig
        y = rig.measure()
        self._rig_ns = rig_ns
        ns = measurement_stamp_ns(rig_ns, rig, self._period_ns)
        sec, nanosec = wire.ns_stamp(ns)
        self._state = self._state_writer.pack(sec, nanosec, self._joints.state_values(y, rig.applied_effort))
        (self.pacer if self.mode == "lockstep" else self.hold).sent(ns)
        self.counts["states"] += 1
        # The state first: the controller computes while the clock and the truth go out.
        self._state_pub.publish(self._state)
        self._publish_clock_and_truth()

    def _publish_clock_and_truth(self) -> None:
        # Skipped without subscribers: building and converting them costs a noticeable part of a period.
        # The truth only after the run's first PUBLISH_QOS.depth periods: those stay in the writer's
        # transient-local history for a recorder that matches late.
        rig = self.rig
        stamp = wire.Stamp(*wire.ns_stamp(self._rig_ns))
        if self.mode == "lockstep" and self._clock_pub.get_subscription_count():
            self._clock_pub.publish(wire.encode_clock(stamp.sec, stamp.nanosec))
        if not self._truth_gate.open():
            return
        f, m = rig.true_f_m()
        x = rig.x
        self._truth_pub.publish(self._truth.pack(wire.pack_ground_truth(stamp, rig.time, f, m, x, rig.applied_effort)))

    def _resend(self) -> None:
        self._state_pub.publish(self._state)
        self._publish_clock_and_truth()

    def _sim_stamp(self) -> int:
        """The rig's time in lockstep, ns: whole periods (jittered: the sum of the true intervals)."""
        return self.rig.time_ns

    def _skip_lost(self, u: float) -> bool:
        """Lockstep: hold u over every lost state (sampled; only clock and truth go out).

        False (the node stops) if the plant diverged.
        """
        while lost_state(self.rig, last_step=self._last_step):
            self.counts["lost"] += 1
            self.rig.measure()  # sampled by the rig, lost on the wire
            self._rig_ns = self._sim_stamp()
            self._publish_clock_and_truth()
            if not self._advance(u):
                return False
        return True

    def _stop(self, code: int, why: str) -> None:
        if self.exit_code is None:
            self.exit_code = code
            (logger(self).info if code == 0 else logger(self).error)(why)

    def _advance(self, u: float) -> bool:
        """One period with u; False (and the node stops with status 1) if the plant diverged."""
        why = self.rig.advance_checked(u)
        if why is not None:
            self._stop(1, f"the plant diverged at t = {self.rig.time:.6g} s ({why}): stopping")
            return False
        return True

    # --- lockstep ---------------------------------------------------------------
    def _lockstep_watchdog(self) -> None:
        now = time.monotonic()
        action = self.pacer.on_watchdog(
            now, subscribers=self._state_pub.get_subscription_count(), commanders=self._commands.get_publisher_count()
        )
        if action is Watchdog.START:
            self._publish_state(self._sim_stamp())
        elif action is Watchdog.RESEND:
            self.counts["resends"] += 1
            logger(self).warn(
                f"lockstep: waiting for the command stamped t = {self.rig.time:.6g} s "
                f"({now - self.pacer.last_progress:.3g} s so far, stopping after lockstep_timeout = "
                f"{self.settings.lockstep_timeout:g} s)",
                throttle_duration_sec=1.0,
            )
            self._resend()  # its command may have gone to a reader not yet matched
        elif action is Watchdog.TIMEOUT:
            self.counts["timed_out"] += 1
            self._stop(
                1,
                f"lockstep: no command stamped t = {self.rig.time:.6g} s within lockstep_timeout = "
                f"{self.settings.lockstep_timeout:g} s (is fjr_controller running on this ROS_DOMAIN_ID?)",
            )

    def _on_lockstep_command(self, raw: bytes) -> None:
        if self.exit_code is not None:
            return
        msg = self._read_command(raw)
        if msg is None:
            return
        ns = wire.stamp_ns(msg.sec, msg.nanosec)
        if ns != self.pacer.pending_ns:  # before its effort: a stale command is not "ignored"
            self.counts["stale"] += 1
            return
        now = time.monotonic()
        u = self._command_effort(msg)
        action = self.pacer.on_command(ns, u, now, last=self.rig.step_index == self._last_step)
        if action is Command.IGNORED:
            return  # wait for a usable one (resend / timeout)
        self.counts["commands"] += 1
        if action is Command.DONE:
            wall = now - self.pacer.started_at
            self.counts["periods_per_s"] = round(self.rig.step_index / wall, 1) if wall > 0 else 0
            self._stop(0, f"lockstep: done at t = {self.rig.time:.6g} s; " + json.dumps(self.counts))
            return
        assert u is not None
        before = self.rig.step_index
        # A lost state is not answered: the rig holds u over the next interval and goes on.
        if self._advance(u) and self._skip_lost(u):
            if self.rig.step_index // LOCKSTEP_ACK_EVERY != before // LOCKSTEP_ACK_EVERY and (
                self._truth_pub.get_subscription_count() or self._state_pub.get_subscription_count() > 1
            ):
                self._wait_for_readers()
            self._publish_state(self._sim_stamp())

    def _wait_for_readers(self) -> None:
        """Lockstep flow control: block until every reader has acknowledged what was published."""
        deadline = time.monotonic() + LOCKSTEP_ACK_WAIT
        for pub in (self._state_pub, self._truth_pub):
            left = Duration(seconds=max(0.0, deadline - time.monotonic()))
            if not pub.wait_for_all_acked(left):
                logger(self).warn(
                    f"{pub.topic_name}: a reader has not acknowledged within {LOCKSTEP_ACK_WAIT:g} s; going on",
                    throttle_duration_sec=1.0,
                )
        # Our own wait: the lockstep timeout and resends count from here, not from the last command.
        self.pacer.last_progress = time.monotonic()

    # --- realtime -----------------------------------------------------------------
    def _on_realtime_command(self, raw: bytes) -> None:
        msg = self._read_command(raw)
        if msg is None:
            return
        u = self._command_effort(msg)
        if u is None:
            return
        self.counts["commands"] += 1
        self.hold.on_command(
            u,
            wire.stamp_ns(msg.sec, msg.nanosec),
            now=time.monotonic(),
            now_ns=self.get_clock().now().nanoseconds,
        )

    def _realtime_tick(self) -> None:
        u = self.hold.tick(time.monotonic())
        self.counts["timed_out"] = self.hold.timed_out
        if u is not None and not self._advance(u):
            return
        interval = self.rig.clock.interval
        if interval is not None:
            # The wall timer follows the drawn intervals (a period or two late: rcl sets the next call
            # before this callback runs); the physics ran over the drawn one, the stamp is the wall clock's.
            self._tick_timer.timer_period_ns = round(interval * 1e9)
        if self._last_step >= 0 and self.rig.step_index >= self._last_step:
            self._stop(0, "realtime: done; " + json.dumps(self.stats()))
            return
        if u is not None and lost_state(self.rig, last_step=self._last_step):
            self.counts["lost"] += 1  # sampled, not published: the hold keeps the last command
            self.rig.measure()
            self._rig_ns = self.get_clock().now().nanoseconds
            self._publish_clock_and_truth()
            return
        self._publish_state(self.get_clock().now().nanoseconds)

    def stats(self) -> dict[str, Any]:
        """Realtime figures: state-to-command latency (s), period jitter (s), missed periods."""
        hold = self.hold
        jitter = [abs(dt - self.period) for dt in hold.intervals]
        return {
            **self.counts,
            "latency": percentiles(hold.latencies),
            "jitter": percentiles(jitter),
            "missed_periods": hold.missed,
            "periods": len(hold.intervals),
        }

    def finish(self) -> None:
        summary = self.stats() if self.mode == "realtime" else self.counts
        # Reliable delivery needs the writers alive until the readers (a recorder that fell
        # behind) have the last states: leaving at once would lose them silently.
        deadline = time.monotonic() + FINAL_ACK_TIMEOUT
        for pub in (self._state_pub, self._truth_pub):
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                logger(self).warn(f"{pub.topic_name}: the last messages were not acknowledged by every reader")
        logger(self).info("stopping; " + json.dumps(summary))


def main(argv: Sequence[str] | None = None) -> int:
    return run(NODE_NAME, PlantSimNode, argv)
