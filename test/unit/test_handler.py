"""core/handler.py: every row of the stamp and bad-input tables of doc/interfaces.md, without DDS.

Each case feeds StateHandler decoded states as the node does and checks the answer, the counters
and the diagnostics fields; commands are compared bit for bit with a core controller fed only the
states that should reach it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fjr_control import wire
from fjr_control.core import FlexibleJointController
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.faults import ERROR, FAULTS, OK, WARN
from fjr_control.core.handler import SaturationWatch, StateHandler, applied_torque
from fjr_control.parameters import controller_settings

PERIOD_NS = 1_000_000  # 1 ms
X = (0.02, 0.1, 0.02, 0.1)
JOINTS = (wire.LINK_JOINT, wire.MOTOR_JOINT)


def state(ns, x=X, *, names=JOINTS, effort=None, position=None, velocity=None):
    sec, nanosec = divmod(ns, 1_000_000_000)
    return wire.JointStateData(
        sec,
        nanosec,
        "",
        tuple(names),
        (x[0], x[2]) if position is None else tuple(position),
        (x[1], x[3]) if velocity is None else tuple(velocity),
        () if effort is None else tuple(effort),
    )


def built(**values):
    config, settings = controller_settings(values)
    return FlexibleJointController(config), settings


def handler(**values):
    """An active, armed handler with its log lines collected in ``h.lines``."""
    controller, settings = built(**values)
    lines: list[tuple[int, str]] = []
    h = StateHandler(joints=JOINTS, log=lambda level, text, throttled: lines.append((level, text)))
    h.configure(controller, settings, enabled=settings.start_enabled)
    h.activate()
    h.lines = lines  # type: ignore[attr-defined]
    return h


def reference(**values):
    return built(**values)[0]


def counters(h):
    return {k: v for k, v in h.counters().items() if v}


def input_values(h, lifecycle="active"):
    level, message, values = h.input_status(lifecycle)
    return level, message, dict(values)


# --- the stamp table ---------------------------------------------------------------------------


def test_later_stamps_step_once_each_as_the_core():
    h, core = handler(), reference()
    for k in range(5):
        answer = h.on_state(state(k * PERIOD_NS))
        assert answer.command == core.step(np.array(X), k * 1e-3).u and answer.output is not None
    assert counters(h) == {"steps": 5}


def test_the_same_stamp_again_gets_the_same_command_and_no_step():
    h = handler()
    for k in range(3):
        last = h.on_state(state(k * PERIOD_NS)).command
    again = h.on_state(state(2 * PERIOD_NS))
    assert again.command == last and again.output is None  # no record: no step
    assert counters(h) == {"steps": 3, "repeated_stamp": 1}


def test_an_earlier_stamp_is_skipped_and_the_next_good_one_goes_on():
    h, core = handler(), reference()
    for k in range(4):
        core.step(np.array(X), k * 1e-3)
        h.on_state(state(k * PERIOD_NS))
    for _ in range(2):  # first and second in a row: skipped, no command
        assert h.on_state(state(1 * PERIOD_NS)).command is None
    assert h.on_state(state(4 * PERIOD_NS)).command == core.step(np.array(X), 4e-3).u
    assert counters(h) == {"steps": 5, "stale_stamp": 2}


def test_the_third_earlier_stamp_in_a_row_restarts_there():
    h = handler(time_jump_restart=0.5)
    for k in range(10):
        h.on_state(state(k * PERIOD_NS))
    for k in (1, 2):
        assert h.on_state(state(k * PERIOD_NS)).command is None
    fresh = reference(time_jump_restart=0.5)
    answer = h.on_state(state(3 * PERIOD_NS))
    assert answer.command == fresh.step(np.array(X), 3e-3).u and answer.output.t == 0.0
    assert counters(h) == {"steps": 11, "stale_stamp": 2, "restarts": 1}
    assert any(level == WARN and "controller restarted" in text for level, text in h.lines)


@pytest.mark.parametrize("jump_ns", [-5 * PERIOD_NS, 5 * PERIOD_NS], ids=["back", "gap forward"])
def test_a_jump_beyond_time_jump_restart_restarts_at_once(jump_ns):
    h = handler(time_jump_restart=0.002)
    for k in range(10, 20):
        h.on_state(state(k * PERIOD_NS))
    answer = h.on_state(state(19 * PERIOD_NS + jump_ns))
    assert answer.output.t == 0.0 and answer.output.dt == 0.0
    assert h.faults["restarts"] == 1 and h.faults["stale_stamp"] == 0


def test_time_jump_restart_zero_turns_off_the_jump_and_gap_rules():
    h = handler(time_jump_restart=0.0, gamma_f=0.0, gamma_m=0.0)  # no estimate runs away over the gap
    h.on_state(state(0))
    assert h.on_state(state(10_000 * PERIOD_NS)).output.dt == pytest.approx(10.0)
    assert h.on_state(state(10 * PERIOD_NS)).command is None  # back: only skipped
    assert h.faults["restarts"] == 0 and h.faults["stale_stamp"] == 1


# --- the bad-input table ------------------------------------------------------------------------

BAD = {
    **{f"nan in x{i + 1}": dict(x=tuple(math.nan if j == i else v for j, v in enumerate(X))) for i in range(4)},
    "inf in x2": dict(x=(0.02, math.inf, 0.02, 0.1)),
    "-inf in x4": dict(x=(0.02, 0.1, 0.02, -math.inf)),
    "without link_joint": dict(names=("elbow", wire.MOTOR_JOINT)),
    "without motor_joint": dict(names=(wire.LINK_JOINT, "elbow")),
    "without names": dict(names=(), position=(), velocity=()),
    "position too short": dict(position=(0.0,)),
    "velocity too long": dict(velocity=(0.0, 0.0, 0.0)),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_a_bad_state_gets_no_command_and_leaves_no_trace(kind):
    h, core = handler(), reference()
    for k in range(3):
        h.on_state(state(k * PERIOD_NS))
        core.step(np.array(X), k * 1e-3)
    answer = h.on_state(state(3 * PERIOD_NS, **BAD[kind]))
    assert answer.command is None and answer.output is None and not answer.zero_last
    assert h.faults["bad_state"] == 1 and h.steps == 3
    assert h.on_state(state(3 * PERIOD_NS)).command == core.step(np.array(X), 3e-3).u  # its stamp was not taken
    assert input_values(h)[0] == WARN


def test_a_joint_order_and_extra_joints_are_free():
    h, core = handler(), reference()
    names = ("wrist", wire.MOTOR_JOINT, wire.LINK_JOINT)
    answer = h.on_state(state(0, names=names, position=(9.0, X[2], X[0]), velocity=(9.0, X[3], X[1])))
    assert answer.command == core.step(np.array(X), 0.0).u


def outside(h):
    """A finite state past the envelope's spring deflection (core/safety.py)."""
    return (2.0 * h.controller.envelope.deflection_limit, 0.0, 0.0, 0.0)


