"""Safety in the core: a bad input leaves no trace, runaway estimates restart the controller, and a
configuration is refused before anything is built from it (core/safety.py, core/controller.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fjr_control.core import ControllerConfig, FlexibleJointController, PlantIntegrator, PlantParameters
from fjr_control.core.errors import EstimateBoundError, ImplausibleStateError, InvalidArgumentError
from fjr_control.core.safety import ANGLE_MARGIN, ENVELOPE_MARGIN, SafetyEnvelope
from fjr_control.parameters import CONTROLLER_SPECS, controller_config
from fjr_control.scenario import load_scenario

RIG = load_scenario("config/rig_1khz.yaml").controller
# The hand-tuned rig controller (31 functions): basis_count 15 below is a change of the basis for it.
HANDTUNED = load_scenario("test/fixtures/handtuned/rig_1khz.yaml").controller
PAPER = load_scenario("config/paper.yaml").controller
ABSURD = (1e6, -1e6, 1e200, -1e200, 1e308, -1e308)
# Past the envelope of the report's unlimited 1e6 N m too (its velocity limit is ~3e9 rad/s).
ABSURD_ANY = (1e12, -1e15, 1e200, -1e200, 1e308, -1e308)


def learnt_state(controller: FlexibleJointController) -> tuple:
    """Everything a step may change, as comparable values."""
    law, bias, pi = controller.law, controller.bias, controller.pi
    return (
        controller.start_stamp,
        controller.last_t,
        controller.reference,
        law.w_f.tobytes(),
        law.w_m.tobytes(),
        law.integral_e,
        law.last_u,
        law.last_saturated,
        None if bias is None else (bias.w.tobytes(), bias.xi, bias._rate),
        pi.integral,
        pi.last_raw,
    )


def test_envelope_is_derived_from_the_nominal_model_and_the_limit():
    c = RIG
    p = c.nominal
    env = SafetyEnvelope.from_model(
        p,
        effort_limit=c.effort_limit,
        reference_offset=c.reference_offset,
        reference_amplitude=c.reference_amplitude,
        reference_frequency=c.reference_frequency,
    )
    deflection = ENVELOPE_MARGIN * (2.0 + p.mass * p.gravity * p.com_length) / p.stiffness
    assert env.deflection_limit == pytest.approx(deflection, rel=1e-12)
    # The spring holding the full torque plus gravity is well inside, ten times that is the edge.
    assert 0.2 < deflection / ENVELOPE_MARGIN < 0.3
    assert env.position_limit == pytest.approx(4.0 * math.pi + deflection + ANGLE_MARGIN, rel=1e-12)
    omega_n = math.sqrt(p.stiffness * (1.0 / p.link_inertia + 1.0 / p.rotor_inertia))
    assert env.velocity_limit == pytest.approx(ENVELOPE_MARGIN * (10.0 * math.pi + omega_n * deflection), rel=1e-12)


@pytest.mark.parametrize("index", range(4))
@pytest.mark.parametrize("value", ABSURD)
def test_an_absurd_state_is_refused_and_changes_nothing(index, value):
    controller = FlexibleJointController(RIG)
    rng = np.random.default_rng(index)
    for k in range(20):
        controller.step(rng.normal(0.0, 1e-2, size=4), k * 1e-3, u_applied=None if k == 0 else 0.1)
    before = learnt_state(controller)
    x = rng.normal(0.0, 1e-2, size=4)
    x[index] = value
    with pytest.raises(ImplausibleStateError, match="outside the plausible"):
        controller.step(x, 0.020, u_applied=0.1)
    with pytest.raises(ImplausibleStateError):
        controller.check_state(x)
    assert learnt_state(controller) == before


@pytest.mark.slow  # 60 random runs, each on two controllers: seconds
def test_refused_states_leave_no_trace_property():
    """Random runs with absurd states inserted: the good states get exactly the commands of a run
    without them (bit for bit), for random configurations of both laws and every rig option."""
    rng = np.random.default_rng(10)
    inserted = 0
    for case in range(60):
        config = replace(
            RIG if case % 2 else PAPER,
            basis_count=int(rng.integers(3, 40)),
            surface=str(rng.choice(["proportional", "integral"])),
            control_mode=str(rng.choice(["asmc", "pi"], p=[0.8, 0.2])),
            adaptation_on_saturation=str(rng.choice(["continue", "freeze"])),
            accel_bias_gain=float(rng.choice([0.0, 100.0])),
        )
        clean = FlexibleJointController(config)
        dirty = FlexibleJointController(config)
        stamp = float(rng.uniform(0.0, 10.0))
        u_prev = None
        for _ in range(60):
            stamp += float(rng.uniform(1e-4, 2e-3))
            if rng.random() < 0.25:
                x = rng.normal(0.0, 0.05, size=4)
                x[int(rng.integers(4))] = float(rng.choice(ABSURD_ANY))
                with pytest.raises(ImplausibleStateError):
                    dirty.step(x, stamp, u_applied=u_prev)
                inserted += 1
                continue
            x = rng.normal(0.0, 0.05, size=4)
            a = clean.step(x, stamp, u_applied=u_prev)
            b = dirty.step(x, stamp, u_applied=u_prev)
            assert (a.u, a.s, a.f_hat, a.m_hat) == (b.u, b.s, b.f_hat, b.m_hat)
            u_prev = a.u
        assert learnt_state(clean)[3:] == learnt_state(dirty)[3:]
    assert inserted > 500


def test_a_proposal_that_is_not_committed_changes_nothing():
    controller = FlexibleJointController(replace(RIG, basis_count=7))
    for k in range(5):
        controller.step(np.array([0.01, 0.1, 0.01, 0.1]), k * 1e-3, u_applied=0.5)
    before = learnt_state(controller)
    law, bias, pi = controller.law, controller.bias, controller.pi
    assert bias is not None
    proposal = law.propose(np.array([1.0, 2.0, 3.0, 4.0]), 0.0, 0.005, 1e-3, u_applied=1.0)
    assert not np.array_equal(proposal.w_f, law.w_f)  # it does move the estimates ...
    bias.propose(3.0, 100.0, 0.005, 1e-3)
    pi.propose(1.0, 1e-3)
    assert learnt_state(controller) == before  # ... but only on commit
    law.commit(proposal)
    assert np.array_equal(law.w_f, proposal.w_f) and law.last_u == proposal.output.u


def test_runaway_estimates_restart_the_controller():
    """A step that would leave w_f past its bound is refused: EstimateBoundError, a restarted
    controller, and the next state answered exactly as a fresh controller answers it."""
    config = replace(RIG, gamma_f=1e12, adaptation_on_saturation="continue")
    controller = FlexibleJointController(config)
    controller.step(np.zeros(4), 0.0)
    with pytest.raises(EstimateBoundError, match="w_f at"):
        # Plausible (0.5 rad) but, with gamma_f = 1e12, one update moves w_f by ~1e16.
        controller.step(np.array([0.5, 0.0, 0.5, 0.0]), 1e-3, u_applied=0.0)
    assert not controller.started and not np.any(controller.law.w_f)
    x = np.array([0.01, 0.0, 0.01, 0.0])
    fresh = FlexibleJointController(config)
    assert controller.step(x, 2e-3).u == fresh.step(x, 2e-3).u


@pytest.mark.parametrize(
    ("name", "quantity"),
    [("integral", "integral_e"), ("w_m", "w_m"), ("w_3", "w")],
)
def test_every_learnt_quantity_is_bounded(name, quantity):
    controller = FlexibleJointController(RIG)
    controller.step(np.zeros(4), 0.0)
    bounds, period = controller.bounds, controller.law.basis.period
    if quantity == "integral_e":
        controller.law.integral_e = 1.01 * bounds.integral_term / RIG.lambda_**4
    elif quantity == "w_m":
        controller.law.w_m = controller.law.w_m * 0.0
        controller.law.w_m[4] = 2.0 * bounds.m_rms * math.sqrt(period)  # sin: small at t = 1e-3, not projected away
    else:
        assert controller.bias is not None
        controller.bias.w[3] = 1.01 * bounds.bias_rms * math.sqrt(period)
    with pytest.raises(EstimateBoundError, match=name):
        controller.step(np.zeros(4), 1e-3)
    assert not controller.started


def test_the_bounds_hold_over_the_reports_experiment():
    """The bound is far above what a working controller learns: 0.5 s of the report's run."""
    from fjr_plant_sim.rig import SimulatedRig

    scenario = load_scenario("config/paper.yaml")
    rig = SimulatedRig(scenario.rig)
    controller = FlexibleJointController(scenario.controller)
    worst = 0.0
    for k in range(5001):
        x = rig.measure()
        out = controller.step(x, rig.measurement_time, u_applied=rig.applied_effort if k else None)
        law = controller.law
        ratios = controller.bounds.ratios(w_f=law.w_f, w_m=law.w_m, integral_term=0.0, period=law.basis.period)
        worst = max(worst, *ratios.values())
        rig.advance(out.u)
    assert abs(rig.x[0] - controller.reference_at(rig.time)) < 1e-3  # it tracks ...
    assert worst < 1e-2  # ... with estimates a hundredfold inside their bound


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ({"link_inertia": 5e-324}, "link_inertia must be >= 1e-09"),
        ({"rotor_inertia": 5e-324}, "rotor_inertia must be >= 1e-09"),
        ({"basis_count": 2**62}, "basis_count must be <= 10000"),
        ({"basis_count": 2**63 - 1}, "basis_count must be <= 10000"),
        ({"stiffness": 1e308, "basis_count": 32}, r"of eq. \(5\)/\(8\) inf"),
        ({"effort_limit": 1e308}, "safety limit"),
    ],
)
def test_settings_that_cannot_be_built_are_refused_with_a_reason(values, words):
    with pytest.raises(InvalidArgumentError, match=words):
        config = controller_config(values)
        FlexibleJointController(RIG).prepare(config)


