"""The package's one CDR codec (fjr_control/wire.py), which the nodes and the bag reader share.

Against rclpy's serialisation, field by field, in both byte orders: rclpy (rmw_fastrtps) writes the
host's byte order; a big-endian message is made by our encoder and read back by rclpy's
deserializer, which honours the encapsulation header. Against rosbags' serializer (what a bag of
``ros2 bag record`` or rosbags holds), in both byte orders. Bytes that are not the type's CDR are a
CdrError, chained from what found them wrong. Needs rclpy, not DDS.
"""

import math
import struct

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy import serialization
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fjr_control import wire

SPECIAL = [0.0, -0.0, 1.5, -2.25e-300, 5e-324, 1.7976931348623157e308, math.inf, -math.inf, math.nan, math.pi]


def bits(values):
    """Doubles as their bit patterns: NaN and -0.0 compare exactly."""
    return [struct.pack("<d", float(v)) for v in values]


def same_bytes(ours, theirs):
    """rclpy's bytes but for alignment padding, which rmw leaves uninitialised (ours is zero there).

    rclpy's serialize_message sizes its buffer with rmw's estimate, which assumes worst-case
    alignment: up to 4 bytes per sequence past the message's end; DDS sends the exact length.
    """
    assert len(ours) <= len(theirs) <= len(ours) + 16
    differ = [i for i in range(len(ours)) if ours[i] != theirs[i]]
    assert all(ours[i] == 0 for i in differ), differ
    return True


def values(seed, count):
    return [SPECIAL[(seed + 3 * k) % len(SPECIAL)] * (1 + k) for k in range(count)]


JOINT_CASES = [
    # (sec, nanosec, frame_id, names, counts of position, velocity, effort)
    (0, 0, "", [], (0, 0, 0)),
    (1_700_000_123, 987_654_321, "", ["link_joint", "motor_joint"], (2, 2, 2)),
    (-5, 999_999_999, "base", ["motor_joint"], (0, 0, 1)),
    (2**31 - 1, 4_294_967_295, "abc", ["a", "bb", "ccc"], (3, 1, 0)),
    (7, 1, "frame with ünïcode", ["x" * 13], (1, 0, 5)),
    (42, 500, "odd", ["link_joint", "motor_joint"], (2, 2, 2)),
]


def joint_msg(sec, nanosec, frame, names, counts, *, seed=0):
    msg = JointState(name=list(names))
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame
    msg.position, msg.velocity, msg.effort = (values(seed + i, c) for i, c in enumerate(counts))
    return msg


def encode(msg, *, little=wire._NATIVE_LITTLE):
    """Our encoding of every field of the rclpy message ``msg``."""
    stamp = wire.Stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return wire.encode_joint_state(
        stamp,
        name=msg.name,
        position=msg.position,
        velocity=msg.velocity,
        effort=msg.effort,
        frame_id=msg.header.frame_id,
        little=little,
    )