def test_a_state_outside_the_envelope_gets_no_command_and_leaves_no_trace():
    h, core = handler(), reference()
    for k in range(3):
        h.on_state(state(k * PERIOD_NS))
        core.step(np.array(X), k * 1e-3)
    assert h.on_state(state(3 * PERIOD_NS, x=outside(h))).command is None
    assert h.faults["implausible_state"] == 1 and h.faults["bad_state"] == 0
    assert h.on_state(state(3 * PERIOD_NS)).command == core.step(np.array(X), 3e-3).u


def test_implausible_disarm_states_in_a_row_disarm_until_activated_again():
    h = handler(implausible_disarm=3)
    h.on_state(state(0))
    far = outside(h)
    assert not h.on_state(state(PERIOD_NS, x=far)).zero_last
    h.on_state(state(2 * PERIOD_NS))  # a good one between: the run starts again
    answers = [h.on_state(state((3 + k) * PERIOD_NS, x=far)) for k in range(3)]
    assert [a.zero_last for a in answers] == [False, False, True]  # zero for the last stamp, at once
    assert h.zero_now() == (0, 2 * PERIOD_NS)
    assert h.on_state(state(10 * PERIOD_NS)).command == 0.0  # disarmed: zero effort, no step
    level, message, values = input_values(h)
    assert level == ERROR and values["envelope_disarmed"] == "true" and "implausible states" in message
    h.arm(True)  # re-arming does not lift the envelope's disarm ...
    assert h.on_state(state(11 * PERIOD_NS)).command == 0.0
    h.activate()  # ... activating does
    assert h.on_state(state(12 * PERIOD_NS)).output.t == 0.0
    assert input_values(h)[2]["envelope_disarmed"] == "false"


