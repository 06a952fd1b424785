"""The sim's per-message rules, ROS-free: what each command, timer tick and start-up means.

``fjr_plant_sim/node.py`` only turns messages and timers into calls of these
classes and their answers into messages (doc/interfaces.md, "The sim").

- A command's motor effort is ``fjr_control.wire.JointMap.command_effort``:
  None when it is unusable (no motor joint, too short, not finite), ignored
  and counted.
- :func:`preroll` and :func:`measurement_stamp_ns`: a state is stamped with
  its measurement time, ``delay_periods`` before the rig's time; in lockstep
  the rig first rests ``delay_periods`` at zero effort, so the first state is
  the one measured at t = 0 (no stamp < 0) and a run of ``duration`` ends with
  the state measured at t = duration.
- :func:`lost_state`: whether the state the rig now holds is lost on the
  wire (``state_loss``): never the run's first or last; the caller does not
  publish it, and in lockstep does not wait for its answer, the rig holds its
  last command over the next interval.
- :class:`LockstepPacer`: lockstep pacing. Start once enough readers and a
  commander are matched; advance on the command stamped like the pending
  state; resend the pending state when its command has not come within
  ``resend_interval``; stop with an error after ``lockstep_timeout``.
- :class:`RealtimeHold`: zero-order hold of the latest valid command, zero
  effort once it is older than ``command_timeout`` on the steady clock, and
  the latency, jitter and missed-period figures.

Times are steady-clock seconds passed in by the caller; stamps are integer ns.
"""

from __future__ import annotations

import enum
import math
from typing import Protocol

from fjr_control.wire import ns_seconds
from fjr_plant_sim.rig import SimulatedRig


def preroll(rig: SimulatedRig) -> int:
    """Rest the rig ``delay_periods`` at zero effort (lockstep); return how many periods that was."""
    delay = rig.config.delay_periods
    for _ in range(delay):
        rig.measure()
        rig.advance(0.0)
    return delay


def measurement_stamp_ns(rig_ns: int, rig: SimulatedRig, period_ns: int) -> int:
    """The stamp of the state ``rig.measure()`` just gave: ``rig_ns`` less the rig's delay.

    The delay is the rig's own, in ns: whole periods (``period_ns`` each) without jitter, the
    sum of the true intervals with it. In lockstep ``rig_ns`` is the rig's time, so the stamp
    is the true sampling time.
    """
    del period_ns  # the rig counts its periods in ns itself
    return rig_ns - (rig.time_ns - rig.measurement_time_ns)


class Wire(Protocol):
    """What :func:`lost_state` reads of a rig: ``SimulatedRig``'s, or the batched rigs' shared clock and wire."""

    step_index: int

    @property
    def state_lost(self) -> bool: ...


def lost_state(rig: Wire, *, last_step: int) -> bool:
    """Whether the rig's current state, after an ``advance``, is lost: drawn by the rig, never the ``last_step``-th.

    The first state of a run is published before any advance, so it is never asked about. The
    node, the offline loop and the batched loop all decide by it.
    """
    return rig.state_lost and rig.step_index != last_step


class Watchdog(enum.Enum):
    WAIT = "wait"  # not started yet, or the command is not late
    START = "start"  # publish the first state
    RESEND = "resend"  # republish the pending state (its command may have gone to a reader not yet matched)
    TIMEOUT = "timeout"  # no matching command within lockstep_timeout: stop with an error


class Command(enum.Enum):
    STALE = "stale"  # not the pending state's command: counted, ignored
    IGNORED = "ignored"  # the pending state's, but unusable (command_effort None): wait for another
    ADVANCE = "advance"  # integrate one period with it, publish the next state
    DONE = "done"  # the last state's command: the run is over


class LockstepPacer:
    """Lockstep pacing from the commands only; the watchdog only starts, resends and times out."""

    def __init__(self, *, start_subscribers: int, resend_interval: float, lockstep_timeout: float, now: float) -> None:
        self.start_subscribers = start_subscribers
        self.resend_interval = resend_interval
        self.lockstep_timeout = lockstep_timeout
        self.started = False
        self.started_at = math.nan
        self.last_progress = now  # also bounds the wait for a controller before the start
        self.pending_ns: int | None = None  # stamp of the state waiting for its command

    def on_watchdog(self, now: float, *, subscribers: int, commanders: int) -> Watchdog:
        """A watchdog tick: ``subscribers`` of joint_states and ``commanders`` of joint_commands matched."""
        if not self.started and subscribers >= self.start_subscribers and commanders > 0:
            self.started = True
            self.started_at = self.last_progress = now
            return Watchdog.START
        late = now - self.last_progress
        if late > self.lockstep_timeout:
            return Watchdog.TIMEOUT
        if self.started and late > self.resend_interval:
            return Watchdog.RESEND
        return Watchdog.WAIT

    def sent(self, stamp_ns: int) -> None:
        """The state stamped ``stamp_ns`` went out and waits for its command."""
        self.pending_ns = stamp_ns

    def on_command(self, stamp_ns: int, u: float | None, now: float, *, last: bool) -> Command:
        """A command stamped ``stamp_ns`` with effort ``u`` (None: unusable); ``last``: the run's last state."""
        if stamp_ns != self.pending_ns:
            return Command.STALE
        if u is None:
            return Command.IGNORED
        self.last_progress = now
        return Command.DONE if last else Command.ADVANCE


class RealtimeHold:
    """Zero-order hold with a steady-clock timeout, and the realtime figures."""

    def __init__(self, *, command_timeout: float) -> None:
        self.command_timeout = command_timeout
        self.held = 0.0  # N m, the latest valid command
        self.held_at = -math.inf  # steady time it arrived
        self.held_ns: int | None = None  # stamp of the state it answered
        self.pending_ns: int | None = None  # stamp of the latest state sent
        self.latencies: list[float] = []  # s, state stamp to its first answer
        self.intervals: list[float] = []  # s between ticks
        self.missed = 0  # periods whose state had no answer by the next tick
        self.timed_out = 0  # periods applied at zero effort because the hold was stale
        self._tick_at: float | None = None

    def on_command(self, u: float, stamp_ns: int, *, now: float, now_ns: int) -> None:
        """A usable command; ``now_ns``: the node clock, for the latency from the state's stamp."""
        if stamp_ns != self.held_ns:  # the first answer to a state, late or not
            self.latencies.append(ns_seconds(now_ns - stamp_ns))
        self.held, self.held_at, self.held_ns = u, now, stamp_ns

    def tick(self, now: float) -> float | None:
        """A period boundary: the torque to apply over the period that ended (None at the first tick)."""
        if self._tick_at is None:
            self._tick_at = now
            return None
        self.intervals.append(now - self._tick_at)
        self._tick_at = now
        if self.held_ns is not None and self.held_ns != self.pending_ns:
            self.missed += 1
        stale = self.command_timeout > 0.0 and now - self.held_at > self.command_timeout
        if stale:
            if self.held_at > -math.inf:
                self.timed_out += 1
            return 0.0
        return self.held

    def sent(self, stamp_ns: int) -> None:
        self.pending_ns = stamp_ns
