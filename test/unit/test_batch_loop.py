"""The batched closed loop is N offline loops: each member matches run_closed_loop (the node's controller) alone."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fjr_control.batch.loop import Member, group_key, run_batch, run_members, run_single
from fjr_control.batch.rig import BatchRig
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

# The rig files with their hand-tuned controllers (test/fixtures/handtuned): these members were built on
# them (rig_1khz.yaml without an estimator, 31 functions, one batch shape).
CONFIG = Path(__file__).resolve().parents[1] / "fixtures" / "handtuned"
BASE = load_scenario(CONFIG / "rig_1khz.yaml")
MODEL_ERROR = load_scenario(CONFIG / "rig_1khz_model_error.yaml")
NOISY = load_scenario(CONFIG / "rig_1khz_noisy.yaml")
PERIODIC = load_scenario(CONFIG / "rig_1khz_periodic_load.yaml")
DURATION = 1.2


def rig_members():
    """Gains, true plants, loads, noise seeds, friction and the velocity filter differ; the loop's shape not."""
    return [
        Member(BASE.controller, BASE.rig),
        Member(MODEL_ERROR.controller, MODEL_ERROR.rig),
        Member(BASE.controller, NOISY.rig),  # one count of angle noise, no state estimator
        Member(PERIODIC.controller.with_values(lambda_=80.0, eta=60.0), replace(PERIODIC.rig, seed=3, noise_std=1e-4)),
        Member(
            BASE.controller.with_values(gamma_f=3000.0, adaptation_dead_zone=0.5, adaptation_leakage=0.0),
            replace(NOISY.rig, seed=7, link_friction=1e-4, motor_friction=2e-4, velocity_filter_time=2e-3),
        ),
        # A motor weaker than the controller thinks: the freeze rule sees the motor's clipping.
        Member(BASE.controller.with_values(lambda_=140.0), replace(MODEL_ERROR.rig, effort_limit=0.6)),
        # Coulomb friction on both (the Coulomb loop of the plant; the members above have none).
        Member(BASE.controller, replace(MODEL_ERROR.rig, seed=11, link_coulomb=0.005, motor_coulomb=0.03)),
    ]