def assert_joint_equal(data, msg):
    """``data`` (ours or a rclpy message) has every field of the rclpy message ``msg``, bit for bit."""
    if isinstance(data, JointState):
        stamp = data.header.stamp
        data = wire.JointStateData(
            stamp.sec, stamp.nanosec, data.header.frame_id, data.name, data.position, data.velocity, data.effort
        )
    assert (data.sec, data.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert data.frame_id == msg.header.frame_id
    assert list(data.name) == list(msg.name)
    for field in ("position", "velocity", "effort"):
        assert bits(getattr(data, field)) == bits(getattr(msg, field)), field


@pytest.mark.parametrize("case", JOINT_CASES)
def test_joint_state_encoding_is_rclpys_bytes(case):
    msg = joint_msg(*case)
    ours = encode(msg)
    assert same_bytes(ours, serialization.serialize_message(msg))


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("case", JOINT_CASES)
def test_joint_state_round_trips_through_rclpy(case, little):
    msg = joint_msg(*case)
    ours = encode(msg, little=little)
    assert ours[1] == (1 if little else 0)
    assert_joint_equal(wire.decode_joint_state(ours), serialization.deserialize_message(ours, JointState))
    assert_joint_equal(wire.decode_joint_state(serialization.serialize_message(msg)), msg)


@pytest.mark.parametrize("little", [True, False])
def test_joint_state_writer_and_reader(little):
    names = ["link_joint", "motor_joint"]
    writer = wire.JointStateWriter(names, position=2, velocity=2, effort=2, little=little)
    reader = wire.JointStateReader()
    for k in range(12):
        sec, nanosec = k - 3, (k * 123_456_789) % 1_000_000_000
        flat = values(k, 6)
        raw = writer.pack(sec, nanosec, flat)
        expected = joint_msg(sec, nanosec, "", names, (0, 0, 0))
        expected.position, expected.velocity, expected.effort = flat[0:2], flat[2:4], flat[4:6]
        if little == wire._NATIVE_LITTLE:
            assert same_bytes(raw, serialization.serialize_message(expected))
        assert_joint_equal(serialization.deserialize_message(raw, JointState), expected)
        assert_joint_equal(reader.read(raw), expected)
        again = values(k + 1, 6)
        expected.position, expected.velocity, expected.effort = again[0:2], again[2:4], again[4:6]
        fast = reader.fast_reads
        assert_joint_equal(reader.read(writer.pack(sec, nanosec, again)), expected)
        assert reader.fast_reads == fast + 1  # the same shape again: read by the fast path
        # A message of another shape in between takes the full decode and is read right.
        other = joint_msg(k, 1, "f" * (k % 4), names[: k % 3], (k % 3, (k + 1) % 3, k % 2), seed=k)
        assert_joint_equal(reader.read(serialization.serialize_message(other)), other)


def test_joint_state_reader_does_not_mistake_counts():
    """Same length and names, counts (2, 1) against (1, 2): the fast path must not apply."""
    reader = wire.JointStateReader()
    a = joint_msg(1, 2, "", ["j"], (1, 2, 1))
    b = joint_msg(1, 2, "", ["j"], (1, 1, 2))
    ra, rb = serialization.serialize_message(a), serialization.serialize_message(b)
    assert len(ra) == len(rb)
    assert_joint_equal(reader.read(ra), a)
    assert_joint_equal(reader.read(rb), b)
    c = joint_msg(1, 2, "", ["k"], (1, 2, 1))  # same shape as a, another name
    assert_joint_equal(reader.read(ra), a)
    assert_joint_equal(reader.read(serialization.serialize_message(c)), c)


MULTI_CASES = [
    ([], 0, 0),
    ([("fjr_controller_state:a,b", 2, 2)], 0, 2),
    ([("abc:x", 5, 5), ("second dim", 3, 1)], 7, 5),
    ([("odd length label:p", 1, 1)], 0, 1),
    ([("", 0, 0)], 1, 0),
]


def multi_msg(dims, offset, count):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lb, size=s, stride=st) for lb, s, st in dims]
    msg.layout.data_offset = offset
    msg.data = values(count, count)
    return msg


def assert_multi_equal(data, msg):
    assert data.dim == tuple((d.label, d.size, d.stride) for d in msg.layout.dim)
    assert data.data_offset == msg.layout.data_offset
    assert bits(data.data) == bits(msg.data)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("case", MULTI_CASES)
def test_float64_multiarray(case, little):
    msg = multi_msg(*case)
    ours = wire.encode_float64_multiarray(case[0], msg.data, data_offset=case[1], little=little)
    if little == wire._NATIVE_LITTLE:
        assert same_bytes(ours, serialization.serialize_message(msg))
    assert_multi_equal(wire.decode_float64_multiarray(ours), serialization.deserialize_message(ours, Float64MultiArray))
    assert_multi_equal(wire.decode_float64_multiarray(serialization.serialize_message(msg)), msg)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("layout", [wire.CONTROLLER_STATE_LAYOUT, wire.GROUND_TRUTH_LAYOUT])
def test_record_writer(layout, little):
    from fjr_control.ros.wire import float64_record

    writer = wire.RecordWriter(layout, little=little)
    for k in range(3):
        data = values(k, len(layout.fields))
        raw = writer.pack(data)
        msg = float64_record(layout)
        msg.data = data
        if little == wire._NATIVE_LITTLE:
            assert same_bytes(raw, serialization.serialize_message(msg))
        assert_multi_equal(
            wire.decode_float64_multiarray(raw), serialization.deserialize_message(raw, Float64MultiArray)
        )
        assert_multi_equal(wire.decode_float64_multiarray(raw), msg)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("stamp", [(0, 0), (-1, 999_999_999), (2**31 - 1, 4_294_967_295)])
def test_clock(stamp, little):
    raw = wire.encode_clock(*stamp, little=little)
    msg = Clock(clock=Time(sec=stamp[0], nanosec=stamp[1]))
    if little == wire._NATIVE_LITTLE:
        assert same_bytes(raw, serialization.serialize_message(msg))
    back = serialization.deserialize_message(raw, Clock)
    assert (back.clock.sec, back.clock.nanosec) == stamp == wire.decode_clock(raw)


