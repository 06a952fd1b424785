"""A rig's own joint names in a bag: fjr analyze with --link-joint / --motor-joint, the names from the
bag's metadata (custom_data, as fjr_recorder writes them) or inferred from its messages, and one-line
errors naming the joints a bag has when they cannot be found."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from harness.bags import assert_metrics_match, fjr, run_bag

from fjr_control.analysis.bagdata import BagReadError, read_joint_states, read_run
from fjr_control.bag.writer import BagWriter
from fjr_control.parameters import RECORDER_SPECS, controller_settings, joint_map, sim_settings
from fjr_control.wire import JOINT_COMMANDS, JOINT_STATE_TYPE, JOINT_STATES, JointStateWriter

URDF = {"link_joint_name": "arm_joint", "motor_joint_name": "motor1"}
STEPS = 20


def small_bag(path, names, *, command="motor1", custom_data=None, topics=(JOINT_STATES, JOINT_COMMANDS)):
    """joint_states with ``names`` (x1 = 0.01 k at "arm_joint", x3 = -0.01 k at "motor1", 5 elsewhere),
    joint_commands naming ``command`` with effort 0.1 k, written by the package's BagWriter."""
    states = JointStateWriter(names, position=len(names), velocity=len(names), effort=len(names))
    commands = JointStateWriter([command], position=0, velocity=0, effort=1)
    value = {"arm_joint": 0.01, "motor1": -0.01}
    with BagWriter(path, custom_data=custom_data) as writer:
        js = writer.add_topic("/" + JOINT_STATES, JOINT_STATE_TYPE) if JOINT_STATES in topics else None
        jc = writer.add_topic("/" + JOINT_COMMANDS, JOINT_STATE_TYPE)
        for k in range(STEPS):
            position = [value[n] * k if n in value else 5.0 for n in names]
            if js is not None:
                writer.write(js, k * 10**6, states.pack(0, k * 10**6, [*position, *position, *([0.0] * len(names))]))
            writer.write(jc, k * 10**6 + 1, commands.pack(0, k * 10**6, [0.1 * k]))
    return path


def test_the_nodes_build_their_joint_map_from_the_two_parameters():
    controller_settings(URDF)  # both nodes declare them: accepted as known parameters
    sim_settings(URDF)
    joints = joint_map(URDF)
    assert (joints.link_joint, joints.motor_joint) == ("arm_joint", "motor1")
    defaults = joint_map({})
    assert (defaults.link_joint, defaults.motor_joint) == ("link_joint", "motor_joint")
    with pytest.raises(ValueError, match="two distinct names"):
        joint_map({"link_joint_name": "j", "motor_joint_name": "j"})
    with pytest.raises(ValueError, match="two distinct names"):
        joint_map({"link_joint_name": ""})
    recorder = {spec.name: spec for spec in RECORDER_SPECS}
    assert recorder["link_joint_name"].default == "" and recorder["motor_joint_name"].read_only


def test_analyze_reads_a_urdfs_names_with_the_options_and_refuses_without(tmp_path):
    default = json.loads(fjr("analyze", run_bag(tmp_path / "default", steps=300), "--json").stdout)
    bag = run_bag(tmp_path / "urdf", steps=300, joints=("arm_joint", "motor1"))
    out = fjr("analyze", bag, "--json", check=False)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "elbow, motor1, arm_joint" in out.stderr and "--link-joint" in out.stderr
    got = json.loads(fjr("analyze", bag, "--json", "--link-joint", "arm_joint", "--motor-joint", "motor1").stdout)
    assert got["peak_effort"] is not None
    assert_metrics_match(got, {k: default[k] for k in default if k not in ("bag", "path", "label")})


def test_the_names_of_the_bags_metadata_come_first(tmp_path):
    bag = small_bag(tmp_path / "run", ["elbow", "motor1", "arm_joint"], custom_data=URDF)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == URDF
    states = read_joint_states(bag)
    assert states is not None
    np.testing.assert_allclose(states.link_position, 0.01 * np.arange(STEPS), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(states.motor_position, -0.01 * np.arange(STEPS), rtol=1e-12, atol=1e-15)
    run = read_run(bag, topics=(JOINT_STATES, JOINT_COMMANDS))
    np.testing.assert_allclose(run.command_effort, 0.1 * np.arange(STEPS), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(run.joint_position, 0.01 * np.arange(STEPS), rtol=1e-12, atol=1e-15)


def test_two_joints_are_told_apart_by_the_one_the_commands_name(tmp_path):
    bag = small_bag(tmp_path / "run", ["motor1", "arm_joint"])
    states = read_joint_states(bag)
    assert states is not None
    np.testing.assert_allclose(states.link_position, 0.01 * np.arange(STEPS), rtol=1e-12, atol=1e-15)
    given = read_joint_states(bag, link_joint="arm_joint")  # one name given: the other is the other joint
    assert given is not None
    np.testing.assert_allclose(given.motor_position, -0.01 * np.arange(STEPS), rtol=1e-12, atol=1e-15)


def test_without_joint_states_the_one_commanded_joint_is_the_motors(tmp_path):
    bag = small_bag(tmp_path / "run", [], topics=(JOINT_COMMANDS,))
    run = read_run(bag)
    np.testing.assert_allclose(run.command_effort, 0.1 * np.arange(STEPS), rtol=1e-12, atol=1e-15)
    assert np.isnan(read_run(bag, motor_joint="motor_joint").command_effort).all()  # the option comes first


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({}, "cannot tell the link and motor joints among joint_states' elbow, motor1, arm_joint"),
        ({"link_joint": "arm_joint", "motor_joint": "motor2"}, "no motor joint 'motor2' on joint_states"),
        ({"link_joint": "motor1", "motor_joint": "motor1"}, "two distinct names"),
    ],
)
def test_names_the_bag_lacks_are_one_line_naming_what_is_there(tmp_path, options, message):
    bag = small_bag(tmp_path / "run", ["elbow", "motor1", "arm_joint"])
    with pytest.raises(BagReadError, match=message) as caught:
        read_run(bag, **options)
    assert "\n" not in str(caught.value)


def test_names_in_the_metadata_that_joint_states_lacks_are_refused(tmp_path):
    bag = small_bag(tmp_path / "run", ["link_joint", "motor_joint"], command="motor_joint", custom_data=URDF)
    with pytest.raises(BagReadError, match="no link joint 'arm_joint' on joint_states, which has link_joint, motor"):
        read_joint_states(bag)
    assert read_joint_states(bag, link_joint="link_joint", motor_joint="motor_joint") is not None
