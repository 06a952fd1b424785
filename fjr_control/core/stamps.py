"""The controller's rule for the stamps of incoming states (doc/interfaces.md, "Stamps").

The time of the law is the stamp of the state it answers, so the stamps decide
what a state means:

- the first state starts the timeline (t = 0 there);
- a stamp later than the last one is a step;
- a repeat of the last stamp is answered with the last command again (a
  driver that resends its state is not stuck, and no second step is taken);
- a stamp up to ``jump`` s before the last one is skipped, unless
  ``stale_restart`` states in a row are (a new timeline: a restarted lockstep
  sim resending its first state, a bag replayed in a loop);
- a bigger jump back, or a gap forward of more than ``jump``, restarts the
  controller at that state (t = 0, estimates re-initialised), so no step ever
  has dt <= 0 or integrates across a gap. ``jump`` = 0: never restart on a jump.

Stamps are integers (ns) and t is computed from exact integer differences:
wall-clock stamps (~1.8e9 s) as doubles would carry ~0.2 us of rounding into
every dt. :meth:`StampPolicy.decide` changes nothing; :meth:`StampPolicy.commit`
applies a decision, so a state refused for another reason leaves no trace.
No ROS here: the node turns a message's stamp into ns and acts on the decision.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

STALE_RESTART = 3  # states in a row behind the last stamp that mean a new timeline, not a stray message


class StampAction(enum.Enum):
    STEP = "step"  # a control step at t
    REPEAT = "repeat"  # the last stamp again: the last command again, no step
    SKIP = "skip"  # behind the last stamp: no command (counted as stale)
    RESTART = "restart"  # restart the controller, then step at this state


# The actions as module constants: a class attribute of an Enum costs ~30x a global's lookup here.
STEP, REPEAT, SKIP, RESTART = StampAction.STEP, StampAction.REPEAT, StampAction.SKIP, StampAction.RESTART


class StampDecision(NamedTuple):
    """What a stamp means (a NamedTuple: one is built for every state)."""

    action: StampAction
    ns: int  # the stamp, ns
    t: float  # s since the first stamp of the node (the law's own t restarts with it)
    why: str = ""  # for RESTART and SKIP: what happened, for the log


class StampPolicy:
    """Decides what a state's stamp means (module docstring); changed only by ``commit``."""

    def __init__(self, *, stale_restart: int = STALE_RESTART) -> None:
        self.stale_restart = stale_restart
        self.epoch_ns: int | None = None  # the first stamp seen
        self.last_t: float | None = None  # s since epoch of the last stamp stepped on
        self.stale_run = 0  # states in a row whose stamp was behind the last one

    def decide(self, ns: int, *, jump: float) -> StampDecision:
        """What a state stamped ``ns`` means, for a ``jump`` (s) of time_jump_restart."""
        epoch = ns if self.epoch_ns is None else self.epoch_ns
        t = (ns - epoch) * 1.0e-9
        last = self.last_t
        if last is None:
            return StampDecision(STEP, ns, t)
        if not t > last:
            if t == last:
                return StampDecision(REPEAT, ns, t)
            back = last - t
            if (jump > 0.0 and back > jump) or self.stale_run + 1 >= self.stale_restart:
                return StampDecision(RESTART, ns, t, f"stamp jumped back {back:.3g} s")
            return StampDecision(SKIP, ns, t, "joint_states stamp does not advance: skipped")
        if jump > 0.0 and t - last > jump:
            return StampDecision(RESTART, ns, t, f"no state for {t - last:.3g} s")
        return StampDecision(STEP, ns, t)

    def commit(self, decision: StampDecision) -> None:
        """Apply a decision of ``decide`` (the latest one)."""
        if decision.action is REPEAT:
            return
        if decision.action is SKIP:
            self.stale_run += 1
            return
        if self.epoch_ns is None:
            self.epoch_ns = decision.ns
        self.stale_run = 0
        self.last_t = decision.t
