"""fjr identify (analysis/identify.py, commands/identify.py): accuracy on the simulated rig, the
identities it rests on, its outputs and its refusals."""

import json
import math
import pickle
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from harness.bags import bag_joint_state, bag_record, fjr, write_bag
from harness.identification import MOTOR_COULOMB, RIG, STAMP_JITTER, TRUE, TRUE_B1, TRUE_B3, real_rig, truth
from harness.shared import computed_once

from fjr_control.analysis.identify import (
    PARAMETERS,
    Identification,
    IdentificationError,
    RunSamples,
    _initial_states,
    _segments,
    encoder_quantum,
    held,
    identify,
    least_squares_stage,
    offline_excitation_run,
    simulate_segments,
    stamp_sequence,
)
from fjr_control.commands import identify as identify_command
from fjr_control.core.config import ControllerConfig
from fjr_control.core.excitation import ExcitationSettings
from fjr_control.core.plant import PlantIntegrator, PlantParameters
from fjr_control.parameters import controller_config
from fjr_control.scenario import from_params, load_scenario
from fjr_control.wire import CONTROLLER_STATE_LAYOUT
from fjr_plant_sim.rig import RigConfig

T0_NS = 1_700_000_000 * 10**9


def excitation_rig():
    """The rig of ``excitation_run``: 30 % off the nominal, with friction, as a 1 kHz rig measures."""
    return RigConfig(
        period=1e-3,
        plant=TRUE,
        effort_limit=2.0,
        encoder_counts=4096,
        velocity_source="difference",
        delay_periods=1,
        noise_std=5e-4,
        seed=7,
        link_friction=TRUE_B1,
        motor_friction=TRUE_B3,
    )


# The runs and fits below are shared by several tests; computed once per session, also under xdist.
@pytest.fixture(scope="module")
def excitation_run(tmp_path_factory):
    """A default excitation run against ``excitation_rig``."""
    config = ControllerConfig(control_mode="excitation", effort_limit=2.0)
    return computed_once("excitation_run", lambda: offline_excitation_run(config, excitation_rig()), tmp_path_factory)


# The command in its own process, as a user runs it, with its ``identify`` wrapped to keep what it was
# handed and what it returned: its fit is the one fit of the run the tests below share.
KEEP_THE_FIT = """
import pickle, sys
from fjr_control.commands import identify as command
fit, kept = command.identify, []

def kept_fit(samples):
    result = fit(samples)
    kept.append((samples, result))
    return result

command.identify = kept_fit
from fjr_control.cli import main
code = main(sys.argv[2:])
with open(sys.argv[1], "wb") as stream:
    pickle.dump(kept, stream)
sys.exit(code)
"""


@dataclass(frozen=True)
class CommandRun:
    """``fjr identify BAG --json --output NOMINAL --plot FIGURE`` on a bag of ``excitation_run``."""

    bag: Path
    nominal: Path
    figure: Path
    stdout: str
    handed: tuple[RunSamples, ...]  # the samples the command gave its fit, once per call
    identified: Identification  # what that fit returned


def run_the_command(samples, directory):
    bag = samples_bag(directory / "run", samples)
    nominal, figure, kept = directory / "nominal.yaml", directory / "fit.png", directory / "kept.pickle"
    args = ["identify", bag, "--json", "--output", nominal, "--plot", figure]
    command = [sys.executable, "-c", KEEP_THE_FIT, str(kept), *map(str, args)]
    # From / so the installed package runs, as the fjr executable would; room for a fit on a loaded machine.
    out = subprocess.run(command, capture_output=True, text=True, timeout=1800, cwd="/", check=False)
    assert out.returncode == 0, out.stderr
    with kept.open("rb") as stream:
        fits = pickle.load(stream)  # written by the command's process above
    assert len(fits) == 1
    return CommandRun(bag, nominal, figure, out.stdout, tuple(s for s, _ in fits), fits[0][1])


