"""core/stamps.py without ROS: every stamp case the controller's DDS fault tests cover."""

from __future__ import annotations

import pytest

from fjr_control.core.stamps import STALE_RESTART, StampAction, StampPolicy

MS = 1_000_000  # ns
WALL = 1_797_000_000 * 1_000_000_000  # a wall-clock stamp, ns


def feed(policy, ns, jump=1.0):
    decision = policy.decide(ns, jump=jump)
    policy.commit(decision)
    return decision


def test_the_first_stamp_starts_the_timeline_and_later_ones_step_exactly():
    policy = StampPolicy()
    first = feed(policy, WALL)
    assert (first.action, first.t) == (StampAction.STEP, 0.0)
    later = feed(policy, WALL + 3 * MS + 7)
    # Exact integer differences: no rounding of a ~1.8e9 s wall-clock stamp.
    assert later.action is StampAction.STEP and later.t == (3 * MS + 7) * 1e-9


def test_decide_changes_nothing():
    policy = StampPolicy()
    feed(policy, WALL)
    before = (policy.epoch_ns, policy.last_t, policy.stale_run)
    for ns in (WALL, WALL - MS, WALL + 5 * 10**9, WALL + MS):
        policy.decide(ns, jump=1.0)
    assert (policy.epoch_ns, policy.last_t, policy.stale_run) == before


def test_a_repeat_of_the_last_stamp_is_answered_again_without_a_step():
    policy = StampPolicy()
    feed(policy, 0)
    feed(policy, MS)
    decision = feed(policy, MS)
    assert decision.action is StampAction.REPEAT
    assert policy.last_t == MS * 1e-9 and policy.stale_run == 0


def test_stale_stamps_are_skipped_and_a_run_of_them_is_a_new_timeline():
    policy = StampPolicy()
    for k in range(5):
        feed(policy, k * MS)
    actions = [feed(policy, (1 + k) * MS).action for k in range(STALE_RESTART)]
    assert actions == [StampAction.SKIP] * (STALE_RESTART - 1) + [StampAction.RESTART]
    assert policy.stale_run == 0 and policy.last_t == STALE_RESTART * MS * 1e-9
    assert feed(policy, (STALE_RESTART + 1) * MS).action is StampAction.STEP


def test_a_good_stamp_ends_a_run_of_stale_ones():
    policy = StampPolicy()
    for k in range(5):
        feed(policy, k * MS)
    for k in range(10):  # stale runs of STALE_RESTART - 1, each ended by a good stamp: never a restart
        for _ in range(STALE_RESTART - 1):
            assert feed(policy, MS).action is StampAction.SKIP
        assert policy.stale_run == STALE_RESTART - 1
        assert feed(policy, (10 + k) * MS).action is StampAction.STEP
        assert policy.stale_run == 0


@pytest.mark.parametrize(("back_ms", "action"), [(999, StampAction.SKIP), (1001, StampAction.RESTART)])
def test_a_jump_back_restarts_only_past_time_jump_restart(back_ms, action):
    policy = StampPolicy()
    feed(policy, 0)
    feed(policy, 2000 * MS)
    decision = feed(policy, (2000 - back_ms) * MS)
    assert decision.action is action
    if action is StampAction.RESTART:
        assert "jumped back 1" in decision.why


@pytest.mark.parametrize(("gap_ms", "action"), [(1000, StampAction.STEP), (1001, StampAction.RESTART)])
def test_a_gap_forward_restarts_only_past_time_jump_restart(gap_ms, action):
    policy = StampPolicy()
    feed(policy, 0)
    decision = feed(policy, gap_ms * MS)
    assert decision.action is action
    if action is StampAction.RESTART:
        assert decision.why.startswith("no state for 1")


def test_jump_zero_never_restarts_on_a_jump_but_a_stale_run_still_does():
    policy = StampPolicy()
    feed(policy, 0, jump=0.0)
    assert feed(policy, 10**12, jump=0.0).action is StampAction.STEP  # 1000 s gap
    assert feed(policy, 0, jump=0.0).action is StampAction.SKIP  # 1000 s back
    assert feed(policy, 0, jump=0.0).action is StampAction.SKIP
    assert feed(policy, 0, jump=0.0).action is StampAction.RESTART


def test_a_stamp_before_the_first_one_is_negative_t():
    policy = StampPolicy()
    feed(policy, 5 * 10**9)
    decision = policy.decide(0, jump=10.0)
    assert decision.action is StampAction.SKIP and decision.t == -5.0