@pytest.mark.slow
def test_each_member_of_a_batch_is_its_own_offline_run():
    members = rig_members()
    assert len({group_key(m) for m in members}) == 1
    results = run_batch(members, duration=DURATION, window=0.5, record=True)
    for member, result in zip(members, results, strict=True):
        single = run_closed_loop(member.controller, member.rig, duration=DURATION).series
        assert result.series is not None and not result.diverged
        np.testing.assert_allclose(result.series["t"], single["t"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.series["u"], single["u"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.series["u_raw"], single["u_raw"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.series["e"], single["e"], rtol=0, atol=1e-12)
    # The batch went through what makes the members differ: clipping (law and motor) and noise.
    assert max(r.clipped_share for r in results) > 0.0
    assert len({round(r.rms_error, 12) for r in results}) == len(results)


def test_the_batched_rig_is_the_single_rig():
    configs = [m.rig for m in rig_members()]
    batch = BatchRig(configs)
    rigs = [SimulatedRig(c) for c in configs]
    rng = np.random.default_rng(1)
    for _ in range(300):
        measured = batch.measure()
        u = rng.uniform(-3.0, 3.0, size=len(rigs))
        for i, rig in enumerate(rigs):
            np.testing.assert_allclose(measured[:, i], rig.measure(), rtol=1e-13, atol=1e-12)
            assert rig.measurement_time == batch.measurement_time
            rig.advance(float(u[i]))
        batch.advance(u)
        np.testing.assert_allclose(batch.x, np.stack([r.x for r in rigs], axis=1), rtol=1e-13, atol=1e-12)


@pytest.mark.slow
def test_members_are_grouped_and_the_rest_run_alone_with_the_same_figures():
    unstable = BASE.controller.with_values(eta=3000.0)  # eta T = 3 at 1 ms: past the eta T = 2 limit
    members = [
        Member(BASE.controller, BASE.rig),
        Member(BASE.controller.with_values(basis_count=11, surface="proportional"), MODEL_ERROR.rig),
        Member(BASE.controller.with_values(control_mode="pi"), BASE.rig),  # not batched: run alone
        Member(unstable, BASE.rig),
        Member(BASE.controller.with_values(basis_type="legendre", accel_bias_gain=0.0), replace(BASE.rig, period=5e-4)),
    ]
    results = run_members(members, duration=DURATION, window=0.5)
    for member, result in zip(members, results, strict=True):
        alone = run_single(member, duration=DURATION, window=0.5)
        assert result.diverged == alone.diverged
        for name in ("rms_error", "max_abs_error", "peak_effort", "u_total_variation_rate", "clipped_share"):
            got, want = getattr(result, name), getattr(alone, name)
            assert got == pytest.approx(want, rel=1e-9) or (math.isinf(got) and math.isinf(want)), name
    assert results[3].diverged and not results[0].diverged


def test_one_batch_has_one_shape():
    with pytest.raises(InvalidArgumentError, match="period"):
        BatchRig([BASE.rig, replace(BASE.rig, period=5e-4)])
    members = [Member(BASE.controller, BASE.rig), Member(BASE.controller.with_values(basis_count=11), BASE.rig)]
    with pytest.raises(InvalidArgumentError, match="one group"):
        run_batch(members, duration=0.1, window=0.05)


def kalman_members():
    """Kalman-estimator members (rig_1khz_noisy.yaml's estimator): gains, plants, loads, seeds, motors differ."""
    c = NOISY.controller
    return [
        Member(c, NOISY.rig),
        Member(c.with_values(gamma_f=3000.0, adaptation_leakage=0.0), replace(NOISY.rig, seed=5)),
        Member(c.with_values(accel_bias_gain=0.0, eta=50.0), replace(PERIODIC.rig, angle_noise_counts=1.0)),
        Member(c.with_values(basis_count=31), replace(MODEL_ERROR.rig, seed=2, angle_noise_counts=0.5)),
        Member(c.with_values(lambda_=90.0), replace(NOISY.rig, effort_limit=0.6, seed=9)),  # the motor clips
    ]


@pytest.mark.slow
def test_each_kalman_member_of_a_batch_is_its_own_offline_run():
    members = kalman_members()
    assert len({group_key(m) for m in members}) == 1
    results = run_batch(members, duration=DURATION, window=0.5, record=True)
    for member, result in zip(members, results, strict=True):
        single = run_closed_loop(member.controller, member.rig, duration=DURATION).series
        assert result.series is not None and not result.diverged
        for name in ("t", "u", "u_raw", "e"):
            np.testing.assert_allclose(result.series[name], single[name], rtol=0, atol=1e-12, err_msg=name)
    assert max(r.clipped_share for r in results) > 0.0
    assert len({round(r.rms_error, 12) for r in results}) == len(results)


@pytest.mark.slow
def test_the_estimator_settings_split_the_batches_and_each_is_its_own_run():
    other = NOISY.controller.with_values(state_estimator_torque_noise=0.1)
    members = [Member(NOISY.controller, NOISY.rig), Member(other, NOISY.rig), Member(BASE.controller, NOISY.rig)]
    assert len({group_key(m) for m in members}) == 3
    results = run_members(members, duration=DURATION, window=0.5)
    for member, result in zip(members, results, strict=True):
        alone = run_single(member, duration=DURATION, window=0.5)
        assert result.rms_error == pytest.approx(alone.rms_error, rel=1e-9)
        assert result.u_total_variation_rate == pytest.approx(alone.u_total_variation_rate, rel=1e-9)
    # The estimator's noise setting reaches the batch: the two estimates differ.
    assert results[0].rms_error != results[1].rms_error


def faulty(members, *, seed=9):
    """The same members on a rig's clock and wire (one batch shares them: the seed too) with Coulomb friction."""
    return [
        Member(
            m.controller,
            replace(m.rig, seed=seed, stamp_jitter=50e-6, state_loss=0.05, motor_coulomb=0.02 + 0.005 * (i % 3)),
        )
        for i, m in enumerate(members)
    ]


@pytest.mark.slow
@pytest.mark.parametrize("members", [rig_members, kalman_members], ids=["law", "kalman"])
def test_each_member_of_a_jittered_lossy_batch_with_coulomb_friction_is_its_own_offline_run(members):
    batch_members = faulty(members())
    assert len({group_key(m) for m in batch_members}) == 1
    # The Kalman members' per-interval models carry round-off through 1200 jittered steps: measured
    # 1.06e-12 N m apart at the last step (the law members stay within 1e-12).
    tolerance = 1e-12 if members is rig_members else 5e-12
    results = run_batch(batch_members, duration=DURATION, window=0.5, record=True)
    for member, result in zip(batch_members, results, strict=True):
        single = run_closed_loop(member.controller, member.rig, duration=DURATION).series
        assert result.series is not None and not result.diverged
        for name in ("t", "u", "u_raw", "e"):
            np.testing.assert_allclose(result.series[name], single[name], rtol=0, atol=tolerance, err_msg=name)
    t = results[0].series["t"]
    assert np.std(np.diff(t)) > 3e-5  # the shared clock jittered
    u = results[0].series["u"]
    assert np.sum(u[1:] == u[:-1]) > 20  # lost states held the last command


def test_the_clock_and_wire_split_the_batches():
    one = Member(BASE.controller, replace(BASE.rig, stamp_jitter=50e-6, seed=1))
    assert group_key(one) != group_key(Member(BASE.controller, replace(one.rig, seed=2)))
    assert group_key(Member(BASE.controller, replace(BASE.rig, seed=1))) == group_key(
        Member(BASE.controller, replace(BASE.rig, seed=2))
    )  # without faults the seed is the noise's only
    with pytest.raises(InvalidArgumentError, match="stamp_jitter"):
        BatchRig([one.rig, replace(one.rig, seed=2)])