def test_truncated_or_foreign_bytes_give_cdr_error():
    raw = encode(joint_msg(*JOINT_CASES[1]))
    for end in range(len(raw)):
        with pytest.raises(wire.CdrError):
            wire.decode_joint_state(raw[:end])
        with pytest.raises(wire.CdrError):
            wire.JointStateReader().read(raw[:end])
    for bad in (b"\x01\x01\x00\x00" + raw[4:], b"\x00\x05\x00\x00" + raw[4:]):
        with pytest.raises(wire.CdrError):
            wire.decode_joint_state(bad)
    dims, offset, count = MULTI_CASES[2]
    multi = wire.encode_float64_multiarray(dims, values(0, count), data_offset=offset)
    for end in range(len(multi)):
        with pytest.raises(wire.CdrError):
            wire.decode_float64_multiarray(multi[:end])
    # A count far beyond the bytes is refused at once, not after a huge allocation.
    huge = bytearray(raw)
    struct.pack_into("<I", huge, 20, 2**31)  # the name count, after the stamp and the empty frame_id
    with pytest.raises(wire.CdrError):
        wire.decode_joint_state(bytes(huge))
    assert issubclass(wire.CdrError, ValueError)


DIAGNOSTIC_CASES = [
    # (sec, nanosec, frame_id, [(level, name, message, hardware_id, [(key, value), ...]), ...])
    (0, 0, "", []),
    (12, 34, "", [(0, "fjr_controller: input", "armed", "fjr_controller", [])]),
    (
        1_700_000_000,
        999_999_999,
        "rig",
        [
            (1, "a: input", "faults in the last period: bad_state 3", "a", [("bad_state", "3"), ("armed", "true")]),
            (2, "a: health", "", "", [("step_rate", "1000"), ("process", "executor events; ünïcode"), ("", "")]),
            (3, "b", "stale", "hw", [("k" * 17, "v" * 3)]),
        ],
    ),
]


def diagnostic_msg(sec, nanosec, frame, statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray()
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame
    msg.status = [
        DiagnosticStatus(
            level=bytes([level]),
            name=name,
            message=text,
            hardware_id=hw,
            values=[KeyValue(key=k, value=v) for k, v in kv],
        )
        for level, name, text, hw, kv in statuses
    ]
    return msg


def diagnostic_data(statuses):
    return [wire.DiagnosticStatusData(level, name, text, hw, tuple(kv)) for level, name, text, hw, kv in statuses]


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("case", DIAGNOSTIC_CASES)
def test_diagnostic_array(case, little):
    from diagnostic_msgs.msg import DiagnosticArray

    sec, nanosec, frame, statuses = case
    raw = wire.encode_diagnostic_array(
        wire.Stamp(sec, nanosec), diagnostic_data(statuses), frame_id=frame, little=little
    )
    msg = diagnostic_msg(*case)
    if little == wire._NATIVE_LITTLE:
        assert same_bytes(raw, serialization.serialize_message(msg))
    back = serialization.deserialize_message(raw, DiagnosticArray)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, nanosec, frame)
    got = [
        (
            s.level[0] if isinstance(s.level, bytes) else s.level,
            s.name,
            s.message,
            s.hardware_id,
            [(kv.key, kv.value) for kv in s.values],
        )
        for s in back.status
    ]
    assert got == [(level, name, text, hw, list(kv)) for level, name, text, hw, kv in statuses]
    stamp, frame_id, decoded = wire.decode_diagnostic_array(raw)
    assert (stamp, frame_id, list(decoded)) == ((sec, nanosec), frame, diagnostic_data(statuses))
    for end in range(len(raw)):
        with pytest.raises(wire.CdrError):
            wire.decode_diagnostic_array(raw[:end])


# --- against rosbags' serializer (the bytes of a bag) -----------------------------------------
@pytest.fixture(scope="module")
def store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("labels", [["a:x,y"], ["abc:x", "second dim"], ["odd length label:p"]])
@pytest.mark.parametrize("count", [0, 1, 5])
def test_float64_multiarray_of_rosbags(store, little, labels, count):
    T = store.types
    Dim, Lay, FA = (
        T["std_msgs/msg/MultiArrayDimension"],
        T["std_msgs/msg/MultiArrayLayout"],
        T["std_msgs/msg/Float64MultiArray"],
    )
    data = np.random.default_rng(count).normal(size=count)
    msg = FA(layout=Lay(dim=[Dim(label=lb, size=count, stride=count) for lb in labels], data_offset=3), data=data)
    raw = bytes(store.serialize_cdr(msg, FA.__msgtype__, little_endian=little))
    reader = wire.RecordReader()
    for decoded in (wire.decode_float64_multiarray(raw), reader.read(raw), reader.read(raw)):
        assert [d[0] for d in decoded.dim] == labels
        assert all(d[1:] == (count, count) for d in decoded.dim) and decoded.data_offset == 3
        np.testing.assert_array_equal(decoded.data, data)
    assert reader.fast_reads == (1 if count else 0)  # the second read of the same shape


