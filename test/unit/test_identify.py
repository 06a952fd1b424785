"""fjr identify (analysis/identify.py, commands/identify.py): accuracy on the simulated rig, the
identities it rests on, its outputs and its refusals."""

import json
import math

import numpy as np
import pytest
import yaml
from harness.bags import fjr
from harness.identification import TRUE, TRUE_B1, TRUE_B3, truth

from fjr_control.analysis.identify import (
    PARAMETERS,
    IdentificationError,
    RunSamples,
    identify,
    least_squares_stage,
    offline_excitation_run,
    simulate_segments,
)
from fjr_control.core.config import ControllerConfig
from fjr_control.core.excitation import ExcitationSettings
from fjr_control.core.plant import PlantIntegrator, PlantParameters
from fjr_control.parameters import controller_config
from fjr_control.wire import CONTROLLER_STATE_LAYOUT
from fjr_plant_sim.rig import RigConfig

T0_NS = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def excitation_run():
    """A default excitation run against a rig 30 % off the nominal, with friction, as a 1 kHz rig measures."""
    rig = RigConfig(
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
    return offline_excitation_run(ControllerConfig(control_mode="excitation", effort_limit=2.0), rig)


@pytest.fixture(scope="module")
def identified(excitation_run):
    return identify(excitation_run)


def write_bag(path, samples, *, saturated=None, topics=("/joint_states", "/joint_commands"), joints=None):
    """joint_states (both angles) and joint_commands as a recorded run, plus fjr_controller/state if asked.

    ``joints``: (link, motor) names, after a third joint ``elbow`` in reverse order (a URDF's).
    """
    link, motor = joints or ("link_joint", "motor_joint")
    names = ["link_joint", "motor_joint"] if joints is None else ["elbow", motor, link]

    def positions(k):
        return [samples.y1[k], samples.y3[k]] if joints is None else [9.0, samples.y3[k], samples.y1[k]]

    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    JS, FA = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Float64MultiArray"]
    Dim, Lay = T["std_msgs/msg/MultiArrayDimension"], T["std_msgs/msg/MultiArrayLayout"]
    if saturated is not None:
        topics = (*topics, "/fjr_controller/state")
    with Writer(path, version=9) as writer:
        conns = {
            t: writer.add_connection(
                t, "sensor_msgs/msg/JointState" if "joint" in t else "std_msgs/msg/Float64MultiArray", typestore=store
            )
            for t in topics
        }
        n_fields = len(CONTROLLER_STATE_LAYOUT.fields)
        for k in range(len(samples.t)):
            ns = T0_NS + k * round(samples.period * 1e9)
            sec, nsec = divmod(ns, 10**9)
            header = Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="")
            msgs = {
                "/joint_states": JS(
                    header=header,
                    name=names,
                    position=np.array(positions(k)),
                    velocity=np.zeros(len(names)),
                    effort=np.zeros(len(names)),
                ),
                "/joint_commands": JS(
                    header=header,
                    name=[motor],
                    position=np.array([]),
                    velocity=np.array([]),
                    effort=np.array([samples.u[k]]),
                ),
            }
            if saturated is not None:
                flags = {"stamp_sec": sec, "stamp_nanosec": nsec, "saturated": float(saturated[k])}
                values = dict.fromkeys(CONTROLLER_STATE_LAYOUT.fields, 0.0) | flags
                dims = [Dim(label=CONTROLLER_STATE_LAYOUT.label, size=n_fields, stride=n_fields)]
                msgs["/fjr_controller/state"] = FA(
                    layout=Lay(dim=dims, data_offset=0), data=np.array(CONTROLLER_STATE_LAYOUT.pack(values))
                )
            for topic in topics:
                writer.write(conns[topic], ns + 50_000, store.serialize_cdr(msgs[topic], conns[topic].msgtype))
    return path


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
    theta = np.array([[1.1e-4], [9.0], [1.9e-3], [0.25 * 9.81 * 0.02], [3e-5], [1e-3]])
    s1, s3 = simulate_segments(theta, np.array([[0.3], [-1.0], [0.25], [2.0]]), u[:, None], 1e-3, 4)
    assert np.max(np.abs(s1[:, 0] - np.array(expected)[:, 0])) < 1e-12
    assert np.max(np.abs(s3[:, 0] - np.array(expected)[:, 2])) < 1e-12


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


def test_the_command_writes_json_a_parameter_file_and_a_figure(tmp_path, excitation_run, identified):
    bag = write_bag(tmp_path / "run", excitation_run)
    out = fjr("identify", bag, "--json", "--output", tmp_path / "nominal.yaml", "--plot", tmp_path / "fit.png")
    result = json.loads(out.stdout)
    assert set(result) == {*PARAMETERS, "fit"} and result["fit"]["delay_periods"] == 1
    for name in PARAMETERS:  # the bag holds the same samples: the same numbers
        assert set(result[name]) == {"value", "std"}
        assert result[name]["value"] == pytest.approx(identified.estimates[name].value, rel=1e-9, abs=1e-15)
    document = yaml.safe_load((tmp_path / "nominal.yaml").read_text())
    config = controller_config(document["fjr_controller"]["ros__parameters"])
    n = config.nominal
    assert n.stiffness == pytest.approx(result["stiffness"]["value"])
    assert n.mass * n.gravity * n.com_length == pytest.approx(result["mgl"]["value"])
    import matplotlib.image

    assert matplotlib.image.imread(tmp_path / "fit.png").shape[0] > 100
    text = fjr("identify", bag).stdout
    assert "stiffness" in text and "delay 1 periods" in text


def test_a_bag_with_a_urdfs_joint_names_is_identified_with_the_options(tmp_path, excitation_run, identified):
    bag = write_bag(tmp_path / "run", excitation_run, joints=("arm_joint", "motor1"))
    out = fjr("identify", bag, check=False)
    assert out.returncode != 0 and "elbow, motor1, arm_joint" in out.stderr and "--link-joint" in out.stderr
    out = fjr("identify", bag, "--json", "--link-joint", "arm_joint", "--motor-joint", "motor1")
    result = json.loads(out.stdout)
    for name in PARAMETERS:  # the same samples under other names: the same numbers
        assert result[name]["value"] == pytest.approx(identified.estimates[name].value, rel=1e-9, abs=1e-15)


def refusal(tmp_path, samples, **kwargs):
    bag = write_bag(tmp_path / "bag", samples, **kwargs)
    out = fjr("identify", bag, *kwargs.pop("args", ()), check=False)
    assert out.returncode == 2 and out.stdout == "", out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    return lines[0]


def quiet(n):
    return RunSamples(period=1e-3, t=np.arange(n) * 1e-3, y1=np.zeros(n), y3=np.zeros(n), u=np.zeros(n))


def test_a_run_without_excitation_is_refused(tmp_path):
    assert "no excitation" in refusal(tmp_path, quiet(5000))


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


def test_a_window_too_short_is_refused(tmp_path, excitation_run):
    bag = write_bag(tmp_path / "bag", excitation_run)
    out = fjr("identify", bag, "--window", "1", "2.5", check=False)
    assert out.returncode == 2 and "too short" in out.stderr and len(out.stderr.strip().splitlines()) == 1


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
