"""What the controller does with each state it is sent: the per-message rules, without ROS.

:class:`StateHandler` is the controller node's policy (doc/interfaces.md,
"Stamps" and "Diagnostics"); the node decodes a ``joint_states`` message,
calls :meth:`StateHandler.on_state` and publishes the :class:`Answer`. The
order of the checks on a state:

1. the joints are found by name, ``position`` and ``velocity`` have the
   length of ``name``, x1..x4 are finite (else ``bad_state``, no command);
2. the state is inside the envelope of core/safety.py (else
   ``implausible_state``, no command; ``implausible_disarm`` in a row disarm);
3. its stamp decides (core/stamps.py): a step, the last command again, a
   stale stamp skipped, or a restart;
4. inactive, disarmed or disarmed by a watchdog: zero effort;
5. the step (the reported effort counts as the applied torque, see
   :func:`applied_torque`); runaway estimates and a non-finite command give
   zero effort;
6. the saturation watchdog (:class:`SaturationWatch`) sees the command.

A state refused at 1, 2 or by the step changes nothing: the next good state
gets, bit for bit, the command of a controller that never saw it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol

import numpy as np

from fjr_control.core.controller import ControlOutput, FlexibleJointController
from fjr_control.core.errors import EstimateBoundError, FjrError, ImplausibleStateError
from fjr_control.core.faults import ERROR, ERROR_FAULTS, FAULTS, OK, WARN
from fjr_control.core.health import HealthWindow, percentile
from fjr_control.core.plant import Vector
from fjr_control.core.safety import ImplausibleRun
from fjr_control.core.stamps import REPEAT, RESTART, SKIP, StampPolicy
from fjr_control.core.surface import integral_term

LEARN_INTERVALS = 100  # stamp intervals the expected period is learnt from when it is not set
LEARN_QUANTILE = 0.1  # of those intervals: below the gaps of lost states, above most jitter


class JointState(Protocol):
    """A decoded ``joint_states`` message (fjr_control/wire.py's JointStateData is one)."""

    @property
    def name(self) -> Sequence[str]: ...
    @property
    def position(self) -> Sequence[float]: ...
    @property
    def velocity(self) -> Sequence[float]: ...
    @property
    def effort(self) -> Sequence[float]: ...
    @property
    def sec(self) -> int: ...
    @property
    def nanosec(self) -> int: ...


class Rules(Protocol):
    """The node's settings the handler reads (fjr_control/parameters.py's ControllerNodeSettings)."""

    @property
    def time_jump_restart(self) -> float: ...
    @property
    def implausible_disarm(self) -> int: ...
    @property
    def saturation_disarm(self) -> float: ...
    @property
    def saturation_window(self) -> float: ...
    @property
    def expected_state_period(self) -> float: ...


# level, text, throttled (at most once a second: a stream of bad states must not flood the log)
LogSink = Callable[[int, str, bool], None]


class Answer(NamedTuple):
    """What to publish for one state."""

    command: float | None  # N m, stamped with the state's stamp; None: no command
    output: ControlOutput | None = None  # the step's internals, for the record; None: no step answered
    y: float = math.nan  # rad, the measured link angle, for the record
    zero_last: bool = False  # a watchdog disarmed now: zero effort for the last stamp stepped on


NO_COMMAND = Answer(None)
ZERO = Answer(0.0)


def applied_torque(started: bool, effort: Sequence[float], index: int, joints: int) -> float | None:
    """The torque the rig reports applied over the period that ended at the stamp, or None.

    It counts only once the controller has started (before its first step no command of its
    own was applied) and only when ``effort`` has an entry per joint and that entry is finite.
    """
    if started and len(effort) == joints:
        u = effort[index]
        if math.isfinite(u):
            return float(u)
    return None


class SaturationWatch:
    r"""The share of clipped commands over the last ``window`` s of stamps, and the disarm it trips.

    .. math:: \text{share} = \frac{\#\{k : t - W < t_k \le t,\ |u_{raw,k}| > u_{max}\}}{\#\{k : t - W < t_k \le t\}}

    The share counts (and can trip) only once the window is full, W after the first step:
    a start's transient is not judged on a few steps. ``limit`` 0: never trips.
    """

    def __init__(self, *, limit: float, window: float) -> None:
        self.limit = limit
        self.window = window
        # The window's stamps and clipped flags side by side: floats and bools, no tuple a step for the
        # cyclic collector to visit (a second of them is young at each collection).
        self._stamps: deque[float] = deque()
        self._flags: deque[bool] = deque()
        self._clipped = 0
        self._first = math.nan
        self.tripped = False

    def reset(self) -> None:
        self._stamps.clear()
        self._flags.clear()
        self._clipped = 0
        self._first = math.nan
        self.tripped = False

    @property
    def share(self) -> float:
        """The share over the window; NaN until the window is full."""
        stamps = self._stamps
        if not stamps or not stamps[-1] - self._first >= self.window:
            return math.nan
        return self._clipped / len(stamps)

    def stepped(self, t: float, clipped: bool) -> bool:
        """Count a command at stamp ``t`` (s); True when this one trips the disarm."""
        stamps, flags = self._stamps, self._flags
        if not t >= (stamps[-1] if stamps else -math.inf):  # a restarted timeline: a new window
            self.reset()
        if not stamps:
            self._first = t
        stamps.append(t)
        flags.append(clipped)
        self._clipped += clipped
        start = t - self.window
        while stamps[0] <= start:
            stamps.popleft()
            self._clipped -= flags.popleft()
        if self.tripped or not self.limit > 0.0:
            return False
        share = self.share
        self.tripped = share >= self.limit  # False while NaN
        return self.tripped


class StateHandler:
    """The controller node's per-message policy (module docstring); no ROS.

    ``joints``: the names of the link and the motor joint. ``log``: where the lines for an
    operator go (level, text, throttled); by default nowhere.
    """

    def __init__(self, *, joints: tuple[str, str], log: LogSink | None = None) -> None:
        self.joints = joints
        self._log: LogSink = log if log is not None else (lambda level, text, throttled: None)
        self.controller: FlexibleJointController | None = None
        self.rules: Rules | None = None
        self.active = False
        self.enabled = True
        self.implausible = ImplausibleRun(0)
        self.saturation = SaturationWatch(limit=0.0, window=1.0)
        self.stamps = StampPolicy()
        self.health = HealthWindow()
        self.faults = dict.fromkeys(FAULTS, 0)
        self._reported = dict(self.faults)  # as of the last input status
        self.steps = 0
        self.last_effort = 0.0  # N m, of the last command answered
        self.last_stamp: tuple[int, int] | None = None  # (sec, nanosec) of the last state stepped on
        self._names: Sequence[str] | None = None  # the joint names the indices below belong to
        self._link = self._motor = -1
        self._intervals: list[float] = []  # the first stamp intervals, while the period is learnt
        self._learnt_period = math.nan
        self._last_t = math.nan

    # --- lifecycle and settings -----------------------------------------------------------
    def configure(self, controller: FlexibleJointController, rules: Rules, *, enabled: bool) -> None:
        """Take a built controller and the node's rules; armed or not as ``enabled`` says."""
        self.controller = controller
        self.enabled = enabled
        self.implausible = ImplausibleRun(rules.implausible_disarm)
        self.saturation = SaturationWatch(limit=rules.saturation_disarm, window=rules.saturation_window)
        self.rules = rules
        self._names = None

    def reconfigure(self, rules: Rules) -> None:
        """New rules from the next state on (the watchdogs keep what they counted)."""
        self.rules = rules
        self.implausible.limit = rules.implausible_disarm
        self.saturation.limit, self.saturation.window = rules.saturation_disarm, rules.saturation_window

    def clear(self) -> None:
        """Cleanup: no controller; states are dropped until the next ``configure``."""
        self.controller = self.rules = None
        self.active = False
        self._names = None

    def activate(self) -> None:
        """Answer with the law from the next state on, which starts afresh (re-arms both watchdogs)."""
        if self.controller is not None:
            self.controller.restart()
        self.implausible.reset()
        self.saturation.reset()
        self.stamps = StampPolicy()  # the pause is no time jump
        self._intervals, self._learnt_period, self._last_t = [], math.nan, math.nan
        self.active = True

    def deactivate(self) -> tuple[int, int] | None:
        """Zero effort to every state from now on; the last stamp to send zero for at once."""
        self.active = False
        return self.zero_now()

    def arm(self, enabled: bool) -> tuple[int, int] | None:
        """Arm or disarm; arming restarts the law and re-arms the saturation watchdog.

        Returns the last stamp to send zero effort for at once when disarming, else None.
        """
        if enabled and (not self.enabled or self.saturation.tripped) and self.controller is not None:
            self.controller.restart()  # the reference starts again at the next state
            self.saturation.reset()
        self.enabled = enabled
        return None if enabled else self.zero_now()

    def zero_now(self) -> tuple[int, int] | None:
        """The last stamp stepped on, for a zero command now (None if there was none)."""
        if self.last_stamp is not None:
            self.last_effort = 0.0
        return self.last_stamp

    @property
    def disarmed_by(self) -> str:
        """The watchdog that keeps the controller at zero effort ('' if none)."""
        if self.implausible.tripped:
            return "implausible states"
        return "saturation" if self.saturation.tripped else ""

    # --- faults -----------------------------------------------------------------------
    def fault(self, kind: str, text: str) -> None:
        """Count a fault of ``kind`` (core/faults.py) and log one line (throttled)."""
        self.faults[kind] += 1
        self._log(ERROR if kind in ERROR_FAULTS else WARN, f"{text} ({kind}: {self.faults[kind]} so far)", True)

    def step_failed(self, text: str) -> Answer:
        """The node's step raised (something no rule expected): zero effort, counted as ``step_error``."""
        self.fault("step_error", f"control step failed: {text}; zero effort")
        self.last_effort = 0.0
        return ZERO

    def _refuse(self, kind: str, text: str) -> Answer:
        self.fault(kind, text)
        return NO_COMMAND

    def _find_joints(self, names: Sequence[str]) -> bool:
        if self._names is not None and names == self._names:
            return True
        try:
            self._link, self._motor = names.index(self.joints[0]), names.index(self.joints[1])
        except ValueError:
            return False
        self._names = tuple(names)  # the reader hands the same tuple back: the check above is cheap
        return True

    # --- one state ------------------------------------------------------------------------
    def on_state(self, state: JointState) -> Answer:
        """What to answer to one state (module docstring)."""
        controller, rules = self.controller, self.rules
        if controller is None or rules is None:
            return NO_COMMAND  # unconfigured
        names, position, velocity = state.name, state.position, state.velocity
        n = len(names)
        if not self._find_joints(names) or len(position) != n or len(velocity) != n:
            link, motor = self.joints
            return self._refuse(
                "bad_state", f"joint_states without {link} and {motor} positions and velocities: no command"
            )
        i, j = self._link, self._motor
        x = (position[i], velocity[i], position[j], velocity[j])
        if not all(map(math.isfinite, x)):
            return self._refuse("bad_state", "joint_states with a non-finite value: no command")
        try:
            checked = controller.check_state(x)
        except ImplausibleStateError as exc:
            self.fault("implausible_state", f"joint_states outside the rig's envelope: {exc}; no command")
            if not self.implausible.refused():
                return NO_COMMAND
            self._log(
                ERROR,
                f"{self.implausible.run} states in a row outside the envelope: disarmed to zero effort "
                "until activated again (ros2 lifecycle set /fjr_controller deactivate, then activate)",
                False,
            )
            return self._disarmed_now()
        except FjrError as exc:
            return self._refuse("bad_state", f"joint_states refused: {exc}; no command")
        self.implausible.accepted()
        return self._stamped(state, checked, x, j, n)

    def _stamped(
        self, state: JointState, checked: Vector, x: tuple[float, float, float, float], motor: int, n: int
    ) -> Answer:
        """A checked state: its stamp decides what it means (core/stamps.py), then the law answers."""
        controller, rules = self.controller, self.rules
        assert controller is not None and rules is not None
        decision = self.stamps.decide(state.sec * 1_000_000_000 + state.nanosec, jump=rules.time_jump_restart)
        if decision.action is REPEAT:
            self.faults["repeated_stamp"] += 1
            return Answer(self.last_effort)  # the same answer again
        self.stamps.commit(decision)
        if decision.action is SKIP:
            return self._refuse("stale_stamp", decision.why)
        if decision.action is RESTART:
            self.faults["restarts"] += 1
            self._log(
                WARN, f"{decision.why}: controller restarted (t = 0 at this state, estimates re-initialised)", False
            )
            controller.restart()
        t = decision.t
        self.last_stamp = (state.sec, state.nanosec)
        if math.isnan(self._learnt_period):  # learning the period: the first intervals
            self._learn_period(t)
        if not (self.active and self.enabled) or self.implausible.tripped or self.saturation.tripped:
            self.last_effort = 0.0
            return ZERO
        u_applied = applied_torque(controller.started, state.effort, motor, n)
        try:
            out = controller.step(checked, t, u_applied=u_applied)
        except EstimateBoundError as exc:  # the core has restarted: the next state is a fresh start
            self.fault("estimate_bound", f"{exc}: controller restarted, zero effort")
            self.last_effort = 0.0
            return ZERO
        except FjrError as exc:  # the core changes nothing when it refuses
            return self._refuse("bad_state", f"control step refused: {exc}")
        self.steps += 1
        if not math.isfinite(out.u):  # never a NaN to the motor
            self.fault("non_finite_command", "the law gave a non-finite command: zero effort")
            self.last_effort = 0.0
            return ZERO
        self.health.stepped(stamp=t, saturated=out.saturated, deflection=x[0] - x[2], s=out.s)
        if self.saturation.stepped(t, out.saturated):
            self._log(
                ERROR,
                f"{self.saturation.share:.0%} of the commands over the last {self.saturation.window:g} s clipped "
                f"at the effort limit (saturation_disarm {self.saturation.limit:g}): disarmed to zero effort "
                "until armed or activated again",
                False,
            )
            self.last_effort = 0.0
            return ZERO
        self.last_effort = out.u
        return Answer(out.u, out, x[0])

    def _disarmed_now(self) -> Answer:
        """A watchdog disarmed the controller at a state that gets no command: zero for the last stamp."""
        if self.last_stamp is None:
            return NO_COMMAND
        self.last_effort = 0.0
        return Answer(None, zero_last=True)

    def _learn_period(self, t: float) -> None:
        """Collect the first stamp intervals (called only until the period is learnt: LEARN_QUANTILE of them)."""
        last, self._last_t = self._last_t, t
        if not t > last:  # the first stamp
            return
        self._intervals.append(t - last)
        if len(self._intervals) >= LEARN_INTERVALS:
            self._learnt_period = percentile(self._intervals, LEARN_QUANTILE)
            self._intervals = []

    @property
    def expected_period(self) -> float:
        """The rig's period (s): ``expected_state_period``, or learnt from the first intervals (NaN until then)."""
        if self.rules is not None and self.rules.expected_state_period > 0.0:
            return self.rules.expected_state_period
        return self._learnt_period

    # --- diagnostics ----------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        return {"steps": self.steps, **self.faults}

    def input_status(self, lifecycle: str) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, values) of the input status: the faults since the last call (core/faults.py)."""
        fresh = {k: v - self._reported[k] for k, v in self.faults.items() if v != self._reported[k]}
        self._reported = dict(self.faults)
        disarmed = self.disarmed_by
        if ERROR_FAULTS.intersection(fresh) or disarmed:
            level = ERROR
        else:
            level = WARN if fresh else OK
        until = "until activated again" if self.implausible.tripped else "until armed or activated again"
        tripped = f"disarmed by {disarmed} {until}; " if disarmed else ""
        message = tripped + (
            "faults in the last period: " + ", ".join(f"{k} {v}" for k, v in fresh.items())
            if fresh
            else (("armed" if self.enabled else "disarmed") if lifecycle == "active" else lifecycle)
        )
        values = [(k, str(v)) for k, v in self.counters().items()]
        values.append(("armed", str(self.enabled).lower()))
        values.append(("lifecycle_state", lifecycle))
        values.append(("envelope_disarmed", str(self.implausible.tripped).lower()))
        values.append(("saturation_disarmed", str(self.saturation.tripped).lower()))
        return level, message, values

    def health_status(self, lifecycle: str, *, period: float) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, values) of the health status over the last ``period`` s (core/health.py)."""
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
                integral_term=integral_term(controller.config.lambda_, law.integral_e),
                period=law.basis.period,
                w_3=w_3,
            )
            limit = controller.envelope.deflection_limit
        level, reasons, values = self.health.summary(
            period=max(period, 1e-9),
            deflection_limit=limit,
            estimates=estimates,
            ratios=ratios,
            expected_period=self.expected_period,
            clipped_share=self.saturation.share,
        )
        message = "; ".join(reasons) if reasons else ("healthy" if lifecycle == "active" else lifecycle)
        return (WARN if level else OK), message, [*values.items(), ("lifecycle_state", lifecycle)]
