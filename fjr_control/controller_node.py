"""``fjr_controller``: the controller node, a thin adapter around FlexibleJointController.

Event driven: each ``joint_states`` message is one control step and one
``joint_commands`` message stamped with the state's stamp (effort of
``motor_joint``), plus one ``fjr_controller/state`` record (wire.py). The
time of the law is the message stamp, so the node works the same with
``use_sim_time`` and with wall time.

Bad input never reaches the motor: a state with NaN/inf, a missing joint or
arrays of the wrong length gets no command (fault counted, throttled
warning, estimates untouched). A repeat of the last stamp is answered with the
last command again (a driver that resends its state is not stuck, and no
second step is taken); a stamp up to ``time_jump_restart`` s before the last
one is skipped, unless ``STALE_RESTART`` states in a row are (a new timeline: a
restarted lockstep sim resending its first state, a bag replayed in a loop);
a bigger jump back, or a gap forward of more than ``time_jump_restart``,
restarts the controller at that state (t = 0, estimates re-initialised), so
no step ever has dt <= 0 or integrates across a gap. Fault counters go out
once a second on ``diagnostics`` (diagnostic_msgs/DiagnosticArray).
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from fjr_control import wire
from fjr_control.core.controller import FlexibleJointController, Reconfiguration
from fjr_control.core.errors import EstimateBoundError, FjrError, ImplausibleStateError
from fjr_control.node_runtime import format_exception, logger, run
from fjr_control.parameters import CONTROLLER_SPECS, controller_config
from fjr_control.ros_params import accepted, declare_specs, foreign_parameter_error, merge_checked, refused
from fjr_control.ros_wire import float64_record, qos_profile
from fjr_control.ros_wire import time_ns as stamp_ns

NODE_NAME = "fjr_controller"
ENABLE_SERVICE = wire.ENABLE_SERVICE
FINAL_ACK_TIMEOUT = 1.0  # s to wait for the readers to acknowledge the zero-effort last command
STALE_RESTART = 3  # states in a row behind the last stamp that mean a new timeline, not a stray message
DIAGNOSTICS_TOPIC = wire.DIAGNOSTICS
DIAGNOSTICS_PERIOD = 1.0  # s, steady clock
_FAULTS = (
    "bad_state",
    "stale_stamp",
    "repeated_stamp",
    "restarts",
    "non_finite_command",
    "implausible_state",
    "estimate_bound",
    "step_error",
    "callback_error",
)
# Faults that mean the controller itself failed, not its input: ERROR on diagnostics.
_ERRORS = frozenset(("estimate_bound", "step_error", "callback_error"))


class ControllerNode(Node):
    """joint_states in, joint_commands (+ the law's internals) out."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code: int | None = None
        self._specs = {spec.name: spec for spec in CONTROLLER_SPECS}
        self._values = declare_specs(self, CONTROLLER_SPECS)
        self.controller = FlexibleJointController(controller_config(self._values))
        self.enabled = bool(self._values["start_enabled"])
        self.faults = dict.fromkeys(_FAULTS, 0)
        self._reported = dict(self.faults)  # as of the last diagnostics message
        self._stale_run = 0  # states in a row whose stamp is behind the last one
        self.steps = 0
        self._names: list[str] | None = None  # the joint names the indices below belong to
        self._link = self._motor = -1
        self._last_stamp: Time | None = None
        self._last_stamp_s = -math.inf
        self._epoch_ns: int | None = None
        # What the last accepted parameter change built, for the post-set callback to apply.
        self._pending: tuple[dict[str, Any], Reconfiguration] | None = None

        self._command = JointState()
        self._command.name = [wire.MOTOR_JOINT]
        self._command.effort = array.array("d", [0.0])
        self._record = float64_record(wire.CONTROLLER_STATE_LAYOUT)
        publish = qos_profile(wire.PUBLISH_QOS)
        self._command_pub = self.create_publisher(JointState, wire.JOINT_COMMANDS, publish)
        self._state_pub = self.create_publisher(Float64MultiArray, wire.CONTROLLER_STATE, publish)
        self._ros2_control_pub = None
        self._ros2_control_msg = Float64MultiArray()
        self._ros2_control_msg.data = array.array("d", [0.0])
        if self._values["ros2_control_topic"]:
            self._ros2_control_pub = self.create_publisher(
                Float64MultiArray, self._values["ros2_control_topic"], qos_profile(wire.COMMAND_QOS)
            )
        self.create_subscription(
            JointState,
            wire.JOINT_STATES,
            self._on_state,
            qos_profile(wire.state_qos(self._values["state_queue_depth"])),
        )
        self.create_service(SetBool, ENABLE_SERVICE, self._on_enable)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, qos_profile(wire.DIAGNOSTICS_QOS)
        )
        # Steady clock: a paused sim clock must not silence the fault report.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        logger(self).info(
            f"{self.controller.config.control_mode} controller ready, "
            f"{'armed' if self.enabled else 'disarmed'}: {wire.JOINT_STATES} -> {wire.JOINT_COMMANDS}"
            + (f" and {self._values['ros2_control_topic']}" if self._ros2_control_pub else "")
        )

    # --- parameters -------------------------------------------------------------
    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a batch unless everything it would build (config, basis, law, limits) builds."""
        self._pending = None
        reason = foreign_parameter_error(self, params, self._specs)
        if reason:
            return refused(reason)
        try:
            values = merge_checked(self._specs, self._values, params)
            self._pending = (values, self.controller.prepare(controller_config(values)))
        except FjrError as exc:
            return refused(str(exc))
        return accepted()

    def _apply_parameters(self, params: list[Parameter]) -> None:
        pending, self._pending = self._pending, None
        if pending is None or pending[0] == self._values:
            return
        values, change = pending
        self.controller.apply(change)  # from the next step on; built and checked in validation
        self._values = values
        if change.rebuild:
            logger(self).info("basis changed: rebuilt, estimates re-initialised (f_hat = 0, m_hat = nominal)")

    # --- arming -------------------------------------------------------------------
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data and not self.enabled:
            self.controller.restart()  # the reference starts again at the next state
        self.enabled = bool(request.data)
        if not self.enabled and self._last_stamp is not None:
            self._publish_command(self._last_stamp, 0.0)  # a driver holding the last command gets zero now
        response.success = True
        response.message = "armed" if self.enabled else "disarmed: zero effort"
        logger(self).info(response.message)
        return response

    # --- the control step -----------------------------------------------------------
    def _find_joints(self, names: Sequence[str]) -> bool:
        if self._names is not None and names == self._names:
            return True
        try:
            self._link, self._motor = names.index(wire.LINK_JOINT), names.index(wire.MOTOR_JOINT)
        except ValueError:
            return False
        self._names = list(names)
        return True

    def _fault(self, kind: str, text: str) -> None:
        self.faults[kind] += 1
        log = logger(self).error if kind in _ERRORS else logger(self).warn
        log(f"{text} ({kind}: {self.faults[kind]} so far)", throttle_duration_sec=1.0)

    def callback_failed(self, exc: BaseException) -> None:
        """The runtime's report of an exception that escaped a callback (rclpy's own included)."""
        self.faults["callback_error"] += 1

    def _on_state(self, msg: JointState) -> None:
        try:
            self._control(msg)
        except Exception as exc:  # whatever failed, the motor gets zero and the node runs on
            self._fault("step_error", f"control step failed: {format_exception(exc)}; zero effort")
            self._publish_command(msg.header.stamp, 0.0)

    def _control(self, msg: JointState) -> None:
        """One state: checked completely before the stamp rules or the law see it."""
        names = msg.name
        position, velocity = msg.position, msg.velocity
        n = len(names)
        if not self._find_joints(names) or len(position) != n or len(velocity) != n:
            self._fault(
                "bad_state",
                f"joint_states without {wire.LINK_JOINT} and {wire.MOTOR_JOINT} positions and velocities: no command",
            )
            return
        i, j = self._link, self._motor
        x = (position[i], velocity[i], position[j], velocity[j])
        if not all(math.isfinite(v) for v in x):
            self._fault("bad_state", "joint_states with a non-finite value: no command")
            return
        try:
            state = self.controller.check_state(np.array(x))
        except ImplausibleStateError as exc:
            self._fault("implausible_state", f"joint_states outside the rig's envelope: {exc}; no command")
            return
        except FjrError as exc:
            self._fault("bad_state", f"joint_states refused: {exc}; no command")
            return
        jump = self._values["time_jump_restart"]
        stamp = msg.header.stamp
        ns = stamp_ns(stamp)
        if self._epoch_ns is None:
            self._epoch_ns = ns
        # Seconds since the first stamp, from exact integers: wall-clock stamps (~1.8e9 s) as
        # doubles would carry ~0.2 us of rounding into every dt.
        t = (ns - self._epoch_ns) * 1.0e-9
        if self._last_stamp is not None and not t > self._last_stamp_s:
            if t == self._last_stamp_s:
                self.faults["repeated_stamp"] += 1
                self._publish_command(self._last_stamp, self._command.effort[0])  # same answer again
                return
            self._stale_run += 1
            if (jump > 0.0 and self._last_stamp_s - t > jump) or self._stale_run >= STALE_RESTART:
                self._restart(f"stamp jumped back {self._last_stamp_s - t:.3g} s")
            else:
                self._fault("stale_stamp", "joint_states stamp does not advance: skipped")
                return
        elif self._last_stamp is not None and jump > 0.0 and t - self._last_stamp_s > jump:
            self._restart(f"no state for {t - self._last_stamp_s:.3g} s")
        self._stale_run = 0
        self._last_stamp, self._last_stamp_s = stamp, t
        if not self.enabled:
            self._publish_command(stamp, 0.0)
            return
        effort = msg.effort
        u_applied = None
        if self.controller.started and len(effort) == n and math.isfinite(effort[j]):
            u_applied = float(effort[j])
        try:
            out = self.controller.step(state, t, u_applied=u_applied)
        except EstimateBoundError as exc:  # the core has restarted: the next state is a fresh start
            self._fault("estimate_bound", f"{exc}: controller restarted, zero effort")
            self._publish_command(stamp, 0.0)
            return
        except FjrError as exc:  # the core changes nothing when it refuses
            self._fault("bad_state", f"control step refused: {exc}")
            return
        self.steps += 1
        if not math.isfinite(out.u):  # never a NaN to the motor
            self._fault("non_finite_command", "the law gave a non-finite command: zero effort")
            self._publish_command(stamp, 0.0)
            return
        self._publish_command(stamp, out.u)
        if not self._state_pub.get_subscription_count():
            return  # nobody records the internals: save building the record
        self._record.data = wire.pack_controller_state(
            stamp, out, x[0], wire.CONTROL_MODE_CODES[self.controller.config.control_mode]
        )
        self._state_pub.publish(self._record)

    def _restart(self, why: str) -> None:
        self.faults["restarts"] += 1
        logger(self).warn(f"{why}: controller restarted (t = 0 at this state, estimates re-initialised)")
        self.controller.restart()

    def _publish_diagnostics(self) -> None:
        """The fault counters; WARN while new faults came in the last period."""
        status = DiagnosticStatus(name=f"{self.get_name()}: input", hardware_id=self.get_name())
        fresh = {k: v - self._reported[k] for k, v in self.faults.items() if v != self._reported[k]}
        self._reported = dict(self.faults)
        if _ERRORS.intersection(fresh):
            status.level = DiagnosticStatus.ERROR
        else:
            status.level = DiagnosticStatus.WARN if fresh else DiagnosticStatus.OK
        status.message = (
            "faults in the last period: " + ", ".join(f"{k} {v}" for k, v in fresh.items())
            if fresh
            else ("armed" if self.enabled else "disarmed")
        )
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.counters().items()]
        status.values.append(KeyValue(key="armed", value=str(self.enabled).lower()))
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(msg)

    def _publish_command(self, stamp: Time, u: float) -> None:
        self._command.header.stamp = stamp
        self._command.effort[0] = u
        self._command_pub.publish(self._command)
        if self._ros2_control_pub is not None:
            self._ros2_control_msg.data[0] = u
            self._ros2_control_pub.publish(self._ros2_control_msg)

    def finish(self) -> None:
        """The last command is zero effort (for the last stamp seen)."""
        if self._last_stamp is not None:
            self._publish_command(self._last_stamp, 0.0)
            # Reliable delivery needs the writer alive until the readers have it.
            acked = self._command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT))
            if not acked:
                logger(self).warn("the zero-effort last command was not acknowledged by every reader")
        logger(self).info(
            f"stopping after {self.steps} steps; last command zero effort; faults: "
            + ", ".join(f"{k} {v}" for k, v in self.faults.items())
        )

    def counters(self) -> dict[str, Any]:
        return {"steps": self.steps, **self.faults}


def main(argv: Sequence[str] | None = None) -> int:
    return run(NODE_NAME, ControllerNode, argv)
