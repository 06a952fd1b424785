"""``fjr_controller``: the controller node, a thin adapter around FlexibleJointController.

Event driven: each ``joint_states`` message is one control step and one
``joint_commands`` message stamped with the state's stamp (effort of
``motor_joint``), plus one ``fjr_controller/state`` record (wire.py). The
time of the law is the message stamp, so the node works the same with
``use_sim_time`` and with wall time. The hot topics go as raw CDR both ways
(wire.py's codec: ``raw=True`` in, ``publish(bytes)`` out): no message object
is built per step.

Message -> call -> message: the rules live in the core, ROS-free and unit
tested: a state is refused unless FlexibleJointController.check_state accepts
it (finite, inside the envelope of core/safety.py), then core/stamps.py says
what its stamp means (a step, a repeat answered with the last command, a
stale stamp skipped, or a restart), then the controller steps. A refused
state gets no command and changes nothing. Fault counters go out once a
second on ``diagnostics`` (diagnostic_msgs/DiagnosticArray), at ERROR when
the controller itself failed (estimates past their bound, a step or a
callback that raised), with a second status on its health (health.py).

A managed node (doc/interfaces.md, "Lifecycle"): configure builds, activate
answers with the law, inactive answers zero; ``autostart`` does both at start.
Warm start (``estimates_file``) saves on deactivate and shutdown and loads on
activate (core/warmstart.py). ``implausible_disarm`` states in a row outside the
envelope disarm it to zero effort until it is activated again.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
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
from fjr_control.core.errors import EstimateBoundError, EstimatesFileError, FjrError, ImplausibleStateError
from fjr_control.core.safety import ImplausibleRun
from fjr_control.core.stamps import StampAction, StampPolicy
from fjr_control.health import HealthWindow
from fjr_control.parameters import CONTROLLER_SPECS, ControllerNodeSettings, controller_settings, process_settings
from fjr_control.ros.lifecycle import FAILURE, SUCCESS, current_state, transition
from fjr_control.ros.params import accepted, declare_specs, foreign_parameter_error, merged, refused
from fjr_control.ros.runtime import format_exception, logger, run
from fjr_control.ros.wire import RecordGate, qos_profile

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
OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels


class ControllerNode(LifecycleNode):
    """joint_states in, joint_commands (+ the law's internals) out; a managed (lifecycle) node.

    unconfigured: parameters declared, nothing built, no topic but diagnostics.
    configure: every parameter checked (the one check), the basis and law built, topics created.
    inactive: every state answered with zero effort (see ``on_deactivate``).
    activate: the reference and the estimates start afresh at the next state.
    """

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
        self.active = False
        self.enabled = bool(self._values["start_enabled"])
        self.implausible = ImplausibleRun(0)  # the disarm rule, from implausible_disarm at configure
        self.health = HealthWindow()
        self._health_since = time.monotonic()
        self.faults = dict.fromkeys(_FAULTS, 0)
        self._reported = dict(self.faults)  # as of the last diagnostics message
        self.stamps = StampPolicy()
        self.steps = 0
        self._joints = wire.JointMap(
            link_joint=self._values["link_joint_name"], motor_joint=self._values["motor_joint_name"]
        )
        self._last_stamp: wire.Stamp | None = None  # of the last state stepped on
        # What the last accepted parameter change built, for the post-set callback to apply.
        self._pending: tuple[dict[str, Any], ControllerNodeSettings, Reconfiguration | None] | None = None

        self.last_effort = 0.0  # N m, of the last command published
        self._states = wire.JointStateReader()
        self._command = self._joints.command_writer()
        self._record = wire.RecordWriter(wire.CONTROLLER_STATE_LAYOUT)
        self._command_pub: Publisher | None = None
        self._state_pub: Publisher | None = None
        self._record_gate: RecordGate | None = None
        self._ros2_control_pub: Publisher | None = None
        self._state_sub: Subscription | None = None
        self.create_service(SetBool, ENABLE_SERVICE, self._on_enable)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, qos_profile(wire.DIAGNOSTICS_QOS)
        )
        # Steady clock: a paused sim clock must not silence the fault report.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_state_at = -math.inf  # perf_counter s of the last state taken
        self._diagnostics_due = False  # a report waits for the next command to go out
        self.create_timer(DIAGNOSTICS_PERIOD, self._diagnostics_tick, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if self._values["autostart"]:
            self.trigger_configure()  # type: ignore[no-untyped-call]
            if self._configure_error is not None:
                raise self._configure_error  # as before managed nodes: a bad parameter file exits at once
            self.trigger_activate()  # type: ignore[no-untyped-call]
        else:
            logger(self).info("unconfigured: waiting for the configure transition (autostart false)")

    # --- lifecycle ------------------------------------------------------------------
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
        self.enabled = settings.start_enabled
        self.implausible = ImplausibleRun(settings.implausible_disarm)
        publish = qos_profile(wire.PUBLISH_QOS)
        self._command_pub = self.create_publisher(JointState, wire.JOINT_COMMANDS, publish)
        self._state_pub = self.create_publisher(Float64MultiArray, wire.CONTROLLER_STATE, publish)
        self._record_gate = RecordGate(self._state_pub)
        if settings.ros2_control_topic:
            self._ros2_control_pub = self.create_publisher(
                Float64MultiArray, settings.ros2_control_topic, qos_profile(wire.COMMAND_QOS)
            )
        self._state_sub = self.create_subscription(
            JointState,
            wire.JOINT_STATES,
            self._on_state,
            qos_profile(wire.state_qos(settings.state_queue_depth)),
            raw=True,
        )
        logger(self).info(
            f"{config.control_mode} controller configured, {'armed' if self.enabled else 'disarmed'}: "
            f"{wire.JOINT_STATES} -> {wire.JOINT_COMMANDS}"
            + (f" and {settings.ros2_control_topic}" if self._ros2_control_pub else "")
        )
        return SUCCESS

    @transition
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Answer states with the law from the next one on; it starts afresh there (t = 0)."""
        assert self.controller is not None  # the state machine activates only a configured node
        self.controller.restart()
        if self._record_gate is not None:
            self._record_gate.reset()  # this run's first records go into the writer's history
        self.implausible.reset()  # re-activation is what re-arms a controller the envelope disarmed
        self._warm_start()
        self.stamps = StampPolicy()  # the pause is no time jump
        self.active = True
        logger(self).info("active: the reference starts at the next state")
        return SUCCESS

    @transition
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero effort at once, then every state answered with zero effort.

        Zeros rather than silence: a driver that holds its last command holds zero, a lockstep rig
        keeps stepping, and a rig's command watchdog sees a live controller that chose zero.
        """
        self.active = False
        self._zero_now()
        self._save_estimates()
        logger(self).info("inactive: zero effort to every state")
        return SUCCESS

    @transition
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop what configure built; no topic but diagnostics until the next configure."""
        self._destroy_topics()
        self.controller = self.settings = None
        logger(self).info("unconfigured")
        return SUCCESS

    @transition
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero effort (acknowledged by the readers), the learnt state saved if active, then the node ends."""
        was_active, self.active = self.active, False
        self._zero_now(wait=True)
        if was_active:
            self._save_estimates()
        if self.exit_code is None:
            self.exit_code = 0
        return SUCCESS

    @transition
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition failed: zero effort, drop what was built, back to unconfigured."""
        self.active = False
        self._zero_now()
        self._destroy_topics()
        self.controller = self.settings = None
        logger(self).error("a transition failed: unconfigured, zero effort sent")
        return SUCCESS

    # --- warm start (core/warmstart.py) -----------------------------------------------
    def _warm_start(self) -> None:
        """Load a compatible learnt-state file into the (restarted) controller; else a cold start."""
        path = self.settings.estimates_file if self.settings is not None else ""
        if not path or self.controller is None:
            return
        if not os.path.exists(path):
            logger(self).info(f"no learnt state in {path} yet: cold start")
            return
        try:
            differ = warmstart.restore(self.controller, warmstart.load(path))
        except EstimatesFileError as exc:
            logger(self).warn(f"learnt state refused, cold start: {exc}")
            return
        logger(self).info(
            f"warm start from {path}"
            + (f" (learnt with other {', '.join(differ)})" if differ else "")
            + f"; estimates held until t = {self.controller.hold_estimates_until:g} s"
        )

    def _save_estimates(self) -> None:
        """Write the learnt state, if the controller stepped since it was activated (else keep the file)."""
        path = self.settings.estimates_file if self.settings is not None else ""
        if not path or self.controller is None or not self.controller.started:
            return
        try:
            warmstart.save(path, warmstart.capture(self.controller))
        except EstimatesFileError as exc:
            logger(self).error(f"learnt state not saved: {exc}")
            return
        logger(self).info(f"learnt state saved to {path}")

    def _destroy_topics(self) -> None:
        for pub in (self._command_pub, self._state_pub, self._ros2_control_pub):
            if pub is not None:
                self.destroy_publisher(pub)
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
        self._command_pub = self._state_pub = self._ros2_control_pub = None
        self._record_gate = None
        self._state_sub = None

    def _zero_now(self, *, wait: bool = False) -> None:
        """Zero effort for the last stamp seen (a driver holding the last command gets zero now)."""
        if self._last_stamp is None or self._command_pub is None:
            return
        self._publish_command(self._last_stamp, 0.0)
        # Reliable delivery needs the writer alive until the readers have it.
        if wait and not self._command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT)):
            logger(self).warn("the zero-effort last command was not acknowledged by every reader")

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
        self.implausible.limit = settings.implausible_disarm
        if change.rebuild:
            logger(self).info("basis changed: rebuilt, estimates re-initialised (f_hat = 0, m_hat = nominal)")

    # --- arming -------------------------------------------------------------------
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """A shortcut inside the lifecycle: the law drives the motor only while active and armed."""
        if request.data and not self.enabled and self.controller is not None:
            self.controller.restart()  # the reference starts again at the next state
        self.enabled = bool(request.data)
        if not self.enabled:
            self._zero_now()
        response.success = True
        response.message = "armed" if self.enabled else "disarmed: zero effort"
        if not self.active:
            response.message += f" (lifecycle state {current_state(self)}: zero effort until active)"
        logger(self).info(response.message)
        return response

    # --- the control step -----------------------------------------------------------
    def _fault(self, kind: str, text: str) -> None:
        self.faults[kind] += 1
        log = logger(self).error if kind in _ERRORS else logger(self).warn
        log(f"{text} ({kind}: {self.faults[kind]} so far)", throttle_duration_sec=1.0)

    def callback_failed(self, exc: BaseException) -> None:
        """The runtime's report of an exception that escaped a callback (rclpy's own included)."""
        self.faults["callback_error"] += 1

    def _on_state(self, raw: bytes) -> None:
        started = self._last_state_at = time.perf_counter()
        try:
            msg = self._states.read(raw)
        except wire.CdrError as exc:
            self._fault("bad_state", f"joint_states not decodable ({exc}): no command")
        else:
            try:
                self._control(msg)
            except Exception as exc:  # whatever failed, the motor gets zero and the node runs on
                self._fault("step_error", f"control step failed: {format_exception(exc)}; zero effort")
                self._publish_command(wire.Stamp(msg.sec, msg.nanosec), 0.0)
            self.health.callback(time.perf_counter() - started)
        # After every state, answered or not (a stream of bad ones must still be reported).
        if self._diagnostics_due:  # the command is out: the rest of the period is free
            self._publish_diagnostics()

    def _control(self, msg: wire.JointStateData) -> None:
        """One state: checked completely before the stamp rules or the law see it."""
        controller, settings = self.controller, self.settings
        if controller is None or settings is None:
            return  # unconfigured (the subscription goes with cleanup; a state already taken is dropped)
        joints = self._joints
        x = joints.state(msg)
        if x is None:
            self._fault(
                "bad_state",
                f"joint_states without {joints.link_joint} and {joints.motor_joint} positions and velocities: "
                "no command",
            )
            return
        if not all(math.isfinite(v) for v in x):
            self._fault("bad_state", "joint_states with a non-finite value: no command")
            return
        try:
            state = controller.check_state(np.array(x))
        except ImplausibleStateError as exc:
            self._fault("implausible_state", f"joint_states outside the rig's envelope: {exc}; no command")
            if self.implausible.refused():
                self._zero_now()
                logger(self).error(
                    f"{self.implausible.run} states in a row outside the envelope: disarmed to zero effort "
                    "until activated again (ros2 lifecycle set /fjr_controller deactivate, then activate)"
                )
            return
        except FjrError as exc:
            self._fault("bad_state", f"joint_states refused: {exc}; no command")
            return
        self.implausible.accepted()
        stamp = wire.Stamp(msg.sec, msg.nanosec)
        decision = self.stamps.decide(wire.stamp_ns(msg.sec, msg.nanosec), jump=settings.time_jump_restart)
        if decision.action is StampAction.REPEAT:
            self.faults["repeated_stamp"] += 1
            self._publish_command(stamp, self.last_effort)  # same answer again
            return
        self.stamps.commit(decision)
        if decision.action is StampAction.SKIP:
            self._fault("stale_stamp", decision.why)
            return
        if decision.action is StampAction.RESTART:
            self._restart(decision.why)
        t = decision.t
        self._last_stamp = stamp
        if not (self.active and self.enabled) or self.implausible.tripped:
            self._publish_command(stamp, 0.0)
            return
        u_applied = joints.reported_effort(msg) if controller.started else None
        try:
            out = controller.step(state, t, u_applied=u_applied)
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
        self.health.stepped(
            stamp=wire.ns_seconds(wire.stamp_ns(msg.sec, msg.nanosec)),
            saturated=out.saturated,
            deflection=x[0] - x[2],
            s=out.s,
        )
        gate = self._record_gate
        if gate is None or not gate.open():
            return  # nobody records the internals (and the run's first records are in the history)
        record = wire.pack_controller_state(stamp, out, x[0], wire.CONTROL_MODE_CODES[controller.config.control_mode])
        gate.publisher.publish(self._record.pack(record))

    def _restart(self, why: str) -> None:
        self.faults["restarts"] += 1
        logger(self).warn(f"{why}: controller restarted (t = 0 at this state, estimates re-initialised)")
        if self.controller is not None:
            self.controller.restart()

    def _diagnostics_tick(self) -> None:
        """Once a DIAGNOSTICS_PERIOD: report now if no state is coming, else after the next command.

        While states flow the report waits for the next state's command to go out: built at an
        arbitrary point of a period it would delay the state that arrives meanwhile.
        """
        if self._diagnostics_due or time.perf_counter() - self._last_state_at >= DIAGNOSTICS_PERIOD:
            self._publish_diagnostics()  # no state since the last tick, or none for a period
        else:
            self._diagnostics_due = True

    def _publish_diagnostics(self) -> None:
        """The fault counters; WARN while new faults came in the last period."""
        self._diagnostics_due = False
        fresh = {k: v - self._reported[k] for k, v in self.faults.items() if v != self._reported[k]}
        self._reported = dict(self.faults)
        if _ERRORS.intersection(fresh) or self.implausible.tripped:
            level = ERROR
        else:
            level = WARN if fresh else OK
        lifecycle = current_state(self)
        tripped = "disarmed by implausible states until activated again; " if self.implausible.tripped else ""
        message = tripped + (
            "faults in the last period: " + ", ".join(f"{k} {v}" for k, v in fresh.items())
            if fresh
            else (("armed" if self.enabled else "disarmed") if lifecycle == "active" else lifecycle)
        )
        values = [(k, str(v)) for k, v in self.counters().items()]
        values.append(("armed", str(self.enabled).lower()))
        values.append(("lifecycle_state", lifecycle))
        values.append(("envelope_disarmed", str(self.implausible.tripped).lower()))
        name = self.get_name()
        status = wire.DiagnosticStatusData(level, f"{name}: input", message, name, tuple(values))
        stamp = wire.Stamp(*wire.ns_stamp(self.get_clock().now().nanoseconds))
        self._diagnostics_pub.publish(wire.encode_diagnostic_array(stamp, (status, self._health_status(lifecycle))))

    def _health_status(self, lifecycle: str) -> wire.DiagnosticStatusData:
        """Step rate and time, saturation, deflection, |s|, the estimates (fjr_control/health.py)."""
        now = time.monotonic()
        period, self._health_since = now - self._health_since, now
        controller = self.controller
        estimates: dict[str, float] = {}
        ratios: dict[str, float] = {}
        limit = math.inf
        if controller is not None:
            law, root = controller.law, math.sqrt(controller.law.basis.period)
            # |w| / sqrt(T): the RMS of the estimate over one basis period (orthonormal basis).
            estimates = {"f_hat_rms": float(np.linalg.norm(law.w_f)) / root}
            estimates["m_hat_rms"] = float(np.linalg.norm(law.w_m)) / root
            w_3 = None if controller.bias is None else controller.bias.w
            if w_3 is not None:
                estimates["z3_bias_rms"] = float(np.linalg.norm(w_3)) / root
            ratios = controller.bounds.ratios(
                w_f=law.w_f,
                w_m=law.w_m,
                integral_term=controller.config.lambda_**4 * law.integral_e,
                period=law.basis.period,
                w_3=w_3,
            )
            limit = controller.envelope.deflection_limit
        level, reasons, values = self.health.summary(
            period=max(period, 1e-9), deflection_limit=limit, estimates=estimates, ratios=ratios
        )
        message = "; ".join(reasons) if reasons else ("healthy" if lifecycle == "active" else lifecycle)
        pairs = (*values.items(), ("lifecycle_state", lifecycle), ("process", self.process_report))
        name = self.get_name()
        return wire.DiagnosticStatusData(WARN if level else OK, f"{name}: health", message, name, pairs)

    def _publish_command(self, stamp: wire.Stamp, u: float) -> None:
        if self._command_pub is None:
            return  # unconfigured: no command topic
        self.last_effort = u
        self._command_pub.publish(self._command.pack(stamp.sec, stamp.nanosec, (u,)))
        if self._ros2_control_pub is not None:
            self._ros2_control_pub.publish(wire.encode_float64_multiarray((), (u,)))

    def finish(self) -> None:
        """The shutdown transition (unless it came already): the last command is zero effort."""
        if current_state(self) != "finalized":
            self.trigger_shutdown()  # type: ignore[no-untyped-call]
            if current_state(self) != "finalized":  # the transition failed: zero effort all the same
                self._zero_now(wait=True)
        logger(self).info(
            f"stopping after {self.steps} steps; last command zero effort; faults: "
            + ", ".join(f"{k} {v}" for k, v in self.faults.items())
        )

    def counters(self) -> dict[str, Any]:
        return {"steps": self.steps, **self.faults}


def main(argv: Sequence[str] | None = None) -> int:
    return run(NODE_NAME, ControllerNode, argv)