@pytest.fixture(scope="module")
def command_run(excitation_run, tmp_path_factory):
    directory = tmp_path_factory.mktemp("identify_command")  # kept to the session's end, read by every worker
    return computed_once("identify_command", lambda: run_the_command(excitation_run, directory), tmp_path_factory)


@pytest.fixture(scope="module")
def identified(command_run):
    """The fit of ``excitation_run`` as its bag gives it (every state, stamps in whole ns), by the command."""
    return command_run.identified


def samples_bag(
    path, samples, *, saturated=None, topics=("/joint_states", "/joint_commands"), command_offset_ns=0, joints=None
):
    """joint_states (both angles) and joint_commands as a recorded run, plus fjr_controller/state if asked.

    ``joints``: (link, motor) names, after a third joint ``elbow`` in reverse order (a URDF's).
    """
    link, motor = joints or ("link_joint", "motor_joint")
    names = ["link_joint", "motor_joint"] if joints is None else ["elbow", motor, link]

    def positions(k):
        return [samples.y1[k], samples.y3[k]] if joints is None else [9.0, samples.y3[k], samples.y1[k]]

    if saturated is not None:
        topics = (*topics, "/fjr_controller/state")

    def messages():
        for k in range(len(samples.t)):
            if not np.isfinite(samples.y1[k]):
                continue  # a lost state: no message
            ns = T0_NS + round(samples.t[k] * 1e9)
            sec, nsec = divmod(ns, 10**9)
            msgs = {
                "/joint_states": bag_joint_state(
                    ns, names=names, position=positions(k), velocity=[0.0] * len(names), effort=[0.0] * len(names)
                ),
                "/joint_commands": bag_joint_state(ns, names=[motor], effort=[samples.u[k]]),
            }
            if saturated is not None:
                flags = {"stamp_sec": sec, "stamp_nanosec": nsec, "saturated": float(saturated[k])}
                msgs["/fjr_controller/state"] = bag_record(CONTROLLER_STATE_LAYOUT, flags)
            for topic in topics:
                if topic == "/joint_commands" and not np.isfinite(samples.u[k]):
                    continue  # a lost command: none recorded
                msg = msgs[topic]
                if topic == "/joint_commands" and command_offset_ns:
                    msg = bag_joint_state(ns + command_offset_ns, names=[motor], effort=[samples.u[k]])
                yield topic, ns + 50_000, msg

    return write_bag(path, messages())


def test_the_fit_simulation_is_the_rigs_integration_with_friction():
    params = PlantParameters(link_inertia=1.1e-4, stiffness=9.0, rotor_inertia=1.9e-3, mass=0.25)
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.0, 1.0, 400)
    integrator = PlantIntegrator(params, period=1e-3, substeps=4, link_friction=3e-5, motor_friction=1e-3)
    x = np.array([0.3, -1.0, 0.25, 2.0])
    expected = [x]
    for uk in u:
        x = integrator.advance(x, float(uk))
        expected.append(x)
    theta = np.array([[1.1e-4], [9.0], [1.9e-3], [0.25 * 9.81 * 0.02], [3e-5], [1e-3], [0.0], [0.0]])
    s1, s3 = simulate_segments(theta, np.array([[0.3], [-1.0], [0.25], [2.0]]), u[:, None], 1e-3, 2.5e-4)
    assert np.max(np.abs(s1[:, 0] - np.array(expected)[:, 0])) < 1e-12
    assert np.max(np.abs(s3[:, 0] - np.array(expected)[:, 2])) < 1e-12


