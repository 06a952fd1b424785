"""The analysis' direct CDR decoding agrees with rosbags' deserializer, in both byte orders."""

import numpy as np
import pytest

from fjr_control.analysis.cdr import float64_multiarray, joint_state


@pytest.fixture(scope="module")
def store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("labels", [["a:x,y"], ["abc:x", "second dim"], ["odd length label:p"]])
@pytest.mark.parametrize("count", [0, 1, 5])
def test_float64_multiarray(store, little, labels, count):
    T = store.types
    Dim, Lay, FA = (
        T["std_msgs/msg/MultiArrayDimension"],
        T["std_msgs/msg/MultiArrayLayout"],
        T["std_msgs/msg/Float64MultiArray"],
    )
    data = np.random.default_rng(count).normal(size=count)
    msg = FA(layout=Lay(dim=[Dim(label=lb, size=count, stride=count) for lb in labels], data_offset=3), data=data)
    raw = bytes(store.serialize_cdr(msg, FA.__msgtype__, little_endian=little))
    label, values = float64_multiarray(raw)
    assert label == labels[0]
    np.testing.assert_array_equal(values, data)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("frame", ["", "base", "abcd"])
@pytest.mark.parametrize("sizes", [(2, 2, 2), (1, 0, 1), (0, 0, 0), (3, 3, 0)])
def test_joint_state(store, little, frame, sizes):
    T = store.types
    JS, Header, Time = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(sum(sizes))
    names = ["link_joint", "motor_joint", "x"][: max(sizes[0], sizes[2])]
    msg = JS(
        header=Header(stamp=Time(sec=1_700_000_123, nanosec=987_654_321), frame_id=frame),
        name=names,
        position=rng.normal(size=sizes[0]),
        velocity=rng.normal(size=sizes[1]),
        effort=rng.normal(size=sizes[2]),
    )
    raw = bytes(store.serialize_cdr(msg, JS.__msgtype__, little_endian=little))
    stamp, got_names, position, effort = joint_state(raw)
    assert stamp == 1_700_000_123_987_654_321 and got_names == names
    np.testing.assert_array_equal(position, msg.position)
    np.testing.assert_array_equal(effort, msg.effort)


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\x05\x00\x00\x00abc", b"\x01\x02garbage!"])
def test_undecodable_bytes_give_none(raw):
    assert float64_multiarray(raw) is None
    assert joint_state(raw) is None