def test_runaway_estimates_give_zero_effort_an_error_and_a_fresh_start():
    overrides = dict(gamma_f=1e12, adaptation_on_saturation="continue", reference_offset=0.0, reference_amplitude=0.0)
    h = handler(**overrides)
    h.on_state(state(0, x=(0.0, 0.0, 0.0, 0.0)))
    assert h.on_state(state(PERIOD_NS, x=(0.5, 0.0, 0.5, 0.0))).command == 0.0
    assert h.faults["estimate_bound"] == 1 and input_values(h)[0] == ERROR
    fresh = reference(**overrides)
    small = (2e-7, 0.0, 2e-7, 0.0)
    assert h.on_state(state(2 * PERIOD_NS, x=small)).command == fresh.step(np.array(small), 2e-3).u


def test_a_non_finite_command_is_never_sent(monkeypatch):
    h = handler()
    out = h.controller.step(np.array(X), 0.0)
    h.controller.restart()
    monkeypatch.setattr(h.controller, "step", lambda *a, **k: out._replace(u=math.nan))
    assert h.on_state(state(0)).command == 0.0
    assert h.faults["non_finite_command"] == 1 and h.last_effort == 0.0


def test_a_step_the_core_refuses_is_a_bad_state_and_a_step_that_raises_gets_zero(monkeypatch):
    h = handler()

    def refuse(*args, **kwargs):
        raise InvalidArgumentError("refused")

    monkeypatch.setattr(h.controller, "step", refuse)
    assert h.on_state(state(0)).command is None and h.faults["bad_state"] == 1
    assert h.step_failed("boom").command == 0.0
    assert h.faults["step_error"] == 1 and input_values(h)[0] == ERROR
    assert input_values(h)[0] == OK  # nothing new since: the level falls back


@pytest.mark.parametrize(
    ("started", "effort", "expected"),
    [
        (False, (0.0, 0.3), None),  # before the first step no command of ours was applied
        (True, (0.0, 0.3), 0.3),
        (True, (), None),  # effort is optional
        (True, (0.3,), None),  # not one per joint
        (True, (0.0, math.nan), None),
    ],
)
def test_the_reported_effort_counts_as_applied_torque_only_when_it_can(started, effort, expected):
    assert applied_torque(started, effort, 1, 2) == expected


def test_the_reported_effort_reaches_the_law():
    h, core = handler(), reference()
    for k, u in enumerate((0.0, 0.7, -0.4)):
        answer = h.on_state(state(k * PERIOD_NS, effort=(0.0, u)))
        assert answer.command == core.step(np.array(X), k * 1e-3, u_applied=None if k == 0 else u).u


def test_inactive_and_disarmed_answer_zero_without_a_step():
    h = handler()
    h.on_state(state(0))
    assert h.deactivate() == (0, 0)
    assert h.on_state(state(PERIOD_NS)).command == 0.0 and h.steps == 1
    h.activate()
    assert h.arm(False) == (0, PERIOD_NS)
    assert h.on_state(state(2 * PERIOD_NS)).command == 0.0
    h.arm(True)
    assert h.on_state(state(3 * PERIOD_NS)).output.t == 0.0  # armed again: a fresh start
    assert input_values(h)[2]["armed"] == "true"


def test_unconfigured_states_are_dropped():
    h = StateHandler(joints=JOINTS)
    assert h.on_state(state(0)).command is None and sum(h.faults.values()) == 0


def test_the_input_status_lists_every_counter():
    level, message, values = input_values(handler())
    assert set(FAULTS) | {"steps", "armed", "lifecycle_state", "envelope_disarmed", "saturation_disarmed"} == set(
        values
    )
    assert (level, message) == (OK, "armed")
    assert input_values(handler(), "inactive")[1] == "inactive"


# --- degraded timing and saturation ---------------------------------------------------------------