@pytest.mark.slow
def test_the_torque_fixes_the_scale_of_every_parameter(excitation_run):
    # The link equation is homogeneous; the motor equation carries u. Scaling u by c with the same angles
    # is the rig with every parameter scaled by c: the estimates scale by c, all four (and the frictions).
    base, _ = least_squares_stage(excitation_run, delay=1, omega=600.0)
    scaled = RunSamples(
        period=excitation_run.period, t=excitation_run.t, y1=excitation_run.y1, y3=excitation_run.y3,
        u=3.0 * excitation_run.u,
    )  # fmt: skip
    tripled, _ = least_squares_stage(scaled, delay=1, omega=600.0)
    assert np.allclose(tripled, 3.0 * base, rtol=1e-9, atol=0.0)


@pytest.mark.slow
def test_identified_parameters_are_within_1_percent_of_the_truth(identified):
    true = truth()
    for name, value in true.items():
        estimate = identified.estimates[name]
        assert abs(estimate.value / value - 1.0) < 0.01, (name, estimate, value)
        assert 0.0 < estimate.std < 0.01 * value
    assert identified.delay_periods == 1
    assert identified.estimates["motor_friction"].value == pytest.approx(TRUE_B3, rel=0.05)
    assert identified.estimates["link_friction"].value == pytest.approx(TRUE_B1, rel=0.2)
    # The residual is at the measurement's own level: quantisation (q^2/12) plus the noise.
    q = 2 * math.pi / 4096
    assert identified.residual_rms < 1.2 * math.sqrt(q**2 / 12 + 5e-4**2)


@pytest.mark.slow
def test_the_command_writes_json_a_parameter_file_and_a_figure(monkeypatch, excitation_run, command_run):
    result = json.loads(command_run.stdout)
    assert set(result) == {*PARAMETERS, "fit"} and result["fit"]["delay_periods"] == 1
    # The bag holds the run's samples: every state and command, its stamps to the ns (the fit of the
    # command is the fit of those; test_identified_parameters_are_within_1_percent_of_the_truth checks it).
    (handed,) = command_run.handed
    assert_same_samples(handed, excitation_run, stamp_tolerance=1e-9)
    assert handed.period == pytest.approx(excitation_run.period, rel=1e-9)
    identified = command_run.identified
    for name in PARAMETERS:  # the JSON is that fit's numbers, far within their std
        assert set(result[name]) == {"value", "std"}
        expected = identified.estimates[name]
        assert result[name]["value"] == pytest.approx(expected.value, rel=1e-6, abs=1e-3 * expected.std)
    document = yaml.safe_load(command_run.nominal.read_text())
    config = controller_config(document["fjr_controller"]["ros__parameters"])
    n = config.nominal
    assert n.stiffness == pytest.approx(result["stiffness"]["value"])
    assert n.mass * n.gravity * n.com_length == pytest.approx(result["mgl"]["value"])
    import matplotlib.image

    assert matplotlib.image.imread(command_run.figure).shape[0] > 100

    # Without --json it prints a table. The fit is the one checked above, not run again: the stub
    # takes the bag's run (every state of it) and returns the command's fit of the same samples.
    def fitted(samples):
        assert samples.y1.shape == excitation_run.y1.shape and np.isfinite(samples.y1).all()
        return identified

    monkeypatch.setattr(identify_command, "identify", fitted)
    text = fjr("identify", command_run.bag).stdout
    assert "stiffness" in text and "delay 1 periods" in text


def fit_of_the_run(monkeypatch, identified):
    """The command's fit replaced by ``identified`` (a fit of the same run, checked above): the list of
    the samples the command handed it. The fit of a bag through the command runs once, end to end in its
    own process (``command_run``)."""
    handed = []

    def fitted(samples):
        handed.append(samples)
        return identified

    monkeypatch.setattr(identify_command, "identify", fitted)
    return handed


def assert_same_samples(got, expected, *, stamp_tolerance=0.0):
    """Every state, command and stamp of ``expected`` in ``got`` (lost ones as NaN where they are)."""
    assert got.t.shape == expected.t.shape
    assert np.max(np.abs(got.t - expected.t)) <= stamp_tolerance
    for name in ("y1", "y3", "u"):
        assert np.array_equal(getattr(got, name), getattr(expected, name), equal_nan=True), name


