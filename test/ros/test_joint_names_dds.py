"""A rig with a URDF's joint names over DDS: the controller and the sim run with
``link_joint_name:=arm_joint motor_joint_name:=motor1``, and a relay between them adds a third joint
to every state and reverses the order. The controller answers, names motor1 in its commands, and
tracks exactly as the same lockstep run with the default names does."""

from __future__ import annotations

import numpy as np
import pytest
from harness.launch import PREFIX
from harness.probe import Probe

from fjr_control import wire
from fjr_control.wire import CONTROLLER_STATE, JOINT_COMMANDS, JOINT_STATES, Layout

SCENARIO = PREFIX / "share" / "fjr_control" / "config" / "rig_1khz.yaml"
DURATION = 0.3  # s: 300 round trips; the comparison is exact, so a short run is enough
URDF = ("-p", "link_joint_name:=arm_joint", "-p", "motor_joint_name:=motor1")


def lockstep_run(launcher, ros_context, *, urdf: bool):
    """One lockstep run of SCENARIO; the controller's records by stamp and the commands' names and efforts."""
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    names = URDF if urdf else ()
    sim_args = ["-p", f"duration:={DURATION}"]
    probe = Probe(ros_context)
    try:
        records = probe.record(CONTROLLER_STATE, Float64MultiArray)
        commands = probe.record(JOINT_COMMANDS, JointState)
        relay = None
        if urdf:
            # The sim publishes on rig_states; the relay publishes joint_states with a third joint first.
            relay = probe.node.create_publisher(JointState, JOINT_STATES, QoSProfile(depth=100))

            def forward(msg):
                relay.publish(
                    JointState(
                        header=msg.header,
                        name=["elbow", *reversed(msg.name)],
                        position=[7.0, *reversed(msg.position)],
                        velocity=[-7.0, *reversed(msg.velocity)],
                        effort=[3.0, *reversed(msg.effort)],
                    )
                )

            probe.subscriptions.append(
                probe.node.create_subscription(JointState, "rig_states", forward, QoSProfile(depth=100))
            )
            sim_args += ["-r", f"{JOINT_STATES}:=rig_states"]
        controller = launcher.start("fjr_controller", "--ros-args", "--params-file", str(SCENARIO), *names)
        probe.spin_until(
            lambda: (
                all(sub.get_publisher_count() for sub in probe.subscriptions[:2])
                and (relay is None or relay.get_subscription_count() >= 1)
            ),
            timeout=30.0,
            what="the controller's publishers and its joint_states reader",
        )
        sim = launcher.start("fjr_plant_sim", "--ros-args", "--params-file", str(SCENARIO), *names, *sim_args)
        # The relay is a callback of the executor; without it the probe only records and is drained.
        wait = probe.drain_until if relay is None else probe.spin_until
        wait(lambda: not sim.running(), timeout=120.0, what="the lockstep run")
        assert sim.wait(5.0) == 0, sim.output
        steps = round(DURATION / 1e-3)
        wait(lambda: len(records) >= steps, timeout=30.0, what=f"the records (got {len(records)})")
        controller.stop()
    finally:
        probe.close()
    by_stamp = {}
    for msg in records:
        r = Layout.unpack(msg.layout.dim[0].label, msg.data)
        by_stamp[wire.stamp_ns(int(r["stamp_sec"]), int(r["stamp_nanosec"]))] = r
    return by_stamp, [(list(m.name), list(m.effort)) for m in commands]


def test_the_controller_tracks_a_rig_with_a_urdfs_names_and_a_third_joint_as_with_the_defaults(launcher, ros_context):
    default, default_commands = lockstep_run(launcher, ros_context, urdf=False)
    urdf, urdf_commands = lockstep_run(launcher, ros_context, urdf=True)
    assert urdf_commands and all(name == ["motor1"] and len(effort) == 1 for name, effort in urdf_commands)
    assert all(name == ["motor_joint"] for name, _ in default_commands)
    assert sorted(urdf) == sorted(default) and len(urdf) >= round(DURATION / 1e-3)

    def rms(run):
        e = np.array([r["y"] - r["yd"] for _, r in sorted(run.items())])
        return float(np.sqrt(np.mean(e**2)))

    # The same states reach the law: the same run to rounding.
    assert rms(urdf) == pytest.approx(rms(default), rel=1e-9)
    for stamp, r in default.items():
        assert urdf[stamp]["u"] == pytest.approx(r["u"], rel=1e-9, abs=1e-12), stamp
    print(
        f"joint names over DDS: RMS error {rms(urdf):.6g} rad (URDF names, third joint), {rms(default):.6g} (defaults)"
    )


def test_the_recorder_stores_the_names_it_is_given_in_the_bags_metadata(launcher, tmp_path):
    import yaml
    from harness.bags import fjr
    from harness.launch import wait_for
    from harness.recording import start_publisher, start_recorder

    count = 50
    bag = tmp_path / "run"
    recorder = start_recorder(launcher, bag, *URDF)
    publisher = start_publisher(launcher, count)  # publishes the default names
    wait_for(lambda: f"published {count}" in publisher.output, timeout=60.0, what="all messages acknowledged")
    assert recorder.stop() == 0, recorder.log_path.read_text()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"link_joint_name": "arm_joint", "motor_joint_name": "motor1"}
    # The readers look there first: these names are not on this bag's joint_states, and the error says so.
    out = fjr("analyze", bag, "--json", check=False)
    assert out.returncode == 2 and "no link joint 'arm_joint' on joint_states, which has link_joint" in out.stderr
    assert fjr("analyze", bag, "--link-joint", "link_joint", "--motor-joint", "motor_joint").returncode == 0


def test_one_name_for_both_joints_exits_with_one_line(launcher):
    same = ("-p", "link_joint_name:=motor1", "-p", "motor_joint_name:=motor1")
    for process in (
        launcher.start("fjr_controller", "--ros-args", *same),
        launcher.start("fjr_plant_sim", "--ros-args", *same),
    ):
        assert process.wait(60.0) == 2, process.output
        errors = [line for line in process.output.splitlines() if "error" in line]
        assert len(errors) == 1 and "two distinct names" in errors[0], process.output
        assert "Traceback" not in process.output
