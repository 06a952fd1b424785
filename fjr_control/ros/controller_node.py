"""``fjr_controller``: the controller node, a thin adapter around core/handler.py's StateHandler.

Event driven: each ``joint_states`` message is one control step and one ``joint_commands``
message stamped with the state's stamp, plus one ``fjr_controller/state`` record (wire.py).
The hot topics go as raw CDR both ways (wire.py's codec): no message object is built per step.

Message -> call -> message: the rules live in core/handler.py, ROS-free and unit tested (state
checks, stamp rules, arming, watchdogs, fault counters, health figures). The node decodes, calls
the handler, publishes its answer, reports on ``diagnostics`` once a second, and runs the
lifecycle, the parameters and the warm start.

A managed node (doc/interfaces.md, "Lifecycle"): configure builds, activate answers with the
law, inactive answers zero; ``autostart`` does both at start. Warm start (``estimates_file``)
saves on deactivate and shutdown and loads on activate (core/warmstart.py).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from fjr_control import wire
from fjr_control.core import warmstart
from fjr_control.core.controller import FlexibleJointController, Reconfiguration
from fjr_control.core.errors import FjrError
from fjr_control.core.faults import ERROR, WARN
from fjr_control.core.handler import Answer, StateHandler
from fjr_control.parameters import CONTROLLER_SPECS, ControllerNodeSettings, controller_settings, process_settings
from fjr_control.ros.diagnostics import DiagnosticsReporter
from fjr_control.ros.lifecycle import FAILURE, SUCCESS, current_state, transition
from fjr_control.ros.params import accepted, declare_specs, foreign_parameter_error, merged, refused
from fjr_control.ros.runtime import format_exception, logger, run
from fjr_control.ros.wire import RecordGate, qos_profile

NODE_NAME = "fjr_controller"
FINAL_ACK_TIMEOUT = 1.0  # s to wait for the readers to acknowledge the zero-effort last command


class ControllerNode(LifecycleNode):
    """joint_states in, joint_commands (+ the law's internals) out; a managed node (doc/interfaces.md, "Lifecycle")."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code: int | None = None
        self._specs = {spec.name: spec for spec in CONTROLLER_SPECS}
        self._values = declare_specs(self, CONTROLLER_SPECS)
        self.process = process_settings(self._values)  # applied by the runtime (ros/process.py)
        self.process_report = ""  # what it could apply, for the health status
        # Built by on_configure, dropped by on_cleanup.
        self.controller: FlexibleJointController | None = None
        self.settings: ControllerNodeSettings | None = None
        self._configure_error: FjrError | None = None
        names = (self._values["link_joint_name"], self._values["motor_joint_name"])
        self._joints = wire.JointMap(link_joint=names[0], motor_joint=names[1])
        self.handler = StateHandler(joints=names, log=self._log)
        self.handler.enabled = bool(self._values["start_enabled"])
        # What the last accepted parameter change built, for the post-set callback to apply.
        self._pending: tuple[dict[str, object], ControllerNodeSettings, Reconfiguration | None] | None = None
        self._states = wire.JointStateReader()
        self._command = self._joints.command_writer()
        self._record = wire.RecordWriter(wire.CONTROLLER_STATE_LAYOUT)
        self._command_pub: Publisher | None = None
        self._state_pub: Publisher | None = None
        self._ros2_control_pub: Publisher | None = None
        self._record_gate: RecordGate | None = None
        self._state_sub: Subscription | None = None
        self.create_service(SetBool, wire.ENABLE_SERVICE, self._on_enable)
        self.diagnostics = DiagnosticsReporter(
            self, self.handler, lifecycle=lambda: current_state(self), process=lambda: self.process_report
        )
        self.garbage_collector = self.diagnostics.collector  # the runtime lets it run every collection
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if self._values["autostart"]:
            self.trigger_configure()  # type: ignore[no-untyped-call]
            if self._configure_error is not None:
                raise self._configure_error  # as before managed nodes: a bad parameter file exits at once
            self.trigger_activate()  # type: ignore[no-untyped-call]
        else:
            logger(self).info("unconfigured: waiting for the configure transition (autostart false)")

    def _log(self, level: int, text: str, throttled: bool) -> None:
        log = logger(self)  # rclpy ties a severity and a throttle to the place of a call: one call for each
        if throttled:
            log.error(text, throttle_duration_sec=1.0) if level >= ERROR else log.warn(text, throttle_duration_sec=1.0)
        else:
            log.error(text) if level >= ERROR else log.warn(text) if level == WARN else log.info(text)

    @transition
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check every parameter (the one check), build the basis and law, create the wire."""
        self._configure_error = None
        try:
            config, settings = controller_settings(self._values)
            controller = FlexibleJointController(config)
        except FjrError as exc:
            self._configure_error = exc
            logger(self).error(f"configure refused: {exc}")
            return FAILURE
        self.controller, self.settings = controller, settings
        self.handler.configure(controller, settings, enabled=settings.start_enabled)
        publish = qos_profile(wire.PUBLISH_QOS)
        self._command_pub = self.create_publisher(JointState, wire.JOINT_COMMANDS, publish)
        self._state_pub = self.create_publisher(Float64MultiArray, wire.CONTROLLER_STATE, publish)
        self._record_gate = RecordGate(self._state_pub)
        if settings.ros2_control_topic:
            command_qos = qos_profile(wire.COMMAND_QOS)
            self._ros2_control_pub = self.create_publisher(Float64MultiArray, settings.ros2_control_topic, command_qos)
        self._state_sub = self.create_subscription(
            JointState,
            wire.JOINT_STATES,
            self._on_state,
            qos_profile(wire.state_qos(settings.state_queue_depth)),
            raw=True,
        )
        logger(self).info(
            f"{config.control_mode} controller configured, {'armed' if self.handler.enabled else 'disarmed'}: "
            f"{wire.JOINT_STATES} -> {wire.JOINT_COMMANDS}"
            + (f" and {settings.ros2_control_topic}" if self._ros2_control_pub else "")
        )
        return SUCCESS

    @transition
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Answer states with the law from the next one on; it starts afresh there (t = 0)."""
        if self._record_gate is not None:
            self._record_gate.reset()  # this run's first records go into the writer's history
        self.handler.activate()  # restarts the law, re-arms the watchdogs, a new stamp timeline
        self._estimates_file(save=False)
        logger(self).info("active: the reference starts at the next state")
        return SUCCESS

    @transition
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero effort at once, then to every state (not silence: a driver holding its last command holds zero)."""
        self._zero(self.handler.deactivate())
        self._estimates_file(save=True)
        logger(self).info("inactive: zero effort to every state")
        return SUCCESS

    @transition
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop what configure built; no topic but diagnostics until the next configure."""
        self._drop()
        logger(self).info("unconfigured")
        return SUCCESS

    @transition
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero effort (acknowledged by the readers), the learnt state saved if active, then the node ends."""
        was_active = self.handler.active
        self._zero(self.handler.deactivate(), wait=True)
        if was_active:
            self._estimates_file(save=True)
        if self.exit_code is None:
            self.exit_code = 0
        return SUCCESS

    @transition
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition failed: zero effort, drop what was built, back to unconfigured."""
        self._zero(self.handler.deactivate())
        self._drop()
        logger(self).error("a transition failed: unconfigured, zero effort sent")
        return SUCCESS

    def _estimates_file(self, *, save: bool) -> None:
        """Warm start (core/warmstart.py): load into the restarted controller, or save the learnt state."""
        path = self.settings.estimates_file if self.settings is not None else ""
        if path and self.controller is not None:
            done = (warmstart.save_learnt if save else warmstart.warm_start)(self.controller, path)
            if done is not None:
                self._log(*done, False)

    def _drop(self) -> None:
        """Everything configure built goes (topics included)."""
        for pub in (self._command_pub, self._state_pub, self._ros2_control_pub):
            if pub is not None:
                self.destroy_publisher(pub)
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
        self._command_pub = self._state_pub = self._ros2_control_pub = None
        self._record_gate = None
        self._state_sub = None
        self.controller = self.settings = None
        self.handler.clear()

    def _zero(self, stamp: tuple[int, int] | None, *, wait: bool = False) -> None:
        """Zero effort for ``stamp``, the last one stepped on (a driver holding the last command gets zero now)."""
        if stamp is None or self._command_pub is None:
            return
        self._publish_command(*stamp, 0.0)
        # Reliable delivery needs the writer alive until the readers have it.
        if wait and not self._command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT)):
            logger(self).warn("the zero-effort last command was not acknowledged by every reader")

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a batch unless everything it would build (config, basis, law, limits) builds."""
        self._pending = None
        reason = foreign_parameter_error(self, params, self._specs)
        if reason:
            return refused(reason)
        try:
            values = merged(self._specs, self._values, params)
            config, settings = controller_settings(values)  # the one check of every value
            change = None if self.controller is None else self.controller.prepare(config)
            self._pending = (values, settings, change)
        except FjrError as exc:
            return refused(str(exc))
        return accepted()

    def _apply_parameters(self, params: list[Parameter]) -> None:
        pending, self._pending = self._pending, None
        if pending is None or pending[0] == self._values:
            return
        values, settings, change = pending
        if change is None or self.controller is None:  # unconfigured: configure builds from the values
            self._values = values
            return
        # The one point where the settings change: from the next step on, built and checked above.
        self.controller.apply(change)
        self._values, self.settings = values, settings
        self.handler.reconfigure(settings)
        if change.rebuild:
            logger(self).info("basis changed: rebuilt, estimates re-initialised (f_hat = 0, m_hat = nominal)")

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """A shortcut inside the lifecycle: the law drives the motor only while active and armed."""
        self._zero(self.handler.arm(bool(request.data)))
        response.success = True
        response.message = "armed" if self.handler.enabled else "disarmed: zero effort"
        if not self.handler.active:
            response.message += f" (lifecycle state {current_state(self)}: zero effort until active)"
        logger(self).info(response.message)
        return response

    # --- states in, commands out (the rules: core/handler.py) ---------------------------------
    def callback_failed(self, exc: BaseException) -> None:
        """The runtime's report of an exception that escaped a callback (rclpy's own included)."""
        self.handler.faults["callback_error"] += 1

    def _on_state(self, raw: bytes) -> None:
        started = self.diagnostics.last_state_at = time.perf_counter()
        try:
            msg = self._states.read(raw)
        except wire.CdrError as exc:
            self.handler.fault("bad_state", f"joint_states not decodable ({exc}): no command")
        else:
            try:
                answer = self.handler.on_state(msg)
            except Exception as exc:  # whatever failed, the motor gets zero and the node runs on
                answer = self.handler.step_failed(format_exception(exc))
            self._answer(msg.sec, msg.nanosec, answer)
            self.handler.health.callback(time.perf_counter() - started)
        self.diagnostics.after_state()  # answered or not: a stream of bad states must still be reported

    def _answer(self, sec: int, nanosec: int, answer: Answer) -> None:
        if answer.zero_last:
            self._zero(self.handler.last_stamp)
        if answer.command is None:
            return
        self._publish_command(sec, nanosec, answer.command)
        out, gate = answer.output, self._record_gate
        if out is None or gate is None or not gate.open() or self.controller is None:
            return  # no step, or nobody records the internals (and the run's first records are in the history)
        mode = wire.CONTROL_MODE_CODES[self.controller.config.control_mode]
        record = wire.pack_controller_state(wire.Stamp(sec, nanosec), out, answer.y, mode)
        gate.publisher.publish(self._record.pack(record))

    def _publish_command(self, sec: int, nanosec: int, u: float) -> None:
        if self._command_pub is None:
            return  # unconfigured: no command topic
        self._command_pub.publish(self._command.pack(sec, nanosec, (u,)))
        if self._ros2_control_pub is not None:
            self._ros2_control_pub.publish(wire.encode_float64_multiarray((), (u,)))

    def finish(self) -> None:
        """The shutdown transition (unless it came already): the last command is zero effort."""
        if current_state(self) != "finalized":
            self.trigger_shutdown()  # type: ignore[no-untyped-call]
            if current_state(self) != "finalized":  # the transition failed: zero effort all the same
                self._zero(self.handler.zero_now(), wait=True)
        logger(self).info(
            f"stopping after {self.handler.steps} steps; last command zero effort; faults: "
            + ", ".join(f"{k} {v}" for k, v in self.handler.faults.items())
        )


def main(argv: Sequence[str] | None = None) -> int:
    return run(NODE_NAME, ControllerNode, argv)