@pytest.mark.slow
def test_a_bag_with_a_urdfs_joint_names_is_identified_with_the_options(
    tmp_path, monkeypatch, excitation_run, command_run, identified
):
    bag = samples_bag(tmp_path / "run", excitation_run, joints=("arm_joint", "motor1"))
    out = fjr("identify", bag, check=False)
    assert out.returncode != 0 and "elbow, motor1, arm_joint" in out.stderr and "--link-joint" in out.stderr
    # The same samples under other names: the options select exactly the default-named bag's samples,
    # state for state (the fit of those is the one checked above), and the command reports that fit.
    handed = fit_of_the_run(monkeypatch, identified)
    fjr("identify", command_run.bag)  # the default-named bag of the run
    result = json.loads(fjr("identify", bag, "--json", "--link-joint", "arm_joint", "--motor-joint", "motor1").stdout)
    default, named = handed
    assert_same_samples(named, default)
    assert named.period == default.period
    assert_same_samples(named, excitation_run, stamp_tolerance=1e-9)  # the bag's stamps are whole ns
    for name in PARAMETERS:
        assert result[name] == {"value": identified.estimates[name].value, "std": identified.estimates[name].std}


def refusal(tmp_path, samples, **kwargs):
    bag = samples_bag(tmp_path / "bag", samples, **kwargs)
    out = fjr("identify", bag, *kwargs.pop("args", ()), check=False)
    assert out.returncode == 2 and out.stdout == "", out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    return lines[0]


def quiet(n):
    return RunSamples(period=1e-3, t=np.arange(n) * 1e-3, y1=np.zeros(n), y3=np.zeros(n), u=np.zeros(n))


def test_a_run_without_excitation_is_refused(tmp_path):
    assert "no excitation" in refusal(tmp_path, quiet(5000))


@pytest.mark.slow
def test_a_short_run_is_refused(tmp_path, excitation_run):
    n = 800
    short = RunSamples(
        period=1e-3, t=excitation_run.t[:n], y1=excitation_run.y1[:n], y3=excitation_run.y3[:n], u=excitation_run.u[:n]
    )
    assert "too short" in refusal(tmp_path, short)


def test_a_saturated_run_is_refused(tmp_path):
    flags = np.zeros(5000)
    flags[::10] = 1.0
    assert "saturated" in refusal(tmp_path, quiet(5000), saturated=flags)


def test_a_bag_without_commands_is_refused(tmp_path):
    assert "no joint_commands" in refusal(tmp_path, quiet(2000), topics=("/joint_states",))
    assert "no joint_states" in refusal(tmp_path / "b", quiet(2000), topics=("/joint_commands",))


@pytest.mark.slow
def test_a_window_too_short_is_refused(tmp_path, excitation_run):
    bag = samples_bag(tmp_path / "bag", excitation_run)
    out = fjr("identify", bag, "--window", "1", "2.5", check=False)
    assert out.returncode == 2 and "too short" in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_sweep_that_misses_the_spring_mode_is_refused():
    # 0.5-2 Hz moves the link as a rigid pendulum only: K, I and J are not in the data.
    rig = RigConfig(
        period=1e-3, effort_limit=2.0, encoder_counts=4096, velocity_source="difference", delay_periods=1,
        noise_std=5e-4,
    )  # fmt: skip
    config = ControllerConfig(
        control_mode="excitation", effort_limit=2.0, excitation=ExcitationSettings(band_high=2.0, duration=6.0)
    )
    samples = offline_excitation_run(config, rig)
    assert np.ptp(samples.y1) > 0.1  # it moved, but not the spring
    with pytest.raises(IdentificationError, match=r"excitation|does not identify"):
        identify(samples)