@pytest.mark.parametrize("little", [True, False])
@pytest.mark.parametrize("frame", ["", "base", "abcd"])
@pytest.mark.parametrize("sizes", [(2, 2, 2), (1, 0, 1), (0, 0, 0), (3, 3, 0)])
def test_joint_state_of_rosbags(store, little, frame, sizes):
    T = store.types
    JS, Header, Time_ = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(sum(sizes))
    names = ["link_joint", "motor_joint", "x"][: max(sizes[0], sizes[2])]
    msg = JS(
        header=Header(stamp=Time_(sec=1_700_000_123, nanosec=987_654_321), frame_id=frame),
        name=names,
        position=rng.normal(size=sizes[0]),
        velocity=rng.normal(size=sizes[1]),
        effort=rng.normal(size=sizes[2]),
    )
    raw = bytes(store.serialize_cdr(msg, JS.__msgtype__, little_endian=little))
    reader = wire.JointStateReader()
    for decoded in (wire.decode_joint_state(raw), reader.read(raw), reader.read(raw)):
        assert wire.stamp_ns(decoded.sec, decoded.nanosec) == 1_700_000_123_987_654_321
        assert list(decoded.name) == names and decoded.frame_id == frame
        for field in ("position", "velocity", "effort"):
            np.testing.assert_array_equal(getattr(decoded, field), getattr(msg, field))


UNDECODABLE = [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\x05\x00\x00\x00abc", b"\x01\x02garbage!"]


@pytest.mark.parametrize("raw", UNDECODABLE)
def test_undecodable_bytes_are_one_error_type(raw):
    for decode in (
        wire.decode_float64_multiarray,
        wire.decode_joint_state,
        wire.RecordReader().read,
        wire.JointStateReader().read,
    ):
        with pytest.raises(wire.CdrError):
            decode(raw)


def test_a_cdr_error_is_chained_from_what_found_the_bytes_wrong():
    raw = wire.encode_float64_multiarray([("fjr:a,b", 2, 2)], [1.0, 2.0])
    with pytest.raises(wire.CdrError) as short:
        wire.decode_float64_multiarray(raw[:-3])
    assert isinstance(short.value.__cause__, struct.error)
    bad = bytearray(wire.encode_joint_state(wire.Stamp(1, 2), name=["ab"], frame_id="xy"))
    bad[16] = 0xFF  # the first byte of frame_id: not UTF-8
    with pytest.raises(wire.CdrError) as text:
        wire.decode_joint_state(bytes(bad))
    assert isinstance(text.value.__cause__, UnicodeDecodeError)
    assert issubclass(wire.CdrError, wire.FjrError) and issubclass(wire.CdrError, ValueError)


@pytest.mark.parametrize("little", [True, False])
def test_record_reader_takes_the_fast_path_only_for_the_same_layout(little):
    reader = wire.RecordReader()
    state = wire.RecordWriter(wire.CONTROLLER_STATE_LAYOUT, little=little)
    truth = wire.RecordWriter(wire.GROUND_TRUTH_LAYOUT, little=little)
    for k in range(6):
        for layout, writer in ((wire.CONTROLLER_STATE_LAYOUT, state), (wire.GROUND_TRUTH_LAYOUT, truth)):
            data = values(k, len(layout.fields))
            raw = writer.pack(data)
            for _ in range(2):  # the second read of the same layout is a fast one
                assert_multi_equal(reader.read(raw), serialization.deserialize_message(raw, Float64MultiArray))
    assert reader.fast_reads == 12
    # Another label of the same length is not mistaken for the cached one.
    a = wire.encode_float64_multiarray([("x:aa", 1, 1)], [1.0], little=little)
    b = wire.encode_float64_multiarray([("x:bb", 1, 1)], [2.0], little=little)
    reader.read(a)
    assert reader.read(b).dim[0][0] == "x:bb"
    with pytest.raises(wire.CdrError):
        reader.read(a[:-1])