def test_the_saturation_watch_counts_over_its_window_once_full():
    watch = SaturationWatch(limit=0.5, window=0.01)
    trips = [watch.stepped(k * 1e-3, k % 2 == 0) for k in range(10)]
    assert not any(trips) and math.isnan(watch.share)  # 9 ms of stamps: not full yet
    assert watch.stepped(10e-3, True)  # 6 of the 11 steps in (0, 10] ms... at the limit or past it
    assert watch.tripped and watch.share >= 0.5
    watch.reset()
    assert not watch.tripped and math.isnan(watch.share)
    off = SaturationWatch(limit=0.0, window=0.01)
    assert not any(off.stepped(k * 1e-3, True) for k in range(50)) and off.share == 1.0


def saturating(**values):
    """A handler whose law asks for far more than effort_limit: every command is clipped."""
    return handler(effort_limit=1e-3, reference_amplitude=0.5, gamma_f=0.0, gamma_m=0.0, **values)


def test_saturation_disarm_gives_zero_effort_and_an_error_until_armed_again():
    h = saturating(saturation_disarm=0.5, saturation_window=0.05)
    answers = [h.on_state(state(k * PERIOD_NS)) for k in range(200)]
    clipped = [a for a in answers if a.output is not None]
    assert clipped and all(a.output.saturated for a in clipped)
    tripped_at = len(clipped)  # the step that trips answers zero; then zero without a step
    assert 50 <= tripped_at <= 52
    assert all(a.command == 0.0 and a.output is None for a in answers[tripped_at:])
    level, message, values = input_values(h)
    assert level == ERROR and values["saturation_disarmed"] == "true" and "saturation" in message
    assert any(level == ERROR and "disarmed to zero effort" in text for level, text in h.lines)
    h.arm(True)  # re-armed: a fresh start, the watch counts again from nothing
    assert h.on_state(state(200 * PERIOD_NS)).output.t == 0.0
    assert input_values(h)[2]["saturation_disarmed"] == "false"


def test_saturation_disarm_zero_is_off_and_activation_re_arms():
    h = saturating(saturation_disarm=0.0, saturation_window=0.05)
    assert all(h.on_state(state(k * PERIOD_NS)).output.saturated for k in range(200))
    h = saturating(saturation_disarm=0.5, saturation_window=0.05)
    for k in range(100):
        h.on_state(state(k * PERIOD_NS))
    assert h.saturation.tripped
    h.activate()
    assert not h.saturation.tripped and h.on_state(state(100 * PERIOD_NS)).output is not None


def health(h, period=1.0):
    level, message, values = h.health_status("active", period=period)
    return level, message, dict(values)


@pytest.mark.parametrize(("lost", "warn"), [(0.0, False), (0.02, False), (0.5, True)])
def test_the_stamp_intervals_and_lost_states_on_the_health_status(lost, warn):
    rng = np.random.default_rng(4)
    h = handler(expected_state_period=1e-3)
    ns = 0
    for _ in range(1000):
        ns += PERIOD_NS + int(rng.normal(0.0, 20_000))  # 20 us of jitter
        if rng.random() >= lost:
            h.on_state(state(ns))
    level, message, values = health(h)
    assert float(values["expected_period_ms"]) == 1.0
    assert float(values["lost_share"]) == pytest.approx(lost, abs=0.04)
    median = float(values["state_period_ms"])
    assert float(values["state_period_p99_ms"]) >= median
    assert (level == WARN and "states lost" in message) is warn, (message, median)


@pytest.mark.parametrize(("interval_ns", "warn"), [(1_150_000, False), (1_250_000, True), (800_000, True)])
def test_a_median_interval_20_percent_off_the_period_warns(interval_ns, warn):
    h = handler(expected_state_period=1e-3)
    for k in range(300):
        h.on_state(state(k * interval_ns))
    _, message, values = health(h)
    assert float(values["state_period_ms"]) == pytest.approx(interval_ns * 1e-6)
    assert ("state interval" in message) is warn, message


def test_the_expected_period_is_learnt_when_not_set():
    h = handler()
    assert math.isnan(h.expected_period)
    for k in range(150):
        h.on_state(state(k * 2 * PERIOD_NS))  # a 500 Hz rig
    assert h.expected_period == pytest.approx(2e-3)
    assert float(health(h)[2]["lost_share"]) == 0.0


def test_clipped_commands_past_five_percent_warn():
    h = handler(effort_limit=0.05, saturation_disarm=0.0, expected_state_period=1e-3)
    for k in range(600):
        h.on_state(state(k * PERIOD_NS))
    level, message, values = health(h)
    share = float(values["saturated_share"])
    assert (level == WARN) is (share > 0.05) and ("saturated" in message) is (share > 0.05)
    assert values["clipped_share"] != "nan"