# --- a rig's clock and friction ------------------------------------------------------------------
@pytest.fixture(scope="module")
def jittered_run(tmp_path_factory):
    """The sim as an outside rig: I x1.22, K x0.83, J x1.1, M x1.4, 50 us of stamp jitter, 0.5 count of
    angle noise, one period of delay, 4096 counts and 0.02 N m of Coulomb friction on the motor."""
    config = ControllerConfig(control_mode="excitation", effort_limit=2.0)
    return computed_once("jittered_run", lambda: offline_excitation_run(config, real_rig(seed=1)), tmp_path_factory)


@pytest.fixture(scope="module")
def jittered_identified(jittered_run, tmp_path_factory):
    return computed_once("jittered_identified", lambda: identify(jittered_run), tmp_path_factory)


@pytest.mark.slow
def test_jittered_stamps_and_coulomb_friction_identify_within_1_percent(jittered_run, jittered_identified):
    assert np.std(np.diff(jittered_run.t)) > 40e-6  # the stamps are a rig's, not a grid
    for name, value in truth(RIG).items():
        estimate = jittered_identified.estimates[name]
        assert abs(estimate.value / value - 1.0) < 0.01, (name, estimate, value)
    motor = jittered_identified.estimates["motor_coulomb"]
    assert abs(motor.value / MOTOR_COULOMB - 1.0) < 0.1, motor
    assert abs(jittered_identified.estimates["link_coulomb"].value) < 0.1 * MOTOR_COULOMB
    assert jittered_identified.delay_periods == 1


def test_a_large_damping_shortens_the_initial_states_step_as_well_as_the_parameters():
    """Levenberg's damping acts on both blocks of the output error's normal equations: with the initial
    states undamped, a pass whose start velocities are poor can overshoot on every try and stay stuck."""
    from fjr_control.analysis.identify import _normal_equations

    rng = np.random.default_rng(5)
    rows, segments = 60, 7
    r, jg, jl = (
        rng.normal(size=(rows, segments)),
        rng.normal(size=(rows, 8, segments)),
        rng.normal(size=(rows, 4, segments)),
    )

    def step(damping):
        schur, rhs, hll_inv, hlg, gl = _normal_equations(r, jg, jl, damping)
        dp = -np.linalg.solve(schur, rhs)
        dx = -np.einsum("nij,nj->ni", hll_inv, gl + np.einsum("nij,j->ni", hlg, dp))
        return np.linalg.norm(dp), np.linalg.norm(dx)

    (dp0, dx0), (dp1, dx1) = step(0.0), step(1e6)
    assert dp1 < 1e-4 * dp0 and dx1 < 1e-4 * dx0, (dp0, dp1, dx0, dx1)


@pytest.mark.slow
def test_a_first_stage_some_percent_off_is_refined_not_refused():
    """The full rig's excitation (bench/full_rig.py, seed 0): rig_1khz_model_error.yaml's true plant without its
    load step, 0.5 count of angle noise, 50 us of stamp jitter and 0.03 N m of motor Coulomb friction. Its
    least-squares stage is percents off; the output-error stage must take it to the truth, not stop there."""
    scenario = load_scenario(Path(__file__).resolve().parents[2] / "config" / "rig_1khz_model_error.yaml")
    conditions = {"angle_noise_counts": 0.5, "stamp_jitter": 50e-6, "motor_coulomb": 0.03, "seed": 0}
    rig = replace(scenario.rig, load_step_time=0.0, load_step_factor=1.0, **conditions)
    config = ControllerConfig(control_mode="excitation", effort_limit=rig.effort_limit)
    result = identify(offline_excitation_run(config, rig))
    true = truth(rig.plant)
    assert max(abs(result.first_stage[name] / value - 1.0) for name, value in true.items()) > 0.02  # the case
    for name, value in true.items():
        estimate = result.estimates[name]
        assert abs(estimate.value / value - 1.0) < 0.01, (name, estimate, value)
    motor = result.estimates["motor_coulomb"]
    assert abs(motor.value / 0.03 - 1.0) < 0.1, motor


