"""``fjr_controller``: the controller node, a thin adapter around FlexibleJointController.

Event driven: each ``joint_states`` message is one control step and one
``joint_commands`` message stamped with the state's stamp (effort of
``motor_joint``), plus one ``fjr_controller/state`` record (wire.py). The
time of the law is the message stamp, so the node works the same with
``use_sim_time`` and with wall time.

Message -> call -> message: the rules live in the core, ROS-free and unit
tested: a state is refused unless FlexibleJointController.check_state accepts
it (finite, inside the envelope of core/safety.py), then core/stamps.py says
what its stamp means (a step, a repeat answered with the last command, a
stale stamp skipped, or a restart), then the controller steps. A refused
state gets no command and changes nothing. Fault counters go out once a
second on ``diagnostics`` (diagnostic_msgs/DiagnosticArray), at ERROR when
the controller itself failed (estimates past their bound, a step or a
callback that raised).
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
from fjr_control.core.stamps import StampAction, StampPolicy
from fjr_control.parameters import CONTROLLER_SPECS, ControllerNodeSettings, controller_settings
from fjr_control.ros.params import accepted, declare_specs, foreign_parameter_error, merged, refused
from fjr_control.ros.runtime import format_exception, logger, run
from fjr_control.ros.wire import float64_record, qos_profile
from fjr_control.ros.wire import time_ns as stamp_ns

NODE_NAME = "fjr_controller"
ENABLE_SERVICE = wire.ENABLE_SERVICE
FINAL_ACK_TIMEOUT = 1.0  # s to wait for the readers to acknowledge the zero-effort last command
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
        config, self.settings = controller_settings(self._values)
        self.controller = FlexibleJointController(config)
        self.enabled = self.settings.start_enabled
        self.faults = dict.fromkeys(_FAULTS, 0)
        self._reported = dict(self.faults)  # as of the last diagnostics message
        self.stamps = StampPolicy()
        self.steps = 0
        self._names: list[str] | None = None  # the joint names the indices below belong to
        self._link = self._motor = -1
        self._last_stamp: Time | None = None  # of the last state stepped on
        # What the last accepted parameter change built, for the post-set callback to apply.
        self._pending: tuple[dict[str, Any], ControllerNodeSettings, Reconfiguration] | None = None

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
        if self.settings.ros2_control_topic:
            self._ros2_control_pub = self.create_publisher(
                Float64MultiArray, self.settings.ros2_control_topic, qos_profile(wire.COMMAND_QOS)
            )
        self.create_subscription(
            JointState,
            wire.JOINT_STATES,
            self._on_state,
            qos_profile(wire.state_qos(self.settings.state_queue_depth)),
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
            + (f" and {self.settings.ros2_control_topic}" if self._ros2_control_pub else "")
        )

    # --- parameters -------------------------------------------------------------
    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a batch unless everything it would build (config, basis, law, limits) builds."""
        self._pending = None
        reason = foreign_parameter_error(self, params, self._specs)
        if reason:
            return refused(reason)
        try:
            values = merged(self._specs, self._values, params)
            config, settings = controller_settings(values)  # the one check of every value
            self._pending = (values, settings, self.controller.prepare(config))
        except FjrError as exc:
            return refused(str(exc))
        return accepted()

    def _apply_parameters(self, params: list[Parameter]) -> None:
        pending, self._pending = self._pending, None
        if pending is None or pending[0] == self._values:
            return
        values, settings, change = pending
        # The one point where the settings change: from the next step on, built and checked above.
        self.controller.apply(change)
        self._values, self.settings = values, settings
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
        stamp = msg.header.stamp
        decision = self.stamps.decide(stamp_ns(stamp), jump=self.settings.time_jump_restart)
        if decision.action is StampAction.REPEAT:
            self.faults["repeated_stamp"] += 1
            self._publish_command(stamp, self._command.effort[0])  # same answer again
            return
        self.stamps.commit(decision)
        if decision.action is StampAction.SKIP:
            self._fault("stale_stamp", decision.why)
            return
        if decision.action is StampAction.RESTART:
            self._restart(decision.why)
        t = decision.t
        self._last_stamp = stamp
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