def test_rules_change_with_the_parameters():
    h = saturating(saturation_disarm=0.0, saturation_window=0.05)
    for k in range(100):
        h.on_state(state(k * PERIOD_NS))
    settings = dataclasses.replace(h.rules, saturation_disarm=0.5)
    h.reconfigure(settings)
    h.on_state(state(100 * PERIOD_NS))
    assert h.saturation.tripped


# --- what the DDS tests keep one case of --------------------------------------------------------


@pytest.mark.parametrize(
    ("index", "value"),
    [(0, 1e6), (0, 1e200), (3, 1e200), (1, 1e308), (1, -1e308)],
    ids=["x1=1e6", "x1=1e200", "x4=1e200", "x2=1e308", "x2=-1e308"],
)
def test_one_absurd_state_gets_no_command_and_leaves_no_trace(index, value):
    h, core = handler(effort_limit=2.0), reference(effort_limit=2.0)
    rng = np.random.default_rng(index)
    u_prev = None
    for k in range(200):
        x = rng.normal(0.0, 1e-6, size=4)
        effort = (0.0, 0.0 if u_prev is None else u_prev)
        if k == 100:
            bad = x.copy()
            bad[index] = value
            assert h.on_state(state(k * PERIOD_NS, tuple(bad), effort=effort)).command is None
            continue
        u = h.on_state(state(k * PERIOD_NS, tuple(x), effort=effort)).command
        assert u == core.step(x, k * 1e-3, u_applied=u_prev).u
        u_prev = u
    assert h.faults["implausible_state"] + h.faults["bad_state"] == 1


def test_random_states_and_stamps_give_only_safe_commands_and_the_handler_recovers():
    """The fuzz of the DDS test, longer: every command finite and within the limit."""
    rng = np.random.default_rng(2613)
    limit = 2.0
    params = dict(effort_limit=limit, position_limit=20.0, velocity_limit=200.0, implausible_disarm=4)
    h = handler(**params)
    ns = 10**9
    bad = list(BAD.values())
    for _ in range(1000):
        ns = max(ns + int(rng.choice([0, 1, -1, 10, -10_000, 30_000])) * 100_000, 0)
        roll = rng.random()
        if roll < 0.25:
            msg = state(ns, **bad[int(rng.integers(len(bad)))])
        elif roll < 0.5:
            msg = state(ns, tuple(rng.normal(0.0, 1.0, size=4) * 10 ** rng.uniform(2, 12)))
        else:
            x = tuple(rng.normal(0.0, 10 ** rng.uniform(-3, 0.5), size=4))
            msg = state(ns, x, effort=(0.0, float(rng.normal(0.0, 3.0))))
        answer = h.on_state(msg)
        if answer.command is not None:
            assert math.isfinite(answer.command) and abs(answer.command) <= limit
    h.activate()
    fresh = reference(**params)
    epoch, u_prev = ns + PERIOD_NS, None
    for k in range(30):
        x = rng.normal(0.0, 0.02, size=4)
        u = h.on_state(state(epoch + k * PERIOD_NS, tuple(x), effort=(0.0, u_prev or 0.0))).command
        assert u == fresh.step(x, k * 1e-3, u_applied=u_prev).u
        u_prev = u


def test_the_offline_loop_disarms_on_saturation_as_the_node():
    from fjr_control.closed_loop import run_closed_loop
    from fjr_plant_sim.rig import RigConfig

    config, _ = controller_settings(dict(effort_limit=1e-3, reference_amplitude=0.5, gamma_f=0.0, gamma_m=0.0))
    rig = RigConfig(period=1e-3, effort_limit=1e-3)
    watch = SaturationWatch(limit=0.5, window=0.02)
    result = run_closed_loop(config, rig, duration=0.1, saturation=watch)
    u = result.series["u"]
    assert watch.tripped and np.all(np.abs(u[:20]) == 1e-3) and np.all(u[21:] == 0.0)
    free = run_closed_loop(config, rig, duration=0.1)  # no watchdog: the law stays at the limit
    assert np.all(np.abs(free.series["u"]) == 1e-3)