def test_the_fit_simulation_is_the_rigs_integration_over_jittered_intervals_with_coulomb_friction():
    # Intervals of 0.5 to 1.5 periods (in whole ns, as the rig's clock has them), Coulomb on both joints.
    params = PlantParameters(link_inertia=1.1e-4, stiffness=9.0, rotor_inertia=1.9e-3, mass=0.25)
    rng = np.random.default_rng(5)
    u = rng.uniform(-1.0, 1.0, 300)
    dt = np.rint(rng.uniform(0.5e-3, 1.5e-3, 300) * 1e9) * 1e-9
    frictions = {"link_friction": 3e-5, "motor_friction": 1e-3, "link_coulomb": 0.004, "motor_coulomb": 0.02}
    integrator = PlantIntegrator(params, period=1e-3, **frictions)
    theta = np.array([[1.1e-4], [9.0], [1.9e-3], [0.25 * 9.81 * 0.02], *([v] for v in frictions.values())])
    x0 = np.array([0.3, -1.0, 0.25, 2.0])
    s1, s3 = simulate_segments(theta, x0[:, None], u[:, None], dt[:, None], integrator.max_step, period=1e-3)
    x, expected = x0, [x0]
    for uk, dtk in zip(u, dt, strict=True):
        x = integrator.advance(x, float(uk), interval=float(dtk))
        expected.append(x)
    expected = np.array(expected)
    assert np.max(np.abs(s1[:, 0] - expected[:, 0])) < 1e-11
    assert np.max(np.abs(s3[:, 0] - expected[:, 2])) < 1e-11
    # The intervals matter: the same torques one period each end elsewhere.
    uniform, _ = simulate_segments(theta, x0[:, None], u[:, None], 1e-3, integrator.max_step)
    assert abs(uniform[-1, 0] - s1[-1, 0]) > 1e-3


def test_a_jacobians_columns_simulated_together_are_each_simulated_alone():
    # The fit's batch: parameter sets and starts per segment, the segments' intervals shared by the
    # sets (the coefficients are evaluated once per distinct pair and gathered to each column).
    rng = np.random.default_rng(11)
    segments, steps = 3, 40
    base = np.array([1.1e-4, 9.0, 1.9e-3, 0.05, 3e-5, 1e-3, 0.004, 0.02])
    thetas = [base] + [base * (1.0 + 1e-6 * (np.arange(8) == i)) for i in range(8)] + [base] * 2
    theta = np.concatenate([np.repeat(th[:, None], segments, axis=1) for th in thetas], axis=1)
    x0 = rng.normal(size=(4, theta.shape[1])) * np.array([[0.1], [1.0], [0.1], [1.0]])
    u = np.tile(rng.uniform(-1.0, 1.0, (steps, segments)), (1, len(thetas)))
    dt = np.tile(np.rint(rng.uniform(0.7e-3, 1.3e-3, (steps, segments)) * 1e9) * 1e-9, (1, len(thetas)))
    together = simulate_segments(theta, x0, u, dt, 2.5e-4, period=1e-3)
    for column in range(theta.shape[1]):
        alone = simulate_segments(
            theta[:, [column]], x0[:, [column]], u[:, [column]], dt[:, [column]], 2.5e-4, period=1e-3
        )
        for a, b in zip(together, alone, strict=True):
            assert np.max(np.abs(a[:, column] - b[:, 0])) < 1e-12, column