def test_prepare_then_apply_is_reconfigure():
    a = FlexibleJointController(HANDTUNED)
    b = FlexibleJointController(HANDTUNED)
    new = replace(HANDTUNED, eta=50.0, basis_count=15)
    change = a.prepare(new)
    assert change.rebuild and a.config is HANDTUNED  # nothing applied yet
    a.apply(change)
    b.reconfigure(new)
    x = np.array([0.01, 0.0, 0.01, 0.0])
    assert a.step(x, 0.0).u == b.step(x, 0.0).u


def test_the_plant_model_refuses_inertias_below_the_floor_and_ratios_that_overflow():
    with pytest.raises(InvalidArgumentError, match="link_inertia must be >= 1e-09"):
        PlantParameters(link_inertia=1e-200, rotor_inertia=1e-200)
    with pytest.raises(InvalidArgumentError, match="input_gain of eq"):
        PlantParameters(stiffness=1e295, link_inertia=1e-9, rotor_inertia=1e-9)  # K/I finite, K/(I J) not
    with pytest.raises(InvalidArgumentError, match="gravity_term"):
        PlantParameters(mass=1e308)


def test_a_period_of_too_many_sub_steps_is_refused():
    with pytest.raises(InvalidArgumentError, match="sub-steps"):
        PlantIntegrator(PlantParameters(), period=1.0, max_step=5e-324)


def test_parameter_floors_and_ceilings_are_stated_in_the_descriptions():
    specs = {spec.name: spec for spec in CONTROLLER_SPECS}
    assert "10,000" in specs["basis_count"].full_description and "<= 10000" in specs["basis_count"].full_description
    assert ">= 1e-09" in specs["link_inertia"].full_description
    # The defaults themselves build (the node starts with them).
    FlexibleJointController(ControllerConfig())
