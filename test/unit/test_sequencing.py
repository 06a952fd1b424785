"""fjr_plant_sim/sequencing.py without ROS: every case the sim's DDS fault tests cover."""

from __future__ import annotations

import math

import pytest

from fjr_control.wire import JointMap
from fjr_plant_sim.rig import RigConfig, SimulatedRig
from fjr_plant_sim.sequencing import (
    Command,
    LockstepPacer,
    RealtimeHold,
    Watchdog,
    measurement_stamp_ns,
    preroll,
)

MS = 1_000_000
command_effort = JointMap().command_effort  # the sim's reading of a command


@pytest.mark.parametrize(
    ("names", "efforts"),
    [
        (["motor_joint"], [math.nan]),
        (["motor_joint"], [math.inf]),
        (["motor_joint"], [-math.inf]),
        (["elbow"], [2.0]),
        ([], [2.0]),
        (["motor_joint"], []),
        (["link_joint", "motor_joint"], [2.0]),
    ],
    ids=["nan", "+inf", "-inf", "wrong joint", "no names", "no effort", "effort shorter than names"],
)
def test_an_unusable_command_gives_no_effort(names, efforts):
    assert command_effort(names, efforts) is None


def test_the_motor_effort_is_found_by_name():
    assert command_effort(["link_joint", "motor_joint"], [0.0, -1.5]) == -1.5
    assert command_effort(["motor_joint", "link_joint"], [3.0, 0.0]) == 3.0


def test_preroll_makes_the_first_delayed_state_the_one_measured_at_zero():
    rig = SimulatedRig(RigConfig(period=1e-3, delay_periods=3, initial_state=(0.1, 0.0, 0.1, 0.0)))
    assert preroll(rig) == 3
    assert rig.step_index == 3
    y = rig.measure()
    assert rig.measurement_time == 0.0
    assert y[0] == pytest.approx(0.1)  # the rig rested at its initial state
    # Stamped with its measurement time: the rig's time less the delay, in exact ns.
    assert measurement_stamp_ns(3 * MS, rig, MS) == 0


def test_without_delay_the_stamp_is_the_rigs_time():
    rig = SimulatedRig(RigConfig(period=1e-3))
    assert preroll(rig) == 0
    rig.measure()
    assert measurement_stamp_ns(7 * MS, rig, MS) == 7 * MS


def pacer(now=0.0, **kw):
    return LockstepPacer(
        start_subscribers=kw.get("start_subscribers", 2), resend_interval=0.1, lockstep_timeout=1.0, now=now
    )


def test_lockstep_starts_only_with_enough_readers_and_a_commander():
    p = pacer()
    assert p.on_watchdog(0.05, subscribers=1, commanders=1) is Watchdog.WAIT
    assert p.on_watchdog(0.06, subscribers=2, commanders=0) is Watchdog.WAIT
    assert p.on_watchdog(0.5, subscribers=2, commanders=0) is Watchdog.WAIT  # not resent before the start
    assert p.on_watchdog(0.57, subscribers=2, commanders=1) is Watchdog.START
    assert p.started and p.started_at == 0.57
    assert p.on_watchdog(0.60, subscribers=2, commanders=1) is Watchdog.WAIT  # already started


def test_lockstep_times_out_waiting_for_a_controller():
    p = pacer()
    assert p.on_watchdog(1.01, subscribers=0, commanders=0) is Watchdog.TIMEOUT


def test_lockstep_resends_a_late_command_then_times_out():
    p = pacer()
    p.on_watchdog(0.0, subscribers=2, commanders=1)
    p.sent(0)
    assert p.on_watchdog(0.05, subscribers=2, commanders=1) is Watchdog.WAIT
    assert p.on_watchdog(0.15, subscribers=2, commanders=1) is Watchdog.RESEND
    assert p.on_watchdog(0.95, subscribers=2, commanders=1) is Watchdog.RESEND
    assert p.on_watchdog(1.05, subscribers=2, commanders=1) is Watchdog.TIMEOUT


def test_lockstep_advances_only_on_the_pending_states_usable_command():
    p = pacer()
    p.on_watchdog(0.0, subscribers=2, commanders=1)
    p.sent(5 * MS)
    assert p.on_command(4 * MS, 1.0, 0.5, last=False) is Command.STALE
    assert p.last_progress == 0.0  # a stale command is no progress
    assert p.on_command(5 * MS, None, 0.6, last=False) is Command.IGNORED
    assert p.last_progress == 0.0
    assert p.on_command(5 * MS, 1.0, 0.7, last=False) is Command.ADVANCE
    assert p.last_progress == 0.7
    p.sent(6 * MS)
    assert p.on_watchdog(0.75, subscribers=2, commanders=1) is Watchdog.WAIT  # progress reset the clock
    assert p.on_command(6 * MS, 1.0, 0.8, last=True) is Command.DONE


def test_realtime_holds_the_latest_command_and_zeroes_it_after_the_timeout():
    timeout, period = 0.05, 0.005
    hold = RealtimeHold(command_timeout=timeout)
    assert hold.tick(0.0) is None  # the first tick starts the clock
    assert hold.tick(period) == 0.0  # nothing received yet
    hold.sent(1 * MS)
    hold.on_command(1.5, 1 * MS, now=0.006, now_ns=1 * MS + 600_000)
    assert hold.latencies == [pytest.approx(0.0006)]
    applied = []
    k = 2
    while True:  # the controller died after that command
        u = hold.tick(k * period)
        applied.append(u)
        if u == 0.0:
            break
        k += 1
    assert set(applied[:-1]) == {1.5}
    # Zero effort at the first tick past the timeout: within timeout + one period of the command.
    zero_at = k * period
    assert timeout < zero_at - 0.006 <= timeout + period
    assert hold.timed_out == 1
    assert hold.tick((k + 1) * period) == 0.0  # and it stays zero


def test_a_command_timeout_of_zero_holds_forever():
    hold = RealtimeHold(command_timeout=0.0)
    hold.tick(0.0)
    hold.on_command(-0.5, 0, now=0.0, now_ns=0)
    assert hold.tick(1e6) == -0.5 and hold.timed_out == 0


def test_missed_periods_are_the_states_without_an_answer_by_the_next_tick():
    hold = RealtimeHold(command_timeout=1.0)
    hold.tick(0.0)
    hold.sent(0)
    hold.on_command(1.0, 0, now=0.001, now_ns=1 * MS)
    hold.tick(0.005)  # answered
    hold.sent(5 * MS)
    hold.tick(0.010)  # not answered: missed
    hold.on_command(1.0, 5 * MS, now=0.011, now_ns=11 * MS)  # late, still its first answer
    hold.on_command(1.0, 5 * MS, now=0.012, now_ns=12 * MS)  # a repeat: no second latency
    assert hold.missed == 1
    assert len(hold.latencies) == 2 and hold.latencies[1] == pytest.approx(0.006)