def test_a_longer_pass_starts_its_segments_where_the_shorter_pass_fitted_them():
    n = 2000
    t = np.arange(n) * 1e-3
    samples = RunSamples(1e-3, t, np.sin(3.0 * t), np.sin(2.0 * t), np.cos(5.0 * t))
    short, long = _segments(samples, 1, 0.1), _segments(samples, 1, 0.4)
    kept = short.starts[::2]  # the shorter pass's segments at 0, 0.2, 0.4 ... s
    states = np.arange(4 * kept.size, dtype=np.float64).reshape(4, kept.size)
    measured = _initial_states(long)
    x0 = _initial_states(long, (kept, states))
    for column, start in enumerate(long.starts):
        (found,) = np.flatnonzero(kept == start)  # every 0.4 s start is one of the kept ones
        np.testing.assert_array_equal(x0[:, column], states[:, found])
    odd = _initial_states(long, (short.starts[1::2], states[:, : short.starts[1::2].size]))
    np.testing.assert_array_equal(odd, measured)  # no start in common: the measured angles


def test_lost_states_are_rows_between_their_neighbours():
    stamps = np.array([0, 1000, 2010, 4000, 4990, 8000], dtype=np.int64) * 1000  # ns: gaps of ~2 and ~3 periods
    period, t, rows = stamp_sequence(stamps)
    assert period == pytest.approx(1e-3, rel=0.02)
    assert rows.tolist() == [0, 1, 2, 4, 5, 8]
    assert t[3] == pytest.approx((2.010e-3 + 4.0e-3) / 2) and np.all(np.diff(t) > 0)


def test_a_missing_command_is_held_for_a_few_states():
    u = np.array([np.nan, 1.0, np.nan, np.nan, 2.0, np.nan, np.nan, np.nan])
    assert np.array_equal(held(u, limit=2), [np.nan, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, np.nan], equal_nan=True)


def test_the_encoder_resolution_is_read_from_the_angles():
    q = 2 * np.pi / 4096
    angles = q * np.array([3, 4, 4, 7, -2, 0, 5], dtype=np.float64)
    assert encoder_quantum(angles) == pytest.approx(q, rel=1e-12)
    assert encoder_quantum(angles + 1e-4) == 0.0


@pytest.mark.slow
def test_a_jittered_bag_identifies_and_writes_a_twin_that_loads(
    tmp_path, monkeypatch, jittered_run, jittered_identified
):
    bag = samples_bag(tmp_path / "rig", jittered_run)
    twin, nominal = tmp_path / "twin.yaml", tmp_path / "nominal.yaml"
    # The command hands the fit the run's samples, its stamps to the nanosecond (jittered_identified is
    # their fit, checked above; the bring-up system test fits a jittered bag through the command end to end).
    handed = fit_of_the_run(monkeypatch, jittered_identified)
    result = json.loads(fjr("identify", bag, "--json", "--scenario", twin, "--output", nominal).stdout)
    (samples,) = handed
    assert_same_samples(samples, jittered_run, stamp_tolerance=1e-9)
    for name in ("link_coulomb", "motor_coulomb"):
        assert set(result[name]) == {"value", "std"} and result[name]["std"] > 0
    for name in PARAMETERS[:4]:
        assert result[name]["value"] == jittered_identified.estimates[name].value
    scenario = load_scenario(twin)
    n, f = scenario.controller.nominal, scenario.controller.friction
    assert n.stiffness == result["stiffness"]["value"] and f.motor_coulomb == result["motor_coulomb"]["value"]
    assert n.mass * n.gravity * n.com_length == pytest.approx(result["mgl"]["value"], rel=1e-12)
    rig = scenario.rig
    assert rig.plant == n and rig.motor_coulomb == f.motor_coulomb and rig.motor_friction == f.motor_friction
    assert rig.delay_periods == 1 and rig.encoder_counts == 4096 and rig.period == pytest.approx(1e-3, rel=1e-3)
    assert rig.stamp_jitter == pytest.approx(STAMP_JITTER, rel=0.1) and rig.state_loss == 0.0
    assert rig.angle_noise_counts == pytest.approx(0.5, abs=0.15)
    # Round trip: the parameters as read give the same configs again.
    again = from_params(scenario.controller_params, scenario.sim_params)
    assert again.controller == scenario.controller and again.rig == scenario.rig
    assert scenario.model_std["stiffness"] == result["stiffness"]["std"] > 0  # the fit's stds, for fjr tune
    assert scenario.model_std["mass"] * n.gravity * n.com_length == pytest.approx(result["mgl"]["std"], rel=1e-12)
    # --output is the same nominal model and frictions as a --params-file overlay.
    overlay = controller_config(yaml.safe_load(nominal.read_text())["fjr_controller"]["ros__parameters"])
    assert overlay.nominal == n and overlay.friction == f


