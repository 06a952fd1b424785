"""The rig's envelope as parameters (position_limit, velocity_limit, deflection_limit)
and the rule that disarms a controller fed implausible states (core/safety.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import ImplausibleStateError, InvalidArgumentError
from fjr_control.core.safety import ImplausibleRun, SafetyEnvelope
from fjr_control.parameters import controller_config


def derived(config):
    return SafetyEnvelope.from_model(
        config.nominal,
        effort_limit=config.effort_limit,
        reference_offset=config.reference_offset,
        reference_amplitude=config.reference_amplitude,
        reference_frequency=config.reference_frequency,
    )


def test_zero_keeps_the_derived_limit_and_a_value_replaces_it():
    default = FlexibleJointController(controller_config({}))
    assert default.envelope == derived(default.config)
    for name, value in (("position_limit", 3.0), ("velocity_limit", 40.0), ("deflection_limit", 0.05)):
        controller = FlexibleJointController(controller_config({name: value}))
        assert getattr(controller.envelope, name) == value
        others = {k: v for k, v in vars(controller.envelope).items() if k != name}
        assert others == {k: v for k, v in vars(derived(controller.config)).items() if k != name}


def test_a_negative_limit_is_refused():
    with pytest.raises(InvalidArgumentError, match="velocity_limit"):
        controller_config({"velocity_limit": -1.0})


LIMITS = {"position_limit": 3.0, "velocity_limit": 40.0, "deflection_limit": 0.05}


@pytest.mark.parametrize(
    ("index", "what"),
    [(0, "x1 (link angle)"), (2, "x3 (motor angle)"), (1, "x2 (link velocity)"), (3, "x4 (motor velocity)")],
)
def test_each_limit_is_the_edge_of_what_is_accepted(index, what):
    controller = FlexibleJointController(controller_config(LIMITS))
    limit = LIMITS["velocity_limit" if index in (1, 3) else "position_limit"]
    for sign in (1.0, -1.0):
        inside = np.zeros(4)
        inside[index] = sign * limit
        if index in (0, 2):
            inside[2 - index] = inside[index]  # no deflection: only the angle is at its limit
        controller.check_state(inside)
        outside = inside.copy()  # the other angle stays at its limit: a deflection of 3e-12 rad
        outside[index] = sign * limit * (1.0 + 1e-12)
        with pytest.raises(ImplausibleStateError, match=rf"{what.split()[0]}"):
            controller.check_state(outside)


def test_the_deflection_limit_is_on_x1_minus_x3():
    controller = FlexibleJointController(controller_config(LIMITS))
    controller.check_state(np.array([0.05, 0.0, 0.0, 0.0]))
    controller.check_state(np.array([0.0, 0.0, 0.05, 0.0]))
    with pytest.raises(ImplausibleStateError, match="deflection"):
        controller.check_state(np.array([0.0501, 0.0, 0.0, 0.0]))


def test_after_implausible_states_the_next_good_one_is_answered_as_if_they_never_came():
    params = {**LIMITS, "effort_limit": 5.0}
    seen = FlexibleJointController(controller_config(params))
    never = FlexibleJointController(controller_config(params))
    rng = np.random.default_rng(11)
    refused = 0
    for k in range(300):
        t = k * 1e-3
        for _ in range(int(rng.integers(0, 3))):
            bad = rng.normal(0.0, 0.003, size=4)
            bad[int(rng.integers(4))] = float(rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(2, 8))
            with pytest.raises(ImplausibleStateError):
                seen.step(bad, t)
            refused += 1
        x = rng.normal(0.0, 0.003, size=4)
        a, b = seen.step(x, t), never.step(x, t)
        assert a.u == b.u and a.s == b.s
    assert refused > 100
    assert np.array_equal(seen.law.w_f, never.law.w_f) and seen.law.integral_e == never.law.integral_e


def test_n_refused_in_a_row_trip_once_and_stay_tripped_until_reset():
    rule = ImplausibleRun(5)
    for _ in range(4):
        assert not rule.refused()
    rule.accepted()  # a good state ends the run
    for _ in range(4):
        assert not rule.refused()
    assert rule.refused() and rule.tripped  # the fifth in a row
    assert not rule.refused()  # tripped once, not again
    rule.accepted()
    assert rule.tripped  # a good state does not re-arm
    rule.reset()
    assert not rule.tripped and rule.run == 0


def test_limit_zero_never_trips():
    rule = ImplausibleRun(0)
    assert not any(rule.refused() for _ in range(10_000)) and not rule.tripped
    with pytest.raises(InvalidArgumentError):
        ImplausibleRun(-1)
