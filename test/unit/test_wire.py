"""The wire module: record layouts round-trip by field name, packers, stamps, types and QoS."""

import pytest

from fjr_control.wire import CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT, Layout


@pytest.mark.parametrize("layout", [CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT])
def test_pack_then_unpack_by_label(layout):
    values = {name: float(i) * 1.5 for i, name in enumerate(layout.fields)}
    data = layout.pack(values)
    assert Layout.unpack(layout.label, data) == values
    assert len(set(layout.fields)) == len(layout.fields)


def test_a_reader_survives_added_fields_and_refuses_foreign_labels():
    assert Layout.unpack("x:a,b,new", [1.0, 2.0, 3.0])["b"] == 2.0
    with pytest.raises(ValueError, match="not an fjr_control record"):
        Layout.unpack("plain", [1.0])
    with pytest.raises(ValueError, match="3 values for 2 fields"):
        Layout.unpack("x:a,b", [1.0, 2.0, 3.0])
    with pytest.raises(KeyError):
        GROUND_TRUTH_LAYOUT.pack({"t": 0.0})


def test_the_packers_put_each_value_under_its_own_field_name():
    from types import SimpleNamespace

    from fjr_control.wire import pack_controller_state, pack_ground_truth

    stamp = SimpleNamespace(sec=1_700_000_000, nanosec=123_456_789)
    out = SimpleNamespace(
        t=0.5, dt=1e-3, yd=(1.0, 2.0, 3.0, 4.0, 5.0), e=(-1.0, -2.0, -3.0, -4.0), s=0.25, ebar=0.125,
        f_hat=7.0, m_hat=8.0, u=9.0, u_raw=10.0, u_robust=11.0, saturated=True,
    )  # fmt: skip
    got = Layout.unpack(CONTROLLER_STATE_LAYOUT.label, pack_controller_state(stamp, out, 0.75, 1.0))
    assert got == {
        "stamp_sec": 1_700_000_000.0, "stamp_nanosec": 123_456_789.0, "t": 0.5, "dt": 1e-3,
        "yd": 1.0, "yd1": 2.0, "yd2": 3.0, "yd3": 4.0, "yd4": 5.0, "y": 0.75,
        "e": -1.0, "e1": -2.0, "e2": -3.0, "e3": -4.0, "s": 0.25, "ebar": 0.125,
        "f_hat": 7.0, "m_hat": 8.0, "u": 9.0, "u_raw": 10.0, "u_robust": 11.0, "saturated": 1.0, "mode": 1.0,
    }  # fmt: skip
    truth = Layout.unpack(GROUND_TRUTH_LAYOUT.label, pack_ground_truth(stamp, 0.5, -3.0, 2500.0, (1, 2, 3, 4), 0.5))
    assert truth == {
        "stamp_sec": 1_700_000_000.0, "stamp_nanosec": 123_456_789.0, "t": 0.5, "f": -3.0, "m": 2500.0,
        "x1": 1.0, "x2": 2.0, "x3": 3.0, "x4": 4.0, "u_applied": 0.5,
    }  # fmt: skip


def test_a_packer_needs_a_source_for_every_field_and_no_other():
    layout = Layout("x", ("a", "b"))
    assert list(layout.packer("v", b="v * 2", a="v")(3.0)) == [3.0, 6.0]  # placed by name, not by keyword order
    with pytest.raises(ValueError, match=r"without a source \['b'\]"):
        layout.packer("v", a="v")
    with pytest.raises(ValueError, match=r"sources of no field \['c'\]"):
        layout.packer("v", a="v", b="v", c="v")


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789, -1, -1_500_000_000])
def test_stamps_round_trip_exactly_with_nanosec_in_range(ns):
    from fjr_control.wire import ns_stamp, stamp_ns

    sec, nanosec = ns_stamp(ns)
    assert 0 <= nanosec < 1_000_000_000 and stamp_ns(sec, nanosec) == ns


def test_seconds_and_ns_agree():
    import numpy as np

    from fjr_control.wire import ns_seconds, seconds_ns, stamp_ns

    assert seconds_ns(1e-4) == 100_000 and seconds_ns(2.5) == 2_500_000_000
    assert ns_seconds(1_500_000) == pytest.approx(1.5e-3, rel=1e-15)
    sec, nanosec = np.array([1, 2], dtype=np.int64), np.array([5, 0], dtype=np.int64)
    assert stamp_ns(sec, nanosec).tolist() == [1_000_000_005, 2_000_000_000]  # column-wise, exact