def test_a_twin_carries_the_identified_stds_in_a_section_no_node_reads(tmp_path):
    from fjr_control.analysis.identify import Estimate, Identification, RigMeasurements
    from fjr_control.commands.identify import scenario_file

    values = truth(RIG) | {"link_friction": 1e-5, "motor_friction": 2e-3, "link_coulomb": 0.0, "motor_coulomb": 0.02}
    rel = dict(zip(PARAMETERS, (0.003, 0.0025, 0.0004, 0.006, 0.2, 0.01, 0.0, 0.005), strict=True))
    stds = {n: rel[n] * values[n] + (3e-5 if n == "link_coulomb" else 0.0) for n in PARAMETERS}
    result = Identification(
        estimates={n: Estimate(values[n], stds[n]) for n in PARAMETERS},
        delay_periods=1,
        residual_rms=6e-4,
        fit_ratio=0.01,
        first_stage={},
        samples=7000,
        duration=7.0,
    )
    rig = RigMeasurements(
        period=1e-3, stamp_jitter=5e-5, state_loss=0.0, encoder_counts=4096, noise_std=4e-4, angle_noise_counts=0.26
    )
    text = scenario_file(result, rig, tmp_path / "run")
    (tmp_path / "twin.yaml").write_text(text)
    document = yaml.safe_load(text)
    assert set(document) == {"fjr_controller", "fjr_plant_sim", "fjr_identify"}
    stds = document["fjr_identify"]["ros__parameters"]
    twin = load_scenario(tmp_path / "twin.yaml")
    # Each std in the unit of the value the twin writes; mass's is M g L's over g L, as the value is.
    for name in ("link_inertia", "stiffness", "rotor_inertia", "link_friction", "motor_friction", "motor_coulomb"):
        assert stds[f"{name}_std"] == twin.model_std[name] == result.estimates[name].std, name
    assert twin.model_std["link_coulomb"] == 3e-5
    n = twin.controller.nominal
    assert twin.model_std["mass"] / n.mass == pytest.approx(rel["mgl"], rel=1e-12)
    assert n.mass * n.gravity * n.com_length == pytest.approx(values["mgl"], rel=1e-12)
    # The two node sections are as before: nothing in them a node would refuse.
    again = from_params(twin.controller_params, twin.sim_params)
    assert again.controller == twin.controller and again.rig == twin.rig
    assert not any(key.endswith("_std") for key in twin.controller_params | twin.sim_params)


@pytest.mark.slow
def test_commands_stamped_apart_from_the_states_are_refused(tmp_path, excitation_run):
    # A command must carry the stamp of the state it answers: half a period off, none can be matched.
    assert "no joint_commands stamp" in refusal(tmp_path, excitation_run, command_offset_ns=500_000)


@pytest.mark.slow
def test_a_run_that_lost_a_third_of_its_states_is_refused(tmp_path, excitation_run):
    lossy = np.random.default_rng(2).random(len(excitation_run.t)) < 0.3
    lossy[[0, -1]] = False
    y1 = np.where(lossy, np.nan, excitation_run.y1)
    samples = RunSamples(period=1e-3, t=excitation_run.t, y1=y1, y3=excitation_run.y3, u=excitation_run.u)
    assert "lost or lack a command" in refusal(tmp_path, samples)