def test_every_run_topic_has_a_type_and_the_qos_profiles_are_rclpys():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from fjr_control import wire
    from fjr_control.ros.wire import qos_profile, topic_class

    assert all(topic_class(topic).__name__ == wire.TYPES[topic].rsplit("/", 1)[1] for topic in wire.RUN_TOPICS)
    # A bare depth, as rclpy takes it, is reliable keep-last volatile: the nodes' profiles are that,
    # but the recorded writers keep their history for a recorder that matches late (transient local).
    assert qos_profile(wire.PUBLISH_QOS) == QoSProfile(depth=10_000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert qos_profile(wire.COMMAND_QOS) == QoSProfile(depth=10)
    assert qos_profile(wire.RECORD_QOS) == QoSProfile(
        history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )  # fmt: skip
    assert qos_profile(wire.RECORD_BEST_EFFORT_QOS).reliability == ReliabilityPolicy.BEST_EFFORT


def test_the_record_gate_opens_for_the_history_then_only_while_a_reader_is_matched():
    from fjr_control.ros.wire import RecordGate

    class Publisher:
        readers = 0

        def get_subscription_count(self):
            return self.readers

    pub = Publisher()
    gate = RecordGate(pub, depth=3)
    # Unmatched: the first 3 records are published (the transient-local history), then none.
    assert [gate.open() for _ in range(5)] == [True, True, True, False, False]
    pub.readers = 1
    assert gate.open() and gate.open()
    pub.readers = 0
    assert not gate.open()
    gate.reset()  # a new run (the controller's activation): its first records go into the history again
    assert [gate.open() for _ in range(4)] == [True, True, True, False]


def test_the_joint_map_finds_the_state_by_name_in_any_order_among_other_joints():
    import math

    from fjr_control.wire import JointMap, JointStateData

    joints = JointMap()

    def msg(names, position, velocity, effort=()):
        return JointStateData(0, 0, "", tuple(names), tuple(position), tuple(velocity), tuple(effort))

    x = joints.state(msg(["elbow", "motor_joint", "link_joint"], [9.0, 3.0, 1.0], [8.0, 4.0, 2.0], [7.0, 0.5, 0.0]))
    assert x == (1.0, 2.0, 3.0, 4.0)
    assert joints.reported_effort(msg(["motor_joint", "link_joint"], [3, 1], [4, 2], [0.5, 0.0])) == 0.5
    for bad in (
        msg(["link_joint"], [1.0], [2.0]),  # no motor joint
        msg(["link_joint", "motor_joint"], [1.0], [2.0, 4.0]),  # position shorter than name
        msg(["link_joint", "motor_joint"], [1.0, 3.0], [2.0, 4.0, 5.0]),  # velocity longer than name
    ):
        assert joints.state(bad) is None
    two = ["link_joint", "motor_joint"]
    for effort in ((), (0.0,), (0.0, math.nan), (0.0, math.inf)):
        assert joints.reported_effort(msg(two, [1, 3], [2, 4], effort)) is None
    renamed = JointMap(link_joint="arm_joint", motor_joint="motor1")  # a URDF's names
    assert renamed.state(msg(["motor1", "x", "arm_joint"], [3, 0, 1], [4, 0, 2])) == (1, 2, 3, 4)
    assert renamed.state(msg(two, [1, 3], [2, 4])) is None
    with pytest.raises(ValueError, match="two distinct names"):
        JointMap(link_joint="j", motor_joint="j")


def test_a_urdfs_names_among_other_joints_in_any_order_give_the_state_effort_and_command():
    from fjr_control.wire import JointMap, JointStateData

    joints = JointMap(link_joint="arm_joint", motor_joint="motor1")
    for names, order in ((["elbow", "motor1", "arm_joint"], (2, 1)), (["arm_joint", "wrist", "motor1"], (0, 2))):
        link, motor = order
        position, velocity, effort = [9.0] * 3, [8.0] * 3, [7.0] * 3
        position[link], velocity[link], position[motor], velocity[motor], effort[motor] = 1.0, 2.0, 3.0, 4.0, 0.5
        msg = JointStateData(0, 0, "", tuple(names), tuple(position), tuple(velocity), tuple(effort))
        assert joints.state(msg) == (1.0, 2.0, 3.0, 4.0), names
        assert joints.reported_effort(msg) == 0.5, names
    assert joints.command_effort(["elbow", "motor1"], [9.0, -1.25]) == -1.25
    assert joints.command_effort(["motor_joint"], [1.0]) is None  # the default name is not this rig's motor
    assert joints.joint_value(["elbow", "motor1"], [9.0, 3.0], "motor1") == 3.0


@pytest.mark.parametrize("names", [{}, {"link_joint": "arm_joint", "motor_joint": "motor1"}])
def test_the_joint_map_writes_what_it_reads(names):
    from fjr_control.wire import JointMap, decode_joint_state

    joints = JointMap(**names)
    raw = joints.state_writer().pack(5, 6, joints.state_values([0.1, 0.2, 0.3, 0.4], 1.5))
    msg = decode_joint_state(raw)
    assert (msg.sec, msg.nanosec) == (5, 6)
    assert joints.state(msg) == (0.1, 0.2, 0.3, 0.4) and joints.reported_effort(msg) == 1.5
    command = decode_joint_state(joints.command_writer().pack(5, 6, (-2.5,)))
    assert list(command.name) == [joints.motor_joint] and command.position == () and command.velocity == ()
    assert joints.command_effort(command.name, command.effort) == -2.5
